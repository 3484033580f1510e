"""The synthetic world's IMU (synth/imu.py): files, agreement with the poses, and noise.

The dead-reckoning checks (synth/imu_drift.py) integrate the IMU as read back from its files
(``read_imu``) from the ground-truth first pose (poses/NN.txt through calib.txt's Tr and
calib_imu_to_velo.txt) and the first record's own velocity and attitude fields, and compare
with every frame's pose. Tolerances are about five times what was measured
(docs/results/imu_drift/drift.json, shown in docs/DATA.md, "IMU"): the perfect IMU of the
default preset's sequence 10 (600 frames, 59.9 s, 451 m, a stop at a light) drifts 0.6 mm in
10 s and 2.2 cm in 59.9 s, and its attitude stays within 0.0004 deg.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from egofusion.data.kitti import (
    read_times,
    write_calib,
    write_poses,
    write_times,
)
from egofusion.data.kitti_imu import IMU_FILES, OXTS_FIELDS, has_imu, read_imu
from egofusion.data.synth import PRESETS, SENSOR_NOISE, generate_world
from egofusion.data.synth.imu import (
    GRAVITY,
    T_VELO_IMU,
    imu_measurements,
    imu_truth,
    oxts_fields,
    write_sequence_imu,
)
from egofusion.data.synth.imu_drift import (
    TERMS,
    accel_position_drift,
    dead_reckon_from_files,
    drift_figures,
    gyro_heading_drift,
    vee_skew,
)
from egofusion.data.synth.rig import T_CAM0_VELO, calibration_for
from egofusion.data.synth.sensors import ImuNoise, with_overrides
from egofusion.data.synth.trajectory import generate_trajectory

F = {name: i for i, name in enumerate(OXTS_FIELDS)}
SEQ, N_FRAMES = "10", PRESETS["default"].n_frames("10")  # 600 frames, 59.9 s


@pytest.fixture(scope="module")
def traj():
    return generate_trajectory(SEQ, N_FRAMES, 0)


@pytest.fixture(scope="module")
def truth(traj):
    return imu_truth(traj, T_CAM0_VELO)


@pytest.fixture(scope="module")
def seq_files(traj, tmp_path_factory):
    """A sequence folder with calib.txt, times.txt, poses and the perfect IMU (no images)."""
    root = tmp_path_factory.mktemp("imu")
    seq_dir = root / "sequences" / SEQ
    seq_dir.mkdir(parents=True)
    calib = calibration_for(SEQ, 0.125)
    write_calib(seq_dir / "calib.txt", calib, write_scale=True)
    write_times(seq_dir / "times.txt", traj.times)
    write_poses(root / "poses" / f"{SEQ}.txt", traj.T_w_cam0)
    write_sequence_imu(seq_dir, traj, calib.T_cam0_velo, None, 0)
    return root, seq_dir


# ----------------------------------------------------------------------------- files


def test_layout_of_a_generated_world(tmp_path):
    """Every sequence, 03 too, has oxts/ with KITTI raw's 30 fields at 100 Hz on times.txt's
    clock, from at or before the first frame to at or after the last; the world's version
    changed, the other files did not (tests/test_synth.py's determinism, the byte check in the
    docs)."""
    p = replace(PRESETS["tiny"], name="imu", sequences=("03", "04"), frames={"03": 2, "04": 2})
    world = generate_world(tmp_path / "w", p, 0, progress=False)
    for seq in p.sequences:
        d = world / "sequences" / seq
        assert has_imu(d) and sorted(f.name for f in (d / "oxts").iterdir()) == sorted(IMU_FILES)
        rec = read_imu(d)
        times = read_times(d / "times.txt")
        assert rec.fields.shape == (len(rec.times), 30)
        assert rec.times[0] <= times[0] and rec.times[-1] >= times[-1] - 1e-9
        assert rec.rate_hz == pytest.approx(100.0, rel=1e-6)
        np.testing.assert_allclose(np.diff(rec.times), 0.01, atol=1e-9)
        np.testing.assert_allclose(rec.T_velo_imu, T_VELO_IMU, atol=1e-9)
        # Level-ish road, moving car: the accelerometer reads about +g on z.
        assert abs(rec.accel[:, 2].mean() - GRAVITY) < 0.5
        status = rec.fields[:, F["pos_accuracy"] :]
        assert np.all(status == status[0])
        assert rec.fields[0, F["lat"]] == pytest.approx(49.0) and rec.fields[0, F["lon"]] == (
            pytest.approx(8.4)
        )


def test_file_round_trip(traj, truth, seq_files):
    """What read_imu gets back is what was synthesised, to the file's 10 significant digits."""
    _, seq_dir = seq_files
    rec = read_imu(seq_dir)
    np.testing.assert_allclose(rec.times, truth.times, atol=1e-9)
    np.testing.assert_allclose(rec.accel, truth.accel, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(rec.gyro, truth.gyro, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rec.fields, oxts_fields(truth, truth.accel, truth.gyro), rtol=1e-9)


def test_fields_are_consistent(truth):
    """af/al/au and wf/wl/wu are ax..az and wx..wz turned level (same norms); vf/vl/vu and vn/ve
    are one velocity; the devkit's Mercator projection of lat/lon gives back the path."""
    fld = oxts_fields(truth, truth.accel, truth.gyro)
    col = {name: fld[:, i] for name, i in F.items()}

    def norm(*names):
        return np.linalg.norm(np.stack([col[n] for n in names], -1), axis=1)

    np.testing.assert_allclose(norm("af", "al", "au"), norm("ax", "ay", "az"), rtol=1e-9)
    np.testing.assert_allclose(norm("wf", "wl", "wu"), norm("wx", "wy", "wz"), atol=1e-12)
    np.testing.assert_allclose(norm("vf", "vl", "vu"), norm("vn", "ve", "vu"), atol=1e-9)
    np.testing.assert_allclose(norm("vn", "ve", "vu"), np.linalg.norm(truth.v_w, axis=1))
    # KITTI devkit convertOxtsToPose: t = latlonToMercator(lat, lon, cos(lat0)) - t0.
    er, scale = 6378137.0, np.cos(np.deg2rad(col["lat"][0]))
    mx = scale * col["lon"] * np.pi * er / 180.0
    my = scale * er * np.log(np.tan((90.0 + col["lat"]) * np.pi / 360.0))
    t = np.stack([mx - mx[0], my - my[0], col["alt"] - col["alt"][0]], -1)
    travelled = np.linalg.norm(truth.T_w_imu[:, :3, 3] - truth.T_w_imu[0, :3, 3], axis=1)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), travelled, atol=1e-6)
    # Heading: yaw turns as the gyro's up axis says (both counter-clockwise positive).
    dyaw = np.unwrap(col["yaw"])[-1] - col["yaw"][0]
    assert dyaw == pytest.approx(np.trapezoid(col["wu"], truth.times), abs=2e-3)


