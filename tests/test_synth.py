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
from egofusion.data.synth.presets import KITTI_FRAMES
from egofusion.data.synth.trajectory import (
    FRAME_DT,
    MOTION_PROFILES,
    generate_trajectory,
    motion_stats,
    slow_step_counts,
)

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
    # Residential: KITTI means 6.3-8.2 m/s, stops included. A 12 s window (6 s for 03) that
    # holds one of their stops averages lower (07, 03: down to about 5.4 m/s).
    for s in ("00", "03", "05", "07", "08", "10"):
        assert 5.0 <= stats[s]["speed_mean"] <= 11.0, (s, stats[s])
    assert max(st["yaw_rate_max"] for st in stats.values()) > 30.0
    pitches = [st["pitch_max_abs"] for st in stats.values()]
    assert max(pitches) < 10.0 and max(pitches) > 0.5


def test_motion_statistics_full_length():
    """At KITTI length the per-sequence statistics follow the REFERENCE table."""
    st = motion_stats(generate_trajectory("00", 4541, 0).T_w_cam0)
    assert abs(st["speed_mean"] - 8.2) < 0.5
    assert 35.0 < st["yaw_rate_max"] < 50.0
    assert abs(st["length_m"] - 3722) < 300


# REFERENCE.md, "Stops and slow traffic": shares of planar frame steps below 0.1 / 0.3 / 0.5 m
# of the real poses files (the same numbers as MOTION_PROFILES' slow_shares, kept apart here so
# that a changed profile cannot move its own target).
KITTI_SLOW_SHARES = {
    "00": (0.006, 0.030, 0.136), "01": (0.0, 0.0, 0.0), "02": (0.0, 0.003, 0.015),
    "03": (0.019, 0.108, 0.175), "04": (0.0, 0.0, 0.0), "05": (0.028, 0.055, 0.187),
    "06": (0.0, 0.0, 0.035), "07": (0.083, 0.196, 0.343), "08": (0.013, 0.064, 0.176),
    "09": (0.0, 0.002, 0.012), "10": (0.041, 0.134, 0.193),
}  # fmt: skip


def _assert_slow_shares(seq: str, T_w_cam: np.ndarray) -> None:
    """Counts of steps below 0.1 / 0.3 / 0.5 m within a factor of 2 of KITTI's shares, the bounds
    rounded outwards to whole frames (a 119-step sequence cannot hold 0.6 % exactly); a real
    share of 0 allows none."""
    steps = len(T_w_cam) - 1
    target = steps * np.asarray(KITTI_SLOW_SHARES[seq])
    got = slow_step_counts(T_w_cam)
    lo, hi = np.floor(target / 2), np.ceil(2 * target)
    assert np.all((got >= lo) & (got <= hi)), (seq, got, target)


def test_slow_shares_match_reference():
    assert {s: p.slow_shares for s, p in MOTION_PROFILES.items()} == KITTI_SLOW_SHARES


# 03 (no LiDAR, not in the dataset) has 60 frames at the default preset: 6 s cannot hold its
# 1.1 / 6.4 / 10.3 frames below 0.1 / 0.3 / 0.5 m at A_MAX (it gets 0 / 8 / 22, the last one
# frame above 2x); at KITTI length it matches (test below).
@pytest.mark.parametrize("seq", [s for s in KITTI_FRAMES if s != "03"])
def test_stops_and_slow_traffic_default_preset(seq):
    """Issue 23 item 2: each sequence of the default world stops, creeps and slows like its
    KITTI counterpart (REFERENCE.md shares, factor 2)."""
    p = PRESETS["default"]
    _assert_slow_shares(seq, generate_trajectory(seq, p.n_frames(seq), 0).T_w_cam0)


