"""LiDAR projection, optical flow and the Eigen crop."""

from __future__ import annotations

import numpy as np
import pytest

from egofusion.data.crop import crop, eigen_crop_box
from egofusion.data.depth import project_lidar
from egofusion.data.flow import FlowEstimator, FlowWeightsMissing, compute_flow
from egofusion.geometry import se3_inverse
from egofusion.testing.kitti_fixture import KITTI_T_CAM0_VELO, _texture, kitti_calibration

# ---------------------------------------------------------------------------- depth

K = np.array([[50.0, 0.0, 20.0], [0.0, 50.0, 10.0], [0.0, 0.0, 1.0]])
P2 = np.hstack([K, np.zeros((3, 1))])


def _velo(points_cam: np.ndarray) -> np.ndarray:
    """Camera-frame points (M, 3) into the velodyne frame of KITTI's seq-00 Tr."""
    hom = np.hstack([points_cam, np.ones((len(points_cam), 1))])
    return (hom @ se3_inverse(KITTI_T_CAM0_VELO).T)[:, :3]


def test_point_on_optical_axis_lands_at_principal_point():
    depth = project_lidar(_velo(np.array([[0.0, 0.0, 7.5]])), P2, KITTI_T_CAM0_VELO, (40, 20))
    assert depth.shape == (20, 40) and depth.dtype == np.float32
    assert np.isclose(depth[10, 20], 7.5, atol=1e-5)
    assert np.count_nonzero(depth) == 1


def test_pixel_centre_convention():
    # x/w = 20.49 -> col 20, 20.51 -> col 21 (pixel j covers [j - 0.5, j + 0.5)).
    pts = np.array([[0.49 / 50 * 4, 0, 4.0], [0.51 / 50 * 6, 0, 6.0]])
    depth = project_lidar(_velo(pts), P2, KITTI_T_CAM0_VELO, (40, 20))
    assert np.isclose(depth[10, 20], 4.0, atol=1e-5) and np.isclose(depth[10, 21], 6.0, atol=1e-5)


def test_zbuffer_keeps_nearest_and_drops_behind():
    pts = np.array([[0, 0, 9.0], [0, 0, 3.0], [0, 0, 5.0], [0, 0, -4.0], [0, 0, 0.05], [9, 0, 1.0]])
    for order in (pts, pts[::-1]):
        depth = project_lidar(_velo(order), P2, KITTI_T_CAM0_VELO, (40, 20), min_depth=0.1)
        assert np.isclose(depth[10, 20], 3.0, atol=1e-5)
        assert np.count_nonzero(depth) == 1  # behind, too close and off-image points dropped


def test_depth_with_kitti_calibration_and_reflectance_column():
    calib = kitti_calibration()
    rng = np.random.default_rng(0)
    pts = np.column_stack(
        [rng.uniform(2, 60, 5000), rng.uniform(-20, 20, 5000), rng.uniform(-2, 1, 5000)]
    )
    pts4 = np.column_stack([pts, rng.random(5000)]).astype(np.float32)
    d3 = project_lidar(pts, calib.P2, calib.T_cam0_velo, (1241, 376))
    d4 = project_lidar(pts4, calib.P2, calib.T_cam0_velo, (1241, 376))
    assert d3.shape == (376, 1241) and np.count_nonzero(d3) > 100
    assert np.allclose(d3, d4, atol=1e-4)
    assert d3.max() < 61 and d3[d3 > 0].min() > 1


# ---------------------------------------------------------------------------- flow


def _shifted_pair(dx: int, dy: int, size=(160, 96)):
    W, H = size
    big = _texture(np.random.default_rng(3), H + 20, W + 20)
    img1 = np.ascontiguousarray(big[10 : 10 + H, 10 : 10 + W])
    img2 = np.ascontiguousarray(big[10 - dy : 10 - dy + H, 10 - dx : 10 - dx + W])
    return img1, img2  # img2[y + dy, x + dx] == img1[y, x]


@pytest.mark.parametrize("method", ["dis", "farneback"])
def test_flow_recovers_translation(method):
    img1, img2 = _shifted_pair(3, -2)
    flow = compute_flow(img1, img2, method=method)
    assert flow.shape == (96, 160, 2) and flow.dtype == np.float32
    inner = flow[12:-12, 12:-12].reshape(-1, 2)
    err = np.linalg.norm(inner - np.array([3.0, -2.0]), axis=1)
    assert np.median(err) < 0.5


