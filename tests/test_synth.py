"""The synthetic KITTI world: layout, calibration, determinism, CLI, atomic generation, motion."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from egofusion.data.kitti import read_calib, read_image, read_poses, read_times, read_velodyne
from egofusion.data.synth import (
    MANIFEST,
    PRESETS,
    ensure_world,
    generate_world,
    is_complete,
    parse_sequences,
    world_dir,
)
from egofusion.data.synth.cli import main as synth_main
from egofusion.data.synth.trajectory import generate_trajectory, motion_stats

TINY = PRESETS["tiny"]


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    return generate_world(tmp_path_factory.mktemp("synth") / "tiny", "tiny", seed=0, progress=False)


def test_layout_and_counts(world):
    assert json.loads((world / MANIFEST).read_text())["sequences"] == list(TINY.sequences)
    for seq in TINY.sequences:
        d = world / "sequences" / seq
        n = TINY.n_frames(seq)
        assert sorted(p.name for p in (d / "image_2").iterdir()) == [
            f"{i:06d}.png" for i in range(n)
        ]
        assert len(read_times(d / "times.txt")) == n
        np.testing.assert_allclose(read_times(d / "times.txt"), 0.1 * np.arange(n), atol=1e-9)
        poses = read_poses(world / "poses" / f"{seq}.txt")
        assert poses.shape == (n, 4, 4)
        np.testing.assert_array_equal(poses[0], np.eye(4))
        if seq == "03":
            assert not (d / "velodyne").exists()
        else:
            bins = sorted((d / "velodyne").iterdir())
            assert len(bins) == n
            scan = read_velodyne(bins[0])
            assert scan.dtype == np.float32 and scan.shape[1] == 4 and len(scan) > 1000
            assert np.linalg.norm(scan[:, :3], axis=1).max() <= TINY.lidar_range + 1e-3
            assert 0.0 <= scan[:, 3].min() and scan[:, 3].max() <= 1.0


def test_calibration_and_image_sizes(world):
    for seq in TINY.sequences:
        d = world / "sequences" / seq
        calib = read_calib(d / "calib.txt")
        assert calib.scale == TINY.scale
        assert "S:" in (d / "calib.txt").read_text()
        img = read_image(d / "image_2" / "000000.png")
        if int(seq) <= 2:
            assert img.shape == (47, 155, 3)
            fx, cx, cy, tx = 718.856, 607.1928, 185.2157, 45.38225
        else:
            assert img.shape == (46, 153, 3)
            fx, cx, cy, tx = 707.0912, 601.8873, 183.1104, 46.88783
        s = TINY.scale
        np.testing.assert_allclose(calib.P2[0, [0, 2, 3]], [fx * s, cx * s, tx * s], rtol=1e-9)
        np.testing.assert_allclose(calib.P2[1, [1, 2]], [fx * s, cy * s], rtol=1e-9)
        assert img.dtype == np.uint8 and img.std() > 10  # textured, not blank


def test_determinism(world, tmp_path):
    again = generate_world(tmp_path / "again", "tiny", seed=0, sequences=["09"], progress=False)
    other = generate_world(tmp_path / "other", "tiny", seed=1, sequences=["09"], progress=False)
    for rel in (
        "poses/09.txt",
        "sequences/09/image_2/000004.png",
        "sequences/09/velodyne/000004.bin",
    ):
        assert (again / rel).read_bytes() == (world / rel).read_bytes(), rel
        assert (other / rel).read_bytes() != (world / rel).read_bytes(), rel


def test_cli(tmp_path):
    out = tmp_path / "cli"
    assert (
        synth_main(["--preset", "tiny", "--out", str(out), "--sequences", "03,10", "--no-progress"])
        == 0
    )
    assert sorted(p.name for p in (out / "sequences").iterdir()) == ["03", "10"]
    assert is_complete(out, "tiny", 0, ["03", "10"])
    assert parse_sequences("00-02,09") == ["00", "01", "02", "09"]
    with pytest.raises(SystemExit):
        synth_main(["--preset", "tiny", "--out", str(out), "--sequences", "x-y"])


def test_ensure_world_completes_killed_generation(world, tmp_path):
    target = world_dir(tmp_path, "tiny", 0)
    target.parent.mkdir(parents=True)
    shutil.copytree(world, target)
    assert ensure_world(tmp_path, "tiny", 0) == target  # complete: reused as is
    # A killed run: no manifest, a frame missing, a stale temporary sibling of a dead process.
    (target / MANIFEST).unlink()
    (target / "sequences" / "00" / "image_2" / "000009.png").unlink()
    stale = target.parent / f".{target.name}.tmp-999999999-deadbeef"
    stale.mkdir()
    assert not is_complete(target, "tiny", 0)
    assert ensure_world(tmp_path, "tiny", 0, progress=False) == target
    assert is_complete(target, "tiny", 0)
    assert (target / "sequences" / "00" / "image_2" / "000009.png").exists()
    assert not stale.exists()
    rel = "sequences/10/image_2/000005.png"
    assert (target / rel).read_bytes() == (world / rel).read_bytes()


@pytest.mark.parametrize("seed", [0, 1])
def test_motion_statistics_default_preset(seed):
    p = PRESETS["default"]
    stats = {
        s: motion_stats(generate_trajectory(s, p.n_frames(s), seed).T_w_cam0) for s in p.sequences
    }
    assert stats["01"]["speed_mean"] > 18.0
    assert stats["04"]["yaw_rate_max"] < 2.0
    for s in ("00", "03", "05", "07", "08", "10"):  # residential: KITTI means 6.3-8.2 m/s
        assert 6.0 <= stats[s]["speed_mean"] <= 11.0, (s, stats[s])
    assert max(st["yaw_rate_max"] for st in stats.values()) > 30.0
    pitches = [st["pitch_max_abs"] for st in stats.values()]
    assert max(pitches) < 10.0 and max(pitches) > 0.5


def test_motion_statistics_full_length():
    """At KITTI length the per-sequence statistics follow the REFERENCE table."""
    st = motion_stats(generate_trajectory("00", 4541, 0).T_w_cam0)
    assert abs(st["speed_mean"] - 8.2) < 0.5
    assert 35.0 < st["yaw_rate_max"] < 50.0
    assert abs(st["length_m"] - 3722) < 300
