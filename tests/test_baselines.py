"""Baselines: the mean-motion prior and the real KISS-ICP pipeline, with its on-disk cache."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from egofusion.data.kitti import KittiFormatError, open_sequence, write_velodyne
from egofusion.evaluation import baselines
from egofusion.evaluation.baselines import (
    kiss_icp_cache_path,
    kiss_icp_config,
    kiss_icp_poses,
    kiss_icp_trajectory_cached,
    mean_motion_trajectory,
    run_kiss_icp,
)
from egofusion.geometry import se3_inverse
from egofusion.testing.kitti_fixture import KITTI_T_CAM0_VELO, write_kitti_sequence

# --------------------------------------------------------------------------- mean motion


def test_mean_motion_straight_line_along_z():
    T = mean_motion_trajectory(np.array([0.0, 1.0, 0.0]), 11)
    assert T.shape == (11, 4, 4)
    np.testing.assert_allclose(T[0], np.eye(4))
    np.testing.assert_allclose(T[:, 2, 3], np.arange(11.0))
    np.testing.assert_allclose(T[:, 0, 3], 0.0)
    np.testing.assert_allclose(T[:, :3, :3], np.broadcast_to(np.eye(3), (11, 3, 3)))


def test_mean_motion_lateral_target_and_turn():
    # (1, 0, 0) is a pure sideways step (x right): a straight line of length N-1 along x.
    T = mean_motion_trajectory([1.0, 0.0, 0.0], 6)
    np.testing.assert_allclose(T[-1, :3, 3], [5.0, 0.0, 0.0])
    # A constant yaw closes a circle after 2*pi / dyaw steps.
    T = mean_motion_trajectory([0.0, 1.0, 2 * np.pi / 8], 9)
    np.testing.assert_allclose(T[-1], np.eye(4), atol=1e-9)


def test_mean_motion_rejects_bad_input():
    with pytest.raises(ValueError, match="3 finite"):
        mean_motion_trajectory([1.0, 0.0], 5)
    with pytest.raises(ValueError, match="n_frames"):
        mean_motion_trajectory([0.0, 1.0, 0.0], 0)
    assert mean_motion_trajectory([0.0, 1.0, 0.0], 1).shape == (1, 4, 4)


# --------------------------------------------------------------------------- KISS-ICP on a toy world


def _toy_world(rng: np.random.Generator) -> np.ndarray:
    """Static points ``(P, 3)`` in the velodyne frame of frame 0: ground, two walls, poles, boxes."""
    parts = []
    n = 60_000
    parts.append(np.c_[rng.uniform(-40, 80, n), rng.uniform(-12, 12, n), np.full(n, -1.73)])
    for y in (-12.0, 12.0):  # side walls with a corrugation so they carry x information too
        x = rng.uniform(-40, 80, n // 2)
        z = rng.uniform(-1.73, 3.0, n // 2)
        parts.append(np.c_[x, y + 0.5 * np.sign(np.sin(x / 3.0)), z])
    for cx, cy in rng.uniform([-30, -9], [70, 9], size=(25, 2)):  # poles, radius 0.3 m
        a = rng.uniform(0, 2 * np.pi, 800)
        parts.append(
            np.c_[cx + 0.3 * np.cos(a), cy + 0.3 * np.sin(a), rng.uniform(-1.73, 3.0, 800)]
        )
    return np.concatenate(parts)


def _toy_scans(n_frames: int, step: float = 1.0, points: int = 12_000, seed: int = 0):
    """Scans ``(M, 4)`` float32 of the toy world from a sensor moving ``step`` m/frame along x."""
    rng = np.random.default_rng(seed)
    world = _toy_world(rng)
    scans = []
    for i in range(n_frames):
        local = world - np.array([i * step, 0.0, 0.0])
        local = local[np.linalg.norm(local, axis=1) < 50.0]
        pick = local[rng.choice(len(local), size=min(points, len(local)), replace=False)]
        pick = pick + rng.normal(0, 0.01, pick.shape)  # 1 cm sensor noise
        scans.append(np.c_[pick, rng.uniform(0, 1, len(pick))].astype(np.float32))
    return scans


def _gt_cam0(n_frames: int, step: float = 1.0) -> np.ndarray:
    T_w_velo = np.tile(np.eye(4), (n_frames, 1, 1))
    T_w_velo[:, 0, 3] = step * np.arange(n_frames)
    return KITTI_T_CAM0_VELO @ T_w_velo @ se3_inverse(KITTI_T_CAM0_VELO)


def test_kiss_icp_recovers_straight_motion():
    n = 12
    result = run_kiss_icp(_toy_scans(n), KITTI_T_CAM0_VELO, max_range=60.0)
    T = result.poses
    assert T.shape == (n, 4, 4)
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-12)
    # velodyne +x is cam0 +z: the car drives forward.
    assert np.all(np.diff(T[:, 2, 3]) > 0.5)
    path = n - 1.0
    err = np.linalg.norm(T[:, :3, 3] - _gt_cam0(n)[:, :3, 3], axis=1)
    assert err.max() < 0.05 * path, err
    assert result.frame_seconds.shape == (n,) and np.all(result.frame_seconds > 0)
    assert np.all(result.points == 12_000)
    # The thin wrapper returns the same poses (KISS-ICP is deterministic).
    np.testing.assert_allclose(
        kiss_icp_poses(_toy_scans(n), KITTI_T_CAM0_VELO, max_range=60.0), T, atol=1e-9
    )


def test_kiss_icp_needs_calibration_for_plain_scans():
    with pytest.raises(ValueError, match="T_cam0_velo"):
        kiss_icp_poses(_toy_scans(2, points=500))
    with pytest.raises(ValueError, match=r"\(M, 4\)"):
        kiss_icp_poses([np.zeros((10, 5), np.float32)], np.eye(4))


# --------------------------------------------------------------------------- on-disk sequences


@pytest.fixture()
def toy_root(tmp_path):
    """A 6-frame KITTI-layout sequence whose scans are the toy world's (seq 00)."""
    root = tmp_path / "kitti"
    write_kitti_sequence(root, "00", n_frames=6, points_per_scan=50)
    for i, scan in enumerate(_toy_scans(6, points=4000)):
        write_velodyne(root / "sequences" / "00" / "velodyne" / f"{i:06d}.bin", scan)
    return root