def test_estimator_is_reused_and_validates():
    est = FlowEstimator("dis", "ultrafast")
    img1, img2 = _shifted_pair(2, 0)
    a, b = est(img1, img2), est(img1, img2)
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="preset"):
        FlowEstimator("dis", "slow")
    with pytest.raises(ValueError, match="method"):
        FlowEstimator("lucas")
    with pytest.raises(ValueError, match="shape"):
        est(img1, img2[:-1])


def test_raft_missing_weights_says_where(tmp_path):
    missing = tmp_path / "raft.pth"
    with pytest.raises(FlowWeightsMissing, match="raft.pth") as e:
        FlowEstimator("raft_small", raft_weights=missing)
    assert "weights='DEFAULT'" in str(e.value) and "raft_small_C_T_V2-01064c6d.pth" in str(e.value)


def test_raft_small_loads_local_weights(tmp_path):
    torch = pytest.importorskip("torch")
    from torchvision.models.optical_flow import raft_small

    torch.manual_seed(0)
    path = tmp_path / "raft_small.pth"
    torch.save(raft_small(weights=None).state_dict(), path)
    est = FlowEstimator("raft_small", raft_weights=path, device="cpu", num_flow_updates=2)
    rng = np.random.default_rng(0)
    img1 = rng.integers(0, 256, (60, 62, 3), dtype=np.uint8)  # padded to 128x128 inside
    flow = est(img1, img1)
    assert flow.shape == (60, 62, 2) and flow.dtype == np.float32 and np.isfinite(flow).all()
    pair = rng.integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    flow64 = compute_flow(pair[0], pair[1], method="raft_small", raft_weights=path)
    assert flow64.shape == (64, 64, 2)


# ---------------------------------------------------------------------------- crop


def test_eigen_crop_boxes_for_kitti_sizes():
    assert eigen_crop_box((1241, 376)) == (153, 44, 219, 1152)
    assert eigen_crop_box((1226, 370)) == (151, 44, 219, 1152)
    top, left, h, w = eigen_crop_box((620, 188), scale=0.5)
    assert (h, w) == (110, 576) and top + h <= 188 and left + w <= 620
    assert eigen_crop_box((64, 32)) == (0, 0, 32, 64)  # clamped to the image


def test_crop_layouts_are_views():
    box = eigen_crop_box((1241, 376))
    hw = np.zeros((376, 1241), np.float32)
    hwc = np.zeros((376, 1241, 3), np.uint8)
    chw = np.zeros((2, 376, 1241), np.float32)
    assert crop(hw, box).shape == (219, 1152)
    assert crop(hwc, box, axis=0).shape == (219, 1152, 3)
    assert crop(chw, box).shape == (2, 219, 1152)
    v = crop(chw, box)
    v[...] = 1
    assert chw[0, 153, 44] == 1 and chw[0, 152, 44] == 0
    with pytest.raises(ValueError, match="does not fit"):
        crop(np.zeros((100, 100)), box)


# ---------------------------------------------------------------------------- resampling


def test_resample_plan_scales_and_targets():
    from egofusion.data.crop import resample_plan

    native = resample_plan((1241, 376))
    assert not native.resized and native.crop_box == (153, 44, 219, 1152)
    q = resample_plan((1241, 376), image_scale=0.25)
    assert q.size == (310, 94) and q.crop_size == (288, 55)
    assert resample_plan((1242, 375), image_scale=0.25).size == (311, 94)  # half up, not even
    assert eigen_crop_box((310, 94), crop_size=(288, 55))[2:] == (55, 288)
    t = resample_plan((1226, 370), target_size=(144, 27))
    assert t.crop_size == (144, 27) and t.sx == t.size[0] / 1226
    with pytest.raises(ValueError, match="image_scale"):
        resample_plan((1241, 376), image_scale=-1.0)


def test_resize_image_shrinks_by_area_and_keeps_native():
    from egofusion.data.crop import resize_image

    img = np.kron(np.arange(12, dtype=np.uint8).reshape(3, 4), np.ones((2, 2), np.uint8))
    assert resize_image(img, (8, 6)) is img
    np.testing.assert_array_equal(resize_image(img, (4, 3)), np.arange(12).reshape(3, 4))


def test_weights_digest_follows_contents(tmp_path):
    from egofusion.data.flow import weights_digest

    a = tmp_path / "a.pth"
    a.write_bytes(b"1")
    d1 = weights_digest(a)
    a.write_bytes(b"2")
    assert weights_digest(a) != d1 and weights_digest(tmp_path / "none.pth") is None