@pytest.mark.parametrize("seq", ["00", "03", "07"])
def test_stops_and_slow_traffic_full_length(seq):
    _assert_slow_shares(seq, generate_trajectory(seq, KITTI_FRAMES[seq], 0).T_w_cam0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_stops_and_slow_traffic_full_length_all(seed):
    for seq, n in KITTI_FRAMES.items():
        _assert_slow_shares(seq, generate_trajectory(seq, n, seed).T_w_cam0)


def _frame_speed_accel(T_w_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    step = np.linalg.norm(np.diff(T_w_cam[:, [0, 2], 3], axis=0), axis=1)
    v = step / FRAME_DT
    return v, np.diff(v) / FRAME_DT


@pytest.mark.parametrize("seed", [0, 1])
def test_accelerations_are_a_drivers(seed):
    """Longitudinal acceleration and deceleration stay under 3.4 m/s^2, what AASHTO's stopping
    sight distance takes as comfortable for most drivers (routine stops peak near 0.25 g)."""
    p = PRESETS["default"]
    worst = {}
    for seq in p.sequences:
        tr = generate_trajectory(seq, p.n_frames(seq), seed)
        v, a = _frame_speed_accel(tr.T_w_cam0)
        worst[seq] = float(np.abs(a).max())
        assert np.allclose(v[:-1], 0.5 * (tr.speed[1:-1] + tr.speed[:-2]), atol=0.05)
    assert max(worst.values()) <= 3.4, worst
    _, a = _frame_speed_accel(generate_trajectory("07", KITTI_FRAMES["07"], seed).T_w_cam0)
    assert np.abs(a).max() <= 3.4


def test_a_standing_car_does_not_turn():
    """While stopped the pose does not change at all: no yaw on the spot, no body rocking, and
    the cruise clock (which drives both) stands still."""
    from egofusion.geometry import relative_targets

    tr = generate_trajectory("10", PRESETS["default"].n_frames("10"), 0)
    rel = relative_targets(tr.T_w_cam0)
    step = np.hypot(rel[:, 0], rel[:, 1])
    still = step < 1e-9
    assert still.sum() >= 5  # 10 holds a stop at a light
    assert np.abs(rel[still, 2]).max() < 1e-9
    # Creeping, the car turns with its distance: curvature under 1 / (5 m), so no spin.
    assert np.all(np.abs(rel[:, 2]) <= 0.2 * step + 1e-9)
    R_rel = np.einsum("nji,njk->nik", tr.T_w_cam0[:-1, :3, :3], tr.T_w_cam0[1:, :3, :3])
    assert np.abs(R_rel[still] - np.eye(3)).max() < 1e-9
    assert np.all(np.diff(tr.tau) >= 0) and np.abs(np.diff(tr.tau)[still]).max() < 1e-9
    # Driving, the yaw per metre is the cruise schedule's: yaw rates stay KITTI's.
    assert motion_stats(tr.T_w_cam0)["yaw_rate_max"] < 39.4 * 1.1


def test_a_world_of_the_old_motion_is_not_reused(world, tmp_path):
    """Issue 23 item 2 changed every pose: a folder written before it (manifest version 3, no
    stops) no longer counts as complete, so ensure_world regenerates it."""
    from egofusion.data.synth.world import SYNTH_VERSION

    assert SYNTH_VERSION >= 4
    old = tmp_path / "old"
    shutil.copytree(world, old)
    assert is_complete(old, "tiny", 0)
    manifest = json.loads((old / MANIFEST).read_text())
    (old / MANIFEST).write_text(json.dumps(manifest | {"version": 3}))
    assert not is_complete(old, "tiny", 0)


def test_any_sequence_from_any_preset(tmp_path, capsys):
    """Issue 11 item 10: tiny lists 5 sequences; others get the default preset's length scaled
    to tiny's (10 frames); sequences without ground truth are refused in one line."""
    assert [TINY.n_frames(f"{k:02d}") for k in range(11)] == [10] * 11
    out = tmp_path / "any"
    assert (
        synth_main(["--preset", "tiny", "--out", str(out), "--sequences", "04", "--no-progress"])
        == 0
    )
    assert len(read_times(out / "sequences" / "04" / "times.txt")) == 10
    with pytest.raises(SystemExit):
        synth_main(["--preset", "tiny", "--out", str(out), "--sequences", "10-11", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "cannot generate sequence(s) 11" in err and "00-10" in err


def test_default_test_sequences_long_enough_for_kitti_metrics():
    """Issue 10 item 3: 09 and 10 have >= 600 frames and >= 400 m of path at the default preset,
    so t_rel / r_rel exist for at least 4 of KITTI's segment lengths (100, 200, ... m)."""
    from egofusion.metrics.odometry import t_rel_r_rel

    p = PRESETS["default"]
    for seq in ("09", "10"):
        assert p.n_frames(seq) >= 600
        gt = generate_trajectory(seq, p.n_frames(seq), 0).T_w_cam0
        assert motion_stats(gt)["length_m"] >= 400.0
        pred = gt.copy()
        pred[:, 0, 3] *= 1.01  # a 1 % error in x
        t_rel, r_rel = t_rel_r_rel(gt, pred)[:2]
        assert np.isfinite(t_rel) and np.isfinite(r_rel) and t_rel > 0


def test_noise_is_part_of_the_world_identity(tmp_path):
    p = _tiny_one("ident")
    a = ensure_world(tmp_path, p, 0, progress=False)
    b = ensure_world(tmp_path, p, 0, progress=False, sensor_noise="none")
    assert a != b and a.name == "ident-seed0" and b.name == "ident-seed0-none"
    assert is_complete(a, p, 0) and not is_complete(a, p, 0, sensor_noise="none")
    assert is_complete(b, p, 0, sensor_noise="none")
    rel = "sequences/04/velodyne/000001.bin"
    assert (a / rel).read_bytes() != (b / rel).read_bytes()


def _tiny_one(name: str):
    """A one-sequence, four-frame world: cheap enough to build from several processes."""
    from dataclasses import replace

    return replace(TINY, name=name, sequences=("04",), frames={"04": 4})


_RACE = """
import sys, time
from dataclasses import replace
import egofusion.data.synth.world as w
from egofusion.data.synth import PRESETS
orig = w._build
def counted(*a, **k):
    print("BUILD", flush=True)
    return orig(*a, **k)
w._build = counted
p = replace(PRESETS["tiny"], name="race", sequences=("04",), frames={"04": 4})
while time.time() < float(sys.argv[2]):
    time.sleep(0.005)
out = w.ensure_world(sys.argv[1], p, 0, progress=False)
print("INODE", (out / w.MANIFEST).stat().st_ino, flush=True)
"""


def test_concurrent_generation_builds_once(tmp_path):
    """Issue 14 item 4: three processes ask for the same empty world at the same moment; all
    succeed, one builds, the others wait and reuse it; no temporary folder is left."""
    import subprocess
    import sys
    import time

    start = time.time() + 4.0  # after every interpreter has imported
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _RACE, str(tmp_path), str(start)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for _ in range(3)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    builds = sum(o[0].count("BUILD") for o in outs)
    inodes = {
        line.split()[1] for o in outs for line in o[0].splitlines() if line.startswith("INODE")
    }
    world = tmp_path / "synthetic" / "race-seed0"
    assert builds == 1, outs
    assert inodes == {str((world / MANIFEST).stat().st_ino)}
    assert is_complete(world, _tiny_one("race"), 0)
    assert not list(world.parent.glob(".race-seed0.tmp-*"))


def _descendants(pid: int) -> set[int]:
    """Pids of all live descendants of ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux /proc")
def test_kill_9_leaves_no_orphans_and_rerun_completes(tmp_path):
    """Issue 14 item 5: SIGKILL of egofusion-synth mid-generation; a few seconds later none of
    its processes (render workers, resource tracker) is alive, no named semaphore of it is
    left in /dev/shm, and a rerun completes (cleaning the dead writer's temporary folder)."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "egofusion.data.synth.cli", "--preset", "tiny", "--out",
           str(out), "--sequences", "00,01", "--workers", "2", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids: set[int] = set()
    deadline = time.time() + 60
    while time.time() < deadline:
        kids |= _descendants(proc.pid)
        if list(tmp_path.glob(".killed.tmp-*/sequences/*/image_2/*.png")):
            break  # workers are rendering
        time.sleep(0.05)
    else:
        pytest.fail("the generator never started rendering")
    kids |= _descendants(proc.pid)
    assert len(kids) >= 2, "expected render worker processes"
    sems = set()  # named semaphores these processes have mapped (other users' are not ours)
    for pid in kids | {proc.pid}:
        try:
            maps = (Path("/proc") / str(pid) / "maps").read_text()
        except OSError:
            continue
        for line in maps.splitlines():
            if "/dev/shm/sem." in line and not line.endswith("(deleted)"):
                sems.add(line[line.index("/dev/shm/") :])
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 5
    while time.time() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    assert not [k for k in kids if _alive(k)], "orphans survived the generator"
    deadline = time.time() + 5
    while time.time() < deadline and any(Path(x).exists() for x in sems):
        time.sleep(0.1)
    assert not [x for x in sems if Path(x).exists()], "leaked semaphores"
    assert list(tmp_path.glob(".killed.tmp-*")), "the killed run left its temp folder"
    rerun = cmd[3:]
    rerun[rerun.index("--workers") + 1] = "1"  # in this process: no spawn start-up
    assert synth_main(rerun) == 0
    assert is_complete(out, "tiny", 0, ["00", "01"])
    assert not list(tmp_path.glob(".killed.tmp-*"))


def test_a_standing_car_sees_a_still_world():
    """Rendered at a stop (sequence 10 at the default length, tiny images, perfect sensors),
    two consecutive frames show the same static scene: no motion blur, no sweep motion, and
    only the other cars move."""
    from egofusion.data.synth import build_sequence

    sw = build_sequence("10", "tiny", 0, n_frames=PRESETS["default"].n_frames("10"),
                        sensor_noise="none")  # fmt: skip
    step = np.linalg.norm(np.diff(sw.trajectory.T_w_cam0[:, [0, 2], 3], axis=0), axis=1)
    i = int(np.flatnonzero(step < 1e-9)[0])
    a, b = sw.renderer.render(i), sw.renderer.render(i + 1)
    static = ~(a.pixel_dynamic | b.pixel_dynamic)
    assert static.mean() > 0.5
    assert np.array_equal(a.image[static], b.image[static])
    sa, sb = a.scan[~a.scan_dynamic], b.scan[~b.scan_dynamic]
    assert len(sa) == len(sb) and np.allclose(sa, sb, atol=1e-4)


# --------------------------------------------------------------------------- render tasks


def _files(root: Path) -> dict[str, bytes]:
    """Every file of a world but its wall-clock timings, by relative path."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "synth_timings.json"
    }


@pytest.mark.parametrize("workers", [1, 2, 8, 16])
def test_render_tasks_cover_every_frame_once_longest_first(workers):
    from egofusion.data.synth.presets import PRESETS as ALL
    from egofusion.data.synth.world import MIN_TASK_FRAMES, render_tasks

    for preset in (ALL["default"], ALL["full"], TINY):
        seqs = list(preset.sequences)
        tasks = render_tasks(preset, seqs, workers)
        for s in seqs:
            runs = sorted((a, b) for t, a, b in tasks if t == s)
            assert runs[0][0] == 0 and runs[-1][1] == preset.n_frames(s), (preset.name, s)
            assert all(b0 == a1 for (_, b0), (a1, _) in zip(runs[:-1], runs[1:], strict=True)), runs
            if len(runs) > 1:
                assert min(b - a for a, b in runs) >= MIN_TASK_FRAMES
        lengths = [b - a for _, a, b in tasks]
        assert lengths == sorted(lengths, reverse=True)
    # One process renders whole sequences; many split the 600-frame test sequences, so that
    # no task is more than a fraction of a process's share of the default world.
    default = ALL["default"]
    assert len(render_tasks(default, list(default.sequences), 1)) == 11
    runs_of_09 = {
        w: sum(t == "09" for t, _, _ in render_tasks(default, list(default.sequences), w))
        for w in (2, 8)
    }
    assert runs_of_09 == {2: 2, 8: 9}  # as world.render_tasks' docstring says
    if workers >= 8:
        tasks = render_tasks(default, list(default.sequences), workers)
        share = sum(default.n_frames(s) for s in default.sequences) / workers
        assert max(b - a for _, a, b in tasks) <= share / 2


def test_split_sequences_are_byte_identical_to_one_process(tmp_path):
    """A sequence cut into runs of frames across two processes (each building it) writes the
    same bytes as one process writing it whole."""
    from dataclasses import replace

    from egofusion.data.synth.world import render_tasks

    preset = replace(TINY, name="tiny-long", frames={"00": 64, "03": 40}, sequences=("00", "03"))
    assert [(s, a, b) for s, a, b in render_tasks(preset, ["00", "03"], 2)] == [
        ("03", 0, 40), ("00", 0, 32), ("00", 32, 64)
    ]  # fmt: skip
    two = generate_world(tmp_path / "two", preset, 0, progress=False, workers=2)
    one = generate_world(tmp_path / "one", preset, 0, progress=False, workers=1)
    fa, fb = _files(two), _files(one)
    assert fa.keys() == fb.keys()
    assert len([k for k in fa if k.endswith(".png")]) == 64 + 40
    assert [k for k in fa if fa[k] != fb[k]] == []
    timings = json.loads((two / "synth_timings.json").read_text())
    assert set(timings) >= {"00", "03"} and timings["00"] > 0


def test_default_workers_follow_the_cores_and_the_memory(monkeypatch, tmp_path):
    import builtins

    import egofusion.data.synth.world as world

    monkeypatch.setattr(world, "available_cores", lambda: 16)
    meminfo = tmp_path / "meminfo"
    real_open = builtins.open

    def fake_open(path, *args, **kwargs):
        return real_open(meminfo if path == "/proc/meminfo" else path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", fake_open)
    meminfo.write_text("MemTotal: 67108864 kB\nMemAvailable: 33554432 kB\n")  # 32 GiB
    assert world.default_workers() == 16
    meminfo.write_text("MemTotal: 4194304 kB\nMemAvailable: 2097152 kB\n")  # 2 GiB
    assert world.default_workers() == 2 * 2**30 // world.WORKER_MEMORY_BYTES == 4
    meminfo.write_text("MemAvailable: 1 kB\n")
    assert world.default_workers() == 1
    meminfo.unlink()  # no /proc: the cores alone
    assert world.default_workers() == 16
