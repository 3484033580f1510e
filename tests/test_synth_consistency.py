"""Physical consistency of the synthetic world: LiDAR, camera and poses agree with each other.

(a) a LiDAR point projected with P2 @ Tr lands where the camera ray hits the same surface;
(b) on static points, flow predicted from LiDAR depth and the ground-truth relative pose matches
OpenCV DIS flow between the rendered images (default preset scale).
Both run on perfect sensors (``sensor_noise="none"``, exact tolerances) and on the default KITTI
sensor models with tolerances derived from the noise (stated in each test).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from egofusion.data.kitti import read_velodyne
from egofusion.data.synth import build_sequence, generate_world
from egofusion.geometry import se3_inverse


def _project(scan: np.ndarray, calib) -> tuple[np.ndarray, np.ndarray]:
    """Image points ``(M, 2)`` and depth ``(M,)`` (z in camera 2) of velodyne points."""
    X = scan[:, :3].astype(np.float64) @ calib.T_cam2_velo[:3, :3].T + calib.T_cam2_velo[:3, 3]
    uvw = (calib.P2 @ calib.T_cam0_velo)[:, :3] @ scan[:, :3].T.astype(np.float64)
    uvw = uvw.T + (calib.P2 @ calib.T_cam0_velo)[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    return uv, X[:, 2]


def _in_image(uv: np.ndarray, z: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    W, H = size
    return (z > 0.5) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)


@pytest.fixture(scope="module")
def tiny_seq():
    return build_sequence("00", "tiny", seed=0)


def _depth_agreement(world, tol: float) -> list[float]:
    """Per frame, the share of static in-image LiDAR points whose depth agrees with the camera
    ray through their projection within ``tol`` (relative)."""
    fractions = []
    for i in (0, 5, 9):
        scan, dyn = world.renderer.render_lidar(i)
        uv, z = _project(scan, world.calib)
        keep = _in_image(uv, z, world.image_size) & ~dyn
        assert keep.sum() > 200, "too few LiDAR points in the image to test"
        depth, cam_dyn = world.renderer.cast_camera_depth(i, uv[keep])
        static = ~cam_dyn
        rel = np.abs(depth[static] - z[keep][static]) / z[keep][static]
        fractions.append(float(np.mean(rel < tol)))
    return fractions


def test_lidar_points_land_on_camera_surface_exact():
    """Perfect sensors: 95 % of the points within 1 % (the rest: pixel-edge silhouettes)."""
    fractions = _depth_agreement(build_sequence("00", "tiny", seed=0, sensor_noise="none"), 0.01)
    print(f"perfect sensors, depth agreement within 1 %: {fractions}")
    assert min(fractions) > 0.95


def test_lidar_points_land_on_camera_surface_noisy(tiny_seq):
    """KITTI sensors: 85 % of the points within 5 %. Why 5 %: the beams point up to
    0.205 + 3 * 0.05 deg = 6.2 mrad off their reported elevation (sensors.py), and a road
    return 6-12 m ahead meets the road at 8-16 deg, so its reported point sits
    r * 6.2e-3 / tan(g) = 2-4.4 % of the range off the camera's surface along the ray; 3 sigma
    of range noise (6 cm) adds 0.5-1 %. Measured: 92 % within 5 %, median 1.8 %; with the
    global 0.205 deg bias removed 99 % are within 5 %, so the bias, as on real KITTI scans,
    is what a depth input from raw scans carries."""
    fractions = _depth_agreement(tiny_seq, 0.05)
    print(f"KITTI sensors, depth agreement within 5 %: {fractions}")
    assert min(fractions) > 0.85
    exact = _depth_agreement(tiny_seq, 0.01)
    assert max(exact) < 0.8, "no sign of the LiDAR calibration offsets"


def test_scan_on_disk_matches_renderer(tiny_seq, tmp_path):
    root = generate_world(tmp_path / "w", "tiny", seed=0, sequences=["00"], progress=False)
    disk = read_velodyne(root / "sequences" / "00" / "velodyne" / "000003.bin")
    scan, _ = tiny_seq.renderer.render_lidar(3)
    np.testing.assert_array_equal(disk, scan)


@pytest.mark.parametrize("noise", ["none", "kitti"])
def test_lidar_flow_matches_dis_flow(noise):
    """Median end-point error <= 1 px for both sensors. With the KITTI models the same bound
    holds: the beams' angular offsets (<= 6.2 mrad, f * 6.2e-3 = 0.56 px at the default scale)
    shift the predicted start and end point of a flow vector alike and cancel in their
    difference, the range noise (2 cm at >= 5 m) moves it by < 0.02 px, and the image noise of
    a 1/8-scale image (0.2-0.8 DN, sensors.py) is far below DIS's patch contrast. Measured:
    0.57 / 0.43 px (none), 0.60 / 0.41 px (kitti)."""
    world = build_sequence("00", "default", seed=0, sensor_noise=noise)
    r, calib = world.renderer, world.calib
    T = world.trajectory.T_w_cam0
    T_cam2_cam0 = np.eye(4)
    T_cam2_cam0[:3, 3] = np.linalg.solve(calib.P2[:, :3], calib.P2[:, 3])
    epes = []
    for i in (0, 40):
        img1, _ = r.render_camera(i)
        img2, dyn2 = r.render_camera(i + 1)
        scan, dyn = r.render_lidar(i)
        uv1, z1 = _project(scan, calib)
        keep = _in_image(uv1, z1, world.image_size) & ~dyn
        # Move the static points to frame i+1's camera 2 and project them.
        X_c2 = (
            scan[keep, :3].astype(np.float64) @ calib.T_cam2_velo[:3, :3].T
            + calib.T_cam2_velo[:3, 3]
        )
        T_c2b_c2a = T_cam2_cam0 @ se3_inverse(T[i + 1]) @ T[i] @ se3_inverse(T_cam2_cam0)
        Xb = X_c2 @ T_c2b_c2a[:3, :3].T + T_c2b_c2a[:3, 3]
        uvb = Xb @ calib.P2[:, :3].T
        uvb = uvb[:, :2] / uvb[:, 2:3]
        uva = uv1[keep]
        ok = _in_image(uvb, Xb[:, 2], world.image_size)
        # Visible in frame i+1 too (not occluded, not behind a moving car there).
        depth_b, dyn_b = r.cast_camera_depth(i + 1, uvb[ok])
        # Visibility with the depth tolerance of the agreement tests (1 % exact, 5 % noisy).
        vis_tol = 0.01 if noise == "none" else 0.05
        vis = (np.abs(depth_b - Xb[ok, 2]) < vis_tol * Xb[ok, 2]) & ~dyn_b
        uva, uvb = uva[ok][vis], uvb[ok][vis]
        g1 = cv2.cvtColor(img1, cv2.COLOR_RGB2GRAY)
        g2 = cv2.cvtColor(img2, cv2.COLOR_RGB2GRAY)
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        flow = dis.calc(g1, g2, None)
        col = np.clip(np.floor(uva[:, 0] + 0.5).astype(int), 0, flow.shape[1] - 1)
        row = np.clip(np.floor(uva[:, 1] + 0.5).astype(int), 0, flow.shape[0] - 1)
        pred = uvb - uva
        epe = np.linalg.norm(flow[row, col] - pred, axis=1)
        epes.append(float(np.median(epe)))
        print(
            f"frame {i}: {len(epe)} points, median EPE {np.median(epe):.3f} px, "
            f"median |flow| {np.median(np.linalg.norm(pred, axis=1)):.2f} px"
        )
    assert max(epes) <= 1.0, epes


@pytest.mark.parametrize("seq", ["00", "04"])
def test_kiss_icp_recovers_the_path(seq):
    """(c) LiDAR odometry works on the world: KISS-ICP recovers the driven path length within
    10 % and most frame-to-frame steps within 10 %. Guards against the corridor degeneracy
    (flat ground and facades parallel to the road, sampled on the same rings every frame)
    that made "no motion" a perfect ICP fit in the first version of the world."""
    pytest.importorskip("kiss_icp")
    from egofusion.evaluation.baselines import kiss_icp_poses

    world = build_sequence(seq, "default", seed=0, n_frames=40)
    scans = [world.renderer.render_lidar(i)[0] for i in range(40)]
    T = kiss_icp_poses(scans, world.calib.T_cam0_velo)
    gt = world.trajectory.T_w_cam0
    step_gt = np.diff(gt[:, :3, 3], axis=0)
    step = np.diff(T[:, :3, 3], axis=0)
    path_gt = np.linalg.norm(step_gt, axis=1).sum()
    path = np.linalg.norm(step, axis=1).sum()
    rel_step = np.linalg.norm(step - step_gt, axis=1) / np.linalg.norm(step_gt, axis=1)
    print(
        f"seq {seq}: path {path:.2f} m of {path_gt:.2f} m, median step error {np.median(rel_step):.3f}"
    )
    assert abs(path / path_gt - 1.0) < 0.10, (path, path_gt)
    assert np.median(rel_step) < 0.10, rel_step
