"""The sensor models of the synthetic world (sensors.py): the noise is there, at KITTI's level.

Each test states the range it accepts and where that range comes from (REFERENCE.md's real-scan
statistics, the HDL-64E datasheet, photon statistics).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from egofusion.data.synth import PRESETS, build_sequence, world_dir
from egofusion.data.synth.sensors import (
    SENSOR_NOISE,
    CameraNoise,
    Exposure,
    expose,
    get_sensor_noise,
    road_plane_spread,
    se3_exp,
    se3_log,
    sweep_offsets,
    vignetting_map,
    with_overrides,
)


@pytest.fixture(scope="module")
def pair():
    """Sequence 00 of the tiny preset with perfect and with KITTI sensors."""
    return (
        build_sequence("00", "tiny", seed=0, sensor_noise="none"),
        build_sequence("00", "tiny", seed=0, sensor_noise="kitti"),
    )


def test_road_plane_residual(pair):
    """REFERENCE.md: real KITTI scans spread 0.9-3.0 cm about the road plane 4-12 m ahead,
    perfect synthetic ones 0.5 cm. The KITTI models must land inside the real range."""
    exact, noisy = pair
    s_exact = [road_plane_spread(exact.renderer.render_lidar(i)[0]) for i in (2, 7)]
    s_noisy = [road_plane_spread(noisy.renderer.render_lidar(i)[0]) for i in (2, 7)]
    print(f"road-plane spread cm: perfect {np.round(100 * np.array(s_exact), 2)}, "
          f"kitti {np.round(100 * np.array(s_noisy), 2)}")  # fmt: skip
    assert max(s_exact) < 0.007
    assert 0.009 <= min(s_noisy) and max(s_noisy) <= 0.030


def test_dropped_returns_and_reflectance(pair):
    """Soft detection threshold and glass: 1-15 % fewer returns than the perfect sensor's hard
    threshold (real HDL-64E scans miss dark and glass surfaces, not whole sectors), and the
    reflectance column stays in [0, 1] with material contrast (paint and signs >> asphalt)."""
    exact, noisy = pair
    n_exact = np.mean([len(exact.renderer.render_lidar(i)[0]) for i in (2, 7)])
    n_noisy = np.mean([len(noisy.renderer.render_lidar(i)[0]) for i in (2, 7)])
    dropped = 1.0 - n_noisy / n_exact
    print(f"returns: perfect {n_exact:.0f}, kitti {n_noisy:.0f}, dropped {100 * dropped:.1f} %")
    assert 0.01 <= dropped <= 0.15
    refl = noisy.renderer.render_lidar(2)[0][:, 3]
    assert refl.min() >= 0.0 and refl.max() <= 1.0
    assert np.percentile(refl, 99) > 0.5 and np.percentile(refl, 10) < 0.2


def test_image_noise_level():
    """Shot + read noise at a half-scale image: a pixel bins 4 native pixels (full well 40,000 e-,
    read noise 24 e-). At the mean level 0.35 that is sqrt(14,000) e- = 0.3 % of full scale,
    0.8 DN after the gamma; with 8-bit rounding on top the measured difference between a
    noisy and a noise-free exposure of the same frame must be 0.5-2 DN."""
    p = replace(PRESETS["tiny"], name="half", scale=0.5, supersample=1)
    quiet = with_overrides(SENSOR_NOISE["kitti"], camera={"shot_noise": False, "read_noise_e": 0.0})
    a = build_sequence("04", p, 0, n_frames=3, sensor_noise="kitti").renderer.render_camera(1)[0]
    b = build_sequence("04", p, 0, n_frames=3, sensor_noise=quiet).renderer.render_camera(1)[0]
    d = a.astype(float) - b.astype(float)
    mid = (b > 20) & (b < 235)  # away from clipping
    print(f"image noise: {d[mid].std():.2f} DN")
    assert 0.5 <= d[mid].std() <= 2.0


def test_expose_follows_photon_statistics():
    cam = CameraNoise()
    rng = np.random.default_rng(0)
    flat = np.full((200, 200, 3), 0.25)
    out = expose(cam, flat, Exposure(cam.exposure_ref_s, 1.0), 1.0, rng)
    e = 0.25 * cam.full_well_e
    expected = np.sqrt(e + cam.read_noise_e**2) / cam.full_well_e
    assert out.std() == pytest.approx(expected, rel=0.05)
    assert out.mean() == pytest.approx(0.25, abs=1e-3)
    bright = expose(cam, np.full((10, 10, 3), 3.0), Exposure(cam.exposure_ref_s, 1.0), 1.0, rng)
    assert (bright == 1.0).all(), "saturation clips at the full well"


def test_camera_effects(pair):
    """Vignetting 30 % at the corner; saturated sky with KITTI sensors, none without; auto
    exposure that varies between frames and between sequences."""
    exact, noisy = pair
    v = vignetting_map(CameraNoise(), (155, 47), (77.0, 23.0))
    assert v[23, 77] == pytest.approx(1.0, abs=1e-3) and 0.69 < v.min() < 0.72
    img_e, img_n = exact.renderer.render_camera(3)[0], noisy.renderer.render_camera(3)[0]
    assert (img_e == 255).mean() == 0.0
    assert (img_n == 255).mean() > 0.01
    bias_00 = noisy.renderer.ae_bias
    bias_09 = build_sequence("09", "tiny", 0, sensor_noise="kitti").renderer.ae_bias
    assert np.ptp(bias_00) > 0.02, "exposure varies frame to frame"
    assert abs(bias_00.mean() - bias_09.mean()) > 0.02, "and between sequences"


def test_motion_blur_follows_speed_and_exposure(pair):
    """At KITTI's 2 ms the smear stays under a pixel at 1/8 scale (only the nearest road at the
    bottom corners moves by more than 0.2 px: a small change); a 50 ms exposure at the same
    speed smears the image: 10 times the change and less high-frequency energy."""
    _, noisy = pair
    r = noisy.renderer
    W, H = r.image_size
    origin, dirs = r.camera_origin_dirs(5)
    hits = r.cast(5, origin, dirs)
    img = np.random.default_rng(0).random((H, W, 3))
    short, long = r._motion_blur(5, img, hits, 0.002), r._motion_blur(5, img, hits, 0.05)
    change_short, change_long = np.abs(short - img).mean(), np.abs(long - img).mean()
    assert change_short < 0.02 and change_long > 10 * change_short
    assert np.abs(np.diff(long, axis=1)).mean() < 0.85 * np.abs(np.diff(img, axis=1)).mean()


def test_rolling_sweep():
    """Uncompensated sweeps (kitti-unsynced) move returns behind the car by about the distance
    driven in half a sweep; the default's 10 % residual leaves a tenth of that; points ahead
    (fired at the frame's stamp) stay put."""
    a = build_sequence("04", "tiny", 0, sensor_noise="kitti").renderer  # straight, 14.6 m/s
    b = build_sequence("04", "tiny", 0, sensor_noise="kitti-unsynced").renderer
    sa, sb = a.render_lidar(4)[0], b.render_lidar(4)[0]
    assert sa.shape == sb.shape  # same beams, same random draws: only the compensation differs
    az = np.arctan2(sa[:, 1], sa[:, 0])
    shift = np.linalg.norm(sa[:, :3] - sb[:, :3], axis=1)
    speed = np.linalg.norm(np.diff(a.T_w_cam0[4:6, :3, 3], axis=0)) / 0.1
    behind = np.abs(az) > np.deg2rad(170)
    ahead = np.abs(az) < np.deg2rad(5)
    expected = 0.9 * speed * 0.05  # (1 - residual) * v * half a sweep
    assert np.median(shift[behind]) == pytest.approx(expected, rel=0.15)
    assert np.median(shift[ahead]) < 0.05 * expected


def test_se3_exp_log_roundtrip_and_sweep_times():
    xi = np.array([0.3, -0.1, 1.2, 0.05, -0.2, 0.1])
    np.testing.assert_allclose(se3_log(se3_exp(xi)), xi, atol=1e-10)
    tau = sweep_offsets(8)
    assert tau[0] == 0.0 and tau[2] == pytest.approx(-0.025) and tau[6] == pytest.approx(0.025)


def test_noise_names_and_world_folders(tmp_path):
    assert get_sensor_noise(None).name == "kitti"
    with pytest.raises(KeyError, match="known: kitti, none"):
        get_sensor_noise("perfect")
    assert world_dir(tmp_path, "tiny", 0).name == "tiny-seed0"
    assert world_dir(tmp_path, "tiny", 0, "none").name == "tiny-seed0-none"