def test_kiss_icp_from_sequence_uses_its_calibration(toy_root):
    seq = open_sequence(toy_root, "00")
    T = kiss_icp_poses(seq, max_range=60.0)
    assert T.shape == (6, 4, 4)
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-12)
    assert np.linalg.norm(T[-1, :3, 3] - _gt_cam0(6)[-1, :3, 3]) < 0.25


def test_cache_written_then_reused(toy_root, tmp_path, monkeypatch):
    seq = open_sequence(toy_root, "00")
    cache = tmp_path / "cache"
    first = kiss_icp_trajectory_cached(seq, cache, max_range=60.0)
    path = kiss_icp_cache_path(seq, cache, kiss_icp_config(max_range=60.0))
    assert path.is_file() and path.parent == cache / "baselines" / "kiss_icp"
    assert path.name.startswith("00-")
    assert path.with_suffix(".json").is_file()
    rows = np.loadtxt(path)
    assert rows.shape == (6, 12)
    assert not list(path.parent.glob("*.tmp"))

    def boom(*args, **kwargs):
        raise AssertionError("KISS-ICP must not run on a cache hit")

    monkeypatch.setattr(baselines, "run_kiss_icp", boom)
    again = kiss_icp_trajectory_cached(open_sequence(toy_root, "00"), cache, max_range=60.0)
    np.testing.assert_array_equal(again, first)
    # Another configuration is another key, so it has to compute.
    with pytest.raises(AssertionError, match="cache hit"):
        kiss_icp_trajectory_cached(seq, cache, max_range=50.0)


def test_cache_key_follows_inputs(tmp_path):
    cfg = kiss_icp_config()
    root = tmp_path / "a"
    write_kitti_sequence(root, "00", n_frames=3)
    key = kiss_icp_cache_path(open_sequence(root, "00"), tmp_path, cfg).name
    assert key == kiss_icp_cache_path(open_sequence(root, "00"), tmp_path, cfg).name
    # More scan bytes, other frame count, other root, other config: all change the key.
    write_kitti_sequence(root, "00", n_frames=3, points_per_scan=401)
    assert kiss_icp_cache_path(open_sequence(root, "00"), tmp_path, cfg).name != key
    write_kitti_sequence(tmp_path / "b", "00", n_frames=4)
    other = open_sequence(tmp_path / "b", "00")
    assert kiss_icp_cache_path(other, tmp_path, cfg).name != key
    assert (
        kiss_icp_cache_path(other, tmp_path, cfg).name
        != kiss_icp_cache_path(other, tmp_path, kiss_icp_config(voxel_size=0.5)).name
    )