def test_imu_agrees_with_the_poses_at_every_frame(traj, truth):
    """At frame times the IMU's pose is the frame's (the spline passes through the grid)."""
    T_gt = traj.T_w_cam0 @ T_CAM0_VELO @ T_VELO_IMU
    at = truth.T_w_imu[np.round(traj.times * 100).astype(int)]
    np.testing.assert_allclose(at[:, :3, 3], T_gt[:, :3, 3], atol=1e-9)
    assert np.abs(np.linalg.norm(vee_skew(np.swapaxes(at, 1, 2)[:, :3, :3] @ T_gt[:, :3, :3]),
                                 axis=1)).max() < 1e-9  # fmt: skip


def test_a_standing_car_reads_gravity_only(traj, truth):
    """Sequence 10 stops at a light: there the gyro reads 0 and the accelerometer |g|."""
    v = np.interp(truth.times, traj.motion.t, traj.motion.speed)
    still = v < 1e-9
    inner = still & np.roll(still, 10) & np.roll(still, -10)  # 0.1 s inside the stop
    assert inner.sum() >= 50
    assert np.abs(truth.gyro[inner]).max() < 1e-9
    assert np.abs(np.linalg.norm(truth.accel[inner], axis=1) - GRAVITY).max() < 1e-6


# ----------------------------------------------------------------------------- dead reckoning


def test_perfect_imu_dead_reckons_the_poses(seq_files):
    """Tolerances (about 5x the measured 0.6 mm / 2.2 cm / 0.0004 deg): position within 3 mm
    over the first 10 s and 0.12 m over the 59.9 s; attitude within 0.002 deg throughout."""
    T, T_gt = dead_reckon_from_files(*seq_files)
    pos = np.linalg.norm(T[:, :3, 3] - T_gt[:, :3, 3], axis=1)
    rot = np.rad2deg(
        np.linalg.norm(vee_skew(np.swapaxes(T_gt[:, :3, :3], 1, 2) @ T[:, :3, :3]), axis=1)
    )
    assert pos[:101].max() < 3e-3, f"position error {pos[:101].max():.4f} m in the first 10 s"
    assert pos.max() < 0.12, f"position error {pos.max():.3f} m over {len(pos) / 10:.0f} s"
    assert rot.max() < 2e-3, f"attitude error {rot.max():.5f} deg"
    # Not vacuous: the car went somewhere and turned.
    assert np.linalg.norm(T_gt[-1, :3, 3] - T_gt[0, :3, 3]) > 100.0


def test_noise_none_is_perfect_and_kitti_is_not(truth):
    assert SENSOR_NOISE["none"].imu is None and SENSOR_NOISE["kitti"].imu == ImuNoise()
    a, g = imu_measurements(truth, SENSOR_NOISE["none"].imu, 0, SEQ)
    np.testing.assert_array_equal(a, truth.accel)
    np.testing.assert_array_equal(g, truth.gyro)
    a1, g1 = imu_measurements(truth, ImuNoise(), 0, SEQ)
    a2, g2 = imu_measurements(truth, ImuNoise(), 0, SEQ)
    np.testing.assert_array_equal(a1, a2)  # deterministic in (seed, sequence)
    assert not np.array_equal(a1, imu_measurements(truth, ImuNoise(), 1, SEQ)[0])
    assert not np.array_equal(a1, truth.accel) and not np.array_equal(g1, truth.gyro)
    quiet = with_overrides(SENSOR_NOISE["kitti"], imu={"accel_white": 0.0})
    assert quiet.imu.accel_white == 0.0 and quiet.imu.gyro_white == ImuNoise().gyro_white
    assert with_overrides(SENSOR_NOISE["kitti"], camera={"read_noise_e": 0.0}).imu == ImuNoise()


def test_white_noise_is_a_continuous_density(truth):
    """The table's white-noise figures are densities (GTSAM's convention): a 100 Hz sample's
    sigma is density / sqrt(0.01 s), ten times the figure. Differences of consecutive errors
    cancel the slow bias terms: their spread is sqrt(2) sigma (within 5 %, 18k draws)."""
    noise = ImuNoise()
    a, g = imu_measurements(truth, noise, 3, SEQ)
    dt = 0.01
    for meas, true, q in ((a, truth.accel, noise.accel_white), (g, truth.gyro, noise.gyro_white)):
        err = meas - true
        # The scale factor's share (0.1 % of the signal) changes slowly too; differences of it
        # are far below the white noise.
        sigma = np.diff(err, axis=0).std() / np.sqrt(2.0)
        assert sigma == pytest.approx(q / np.sqrt(dt), rel=0.05)


@pytest.mark.parametrize("term", TERMS)
def test_gyro_heading_drift_matches_the_noise_figures(truth, term):
    """Heading drift of the noisy gyro over 30 s, RMS over 12 seeds, against what its figures
    predict (``imu_drift.gyro_heading_drift``: b t for a constant bias b, q sqrt(t) for white
    noise of density q, q_b sqrt(t^3 / 3) for a bias walk, s times the heading turned for a scale
    factor; all together the root sum of squares). Each within a factor of 2: the RMS of 12
    normal draws falls below sigma / 2 with probability 0.004 and above 2 sigma with 3e-6
    (chi-square, 12 degrees of freedom); the measured ratios are in docs/DATA.md."""
    t = 30.0
    rms, predicted = gyro_heading_drift(truth, term, SEQ, span_s=t, seeds=range(12))
    assert 0.5 < rms / predicted < 2.0, (
        f"{term}: heading drift RMS {np.rad2deg(rms):.4g} deg after {t:.0f} s, predicted "
        f"{np.rad2deg(predicted):.4g} deg"
    )


def test_accelerometer_white_noise_position_drift(truth):
    """With a perfect gyro, accelerometer white noise of density q gives a position error of
    RMS q sqrt(t^3) (3 axes, q^2 t^3 / 3 each): after 30 s, 12 seeds (36 draws: outside a
    factor of 2 with probability 1e-6), within a factor of 2."""
    rms, predicted = accel_position_drift(truth, SEQ, span_s=30.0, seeds=range(12))
    assert 0.5 < rms / predicted < 2.0, f"position drift RMS {rms:.3f} m, predicted {predicted:.3f}"


@pytest.mark.slow
@pytest.mark.parametrize("seq,n_frames", [("00", 120), ("10", 600), ("00", 4541)])
def test_drift_figures_of_the_docs(seq, n_frames, tmp_path):
    """docs/DATA.md's IMU figures (``benchmarks/imu_drift.py`` writes them; printed here with
    -s): holds the perfect IMU to its tolerances and the noisy one to drifting far more."""
    rows = drift_figures(seq, n_frames, tmp_path)
    for r in rows:
        print(seq, n_frames, r["imu"], f"{r['length_m']:.0f} m", *(
            f"{k}: pos {r[k]['position_m']:.3g} m rot {r[k]['attitude_deg']:.3g} deg heading "
            f"{r[k]['heading_deg']:.3g} deg" for k in ("10s", "60s", "all")))  # fmt: skip
    perfect, noisy = rows[0], rows[1:]
    assert perfect["10s"]["position_m"] < 3e-3 and perfect["all"]["attitude_deg"] < 2e-3
    assert perfect["60s"]["position_m"] < 0.12
    assert all(r["10s"]["position_m"] > 30 * perfect["10s"]["position_m"] for r in noisy)