def test_cache_rejects_sequence_without_velodyne(tmp_path):
    write_kitti_sequence(tmp_path, "03", n_frames=3, with_velodyne=False)
    seq = open_sequence(tmp_path, "03")
    with pytest.raises(KittiFormatError, match="no velodyne"):
        kiss_icp_trajectory_cached(seq, tmp_path / "cache")
    with pytest.raises(KittiFormatError, match="no velodyne"):
        kiss_icp_poses(seq)
    assert not (tmp_path / "cache").exists()


# --------------------------------------------------------------------------- synthetic world


@pytest.fixture(scope="module")
def tiny_world(tmp_path_factory):
    synth = pytest.importorskip("egofusion.data.synth")
    generate_world = getattr(synth, "generate_world", None)
    if generate_world is None:
        pytest.skip("egofusion.data.synth.generate_world is not available yet")
    out = tmp_path_factory.mktemp("synth") / "tiny"
    return generate_world(out, preset="tiny", seed=0, sequences=["00"], progress=False)


def test_kiss_icp_on_tiny_synthetic_world_contract(tiny_world, tmp_path):
    seq = open_sequence(tiny_world, "00")
    T = kiss_icp_trajectory_cached(seq, tmp_path / "cache")
    assert T.shape == seq.poses.shape
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-9)
    assert np.all(np.diff(T[:, 2, 3]) > 0)  # forward is +z in cam0
    assert np.abs(T[:, 0, 3]).max() < 0.5 * T[-1, 2, 3]


def test_kiss_icp_on_tiny_synthetic_world_accuracy(tiny_world, tmp_path):
    seq = open_sequence(tiny_world, "00")
    gt = seq.poses
    T = kiss_icp_trajectory_cached(seq, tmp_path / "cache")
    path = float(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1).sum())
    err = np.linalg.norm(T[:, :3, 3] - gt[:, :3, 3], axis=1)
    assert path > 0 and err.max() < 0.1 * path, (err.max(), path)


# --------------------------------------------------------------------------- cache key, concurrency


def test_cache_key_covers_every_scan_file(tmp_path):
    cfg = kiss_icp_config()
    root = tmp_path / "a"
    write_kitti_sequence(root, "00", n_frames=5)
    key = kiss_icp_cache_path(open_sequence(root, "00"), tmp_path, cfg).name
    scan = root / "sequences" / "00" / "velodyne" / "000002.bin"
    st = scan.stat()
    os.utime(scan, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # same bytes, newer file
    moved = kiss_icp_cache_path(open_sequence(root, "00"), tmp_path, cfg).name
    assert moved != key
    capped = kiss_icp_cache_path(open_sequence(root, "00"), tmp_path, cfg, max_frames=3).name
    assert capped != moved


def test_cached_max_frames_keeps_the_first_frames(toy_root, tmp_path):
    seq = open_sequence(toy_root, "00")
    full = kiss_icp_trajectory_cached(seq, tmp_path / "cache", max_range=60.0)
    first4 = kiss_icp_trajectory_cached(seq, tmp_path / "cache", max_range=60.0, max_frames=4)
    assert first4.shape == (4, 4, 4)
    np.testing.assert_allclose(first4, full[:4], atol=1e-6)


_WORKER = """
import json, os, sys, time
from egofusion.data.kitti import open_sequence
from egofusion.evaluation import baselines
real = baselines.run_kiss_icp
def counted(*a, **k):
    with open(sys.argv[3], "a") as f:
        f.write(f"{os.getpid()}\\n")
    return real(*a, **k)
baselines.run_kiss_icp = counted
start = float(sys.argv[4])
while time.time() < start:
    time.sleep(0.001)
T = baselines.kiss_icp_trajectory_cached(open_sequence(sys.argv[1], "00"), sys.argv[2], max_range=60.0)
print(json.dumps(T[-1].tolist()))
"""


def test_processes_started_together_run_kiss_icp_once(toy_root, tmp_path):
    cache, marker = tmp_path / "cache", tmp_path / "runs.log"
    start = time.time() + 4.0
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _WORKER, str(toy_root), str(cache), str(marker), str(start)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(3)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    last = {out.strip().splitlines()[-1] for out, _ in outs}
    assert len(last) == 1  # all read the same file
    assert len(marker.read_text().splitlines()) == 1
    assert not list((cache / "baselines" / "kiss_icp").glob("*.tmp-*"))
