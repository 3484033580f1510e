"""Generate a whole synthetic KITTI world on disk: trajectory -> scene -> render -> KITTI files.

Last stage of the synthetic world. ``generate_world`` writes KITTI's odometry layout
(``sequences/NN/{image_2, velodyne, calib.txt, times.txt}``, ``poses/NN.txt``) through the
writers of data/kitti.py, and a 100 Hz IMU in KITTI raw's OXTS format (``sequences/NN/oxts/``,
imu.py), into a temporary sibling folder, writes ``synth_manifest.json`` last
and renames the folder into place, so a killed run never looks complete; ``ensure_world``
reuses a complete world and regenerates anything else. Sequence 03 has no velodyne/, as in
KITTI.

Concurrency: one process builds a world while others wait on its lock file
(``.<world>.lock``, ``fcntl.flock``) and then reuse the result; temporary folders carry their
writer's pid and are removed only once that process is dead; a process that got a world from
``ensure_world`` holds a shared lock on ``.<world>.readers.lock`` until it exits, and a writer
replaces an existing world only when no reader holds it. Render workers die with their parent
(``PR_SET_PDEATHSIG`` on Linux, plus a parent-pid watchdog), so ``kill -9`` leaves no orphans.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from egofusion.data.kitti import (
    Calibration,
    parse_sequences,
    write_calib,
    write_image,
    write_poses,
    write_times,
    write_velodyne,
)
from egofusion.data.synth.imu import write_sequence_imu
from egofusion.data.synth.presets import PRESETS as PRESETS_BY_NAME
from egofusion.data.synth.presets import SynthPreset, get_preset
from egofusion.data.synth.randomize import Appearance, apply_appearance, draw_appearance
from egofusion.data.synth.render import SequenceRenderer
from egofusion.data.synth.rig import calibration_for, image_size_for
from egofusion.data.synth.scene import MovingCars, StaticScene, build_scene
from egofusion.data.synth.sensors import (
    DEFAULT_SENSOR_NOISE,
    SENSOR_NOISE,
    SensorNoise,
    get_sensor_noise,
)
from egofusion.data.synth.trajectory import MOTION_PROFILES, Trajectory, generate_trajectory
from egofusion.hardware import available_cores

__all__ = [
    "MANIFEST",
    "SYNTH_VERSION",
    "NO_VELODYNE",
    "SequenceWorld",
    "build_sequence",
    "generate_world",
    "ensure_world",
    "world_dir",
    "is_complete",
    "render_tasks",
    "default_workers",
]

MANIFEST = "synth_manifest.json"
#: The randomized world's per-sequence record of its drawn look (``sequences/NN/``).
APPEARANCE = "appearance.json"
#: Bump when the generated content changes, so cached worlds are regenerated.
#: 3: sensor models (sensors.py), 600-frame default 09/10, car paint reflectance from colour.
#: 4: stops and slow traffic (trajectory.py, issue 23 item 2), corner braking at A_MAX.
#: 5: a 100 Hz IMU in sequences/NN/oxts/ (imu.py, issue 22 item 2); other files unchanged.
SYNTH_VERSION = 5
#: Sequences written without velodyne/, like KITTI's 03 (no raw LiDAR released).
NO_VELODYNE = frozenset({"03"})


@dataclass
class SequenceWorld:
    """Everything known about one synthetic sequence (ground truth beyond the files, too)."""

    seq_id: str
    preset: SynthPreset
    trajectory: Trajectory
    scene: StaticScene
    cars: MovingCars
    calib: Calibration
    image_size: tuple[int, int]  # (W, H)
    renderer: SequenceRenderer
    #: the randomized world's look of this sequence (randomize.py); None in the default world
    appearance: Appearance | None = None

    @property
    def has_velodyne(self) -> bool:
        return self.seq_id not in NO_VELODYNE


def build_sequence(
    seq_id: str,
    preset: str | SynthPreset = "default",
    seed: int = 0,
    n_frames: int | None = None,
    sensor_noise: str | SensorNoise | None = DEFAULT_SENSOR_NOISE,
    randomize: bool = False,
) -> SequenceWorld:
    """Trajectory, scene and renderer of one sequence (nothing written, nothing rendered yet).

    ``sensor_noise``: a name of ``sensors.SENSOR_NOISE`` ("kitti" default, "none" = perfect).
    ``randomize``: re-dress the sequence in its drawn look (randomize.py; same geometry).
    """
    p = get_preset(preset)
    noise = get_sensor_noise(sensor_noise)
    seq_id = f"{int(seq_id):02d}"
    n = p.n_frames(seq_id) if n_frames is None else int(n_frames)
    traj = generate_trajectory(seq_id, n, seed)
    scene, cars = build_scene(traj, seed)
    look = draw_appearance(seed, seq_id) if randomize else None
    if look is not None:
        scene, cars, noise = apply_appearance(look, scene, cars, noise)
    looks = {} if look is None else {"texture": look.texture, "haze": look.haze}
    calib = calibration_for(seq_id, p.scale)
    size = image_size_for(seq_id, p.scale)
    renderer = SequenceRenderer(
        scene=scene, cars=cars, T_w_cam0=traj.T_w_cam0, times=traj.times, s_ego=traj.s,
        calib=calib, image_size=size, supersample=p.supersample, lidar_azimuth=p.lidar_azimuth,
        lidar_range=p.lidar_range, lidar_min_return=p.lidar_min_return, shadows=p.shadows,
        texture_octaves=p.texture_octaves, sensor_noise=noise, seed=seed, seq_id=seq_id, **looks,
    )  # fmt: skip
    return SequenceWorld(seq_id, p, traj, scene, cars, calib, size, renderer, look)


def _check_sequences(p: SynthPreset, seqs: list[str]) -> None:
    """Refuse, in one line, sequences that cannot be generated (no KITTI motion profile)."""
    bad = [s for s in seqs if s not in MOTION_PROFILES]
    if bad:
        raise ValueError(
            f"preset {p.name!r}: cannot generate sequence(s) {', '.join(bad)}; the synthetic "
            f"world has {min(MOTION_PROFILES)}-{max(MOTION_PROFILES)} (KITTI's with ground truth)"
        )


def _manifest(
    p: SynthPreset, seed: int, seqs: list[str], noise: SensorNoise, randomize: bool = False
) -> dict:
    out = {
        "version": SYNTH_VERSION,
        "preset": p.name,
        "seed": int(seed),
        "sequences": seqs,
        "frames": {s: p.n_frames(s) for s in seqs},
        "scale": p.scale,
        "sensor_noise": noise.describe(),
    }
    if randomize:  # the default world's manifest keeps its keys (and its cached worlds)
        out["world"] = "randomized"
        out["appearance"] = {s: draw_appearance(seed, s).as_dict() for s in seqs}
    return out


def is_complete(
    out_dir: str | Path,
    preset: str | SynthPreset,
    seed: int,
    sequences: list[str] | None = None,
    sensor_noise: str | SensorNoise | None = DEFAULT_SENSOR_NOISE,
    randomize: bool = False,
) -> bool:
    """True if ``out_dir`` holds a finished world of this preset, seed, sequences, sensors and
    look (``randomize``: the randomized world, randomize.py)."""
    p = get_preset(preset)
    seqs = parse_sequences(sequences) or list(p.sequences)
    try:
        found = json.loads((Path(out_dir) / MANIFEST).read_text())
        want = _manifest(p, seed, seqs, get_sensor_noise(sensor_noise), randomize)
    except (OSError, ValueError, KeyError):
        return False
    return found == json.loads(json.dumps(want))  # tuples -> lists, as the file has them


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _clean_stale_temps(out_dir: Path) -> None:
    """Remove temporary and trash siblings left by killed generations whose process is gone
    (the writer's pid is in the name: ``.<world>.tmp-<pid>-<hex>``); live writers' stay."""
    for pattern in (f".{out_dir.name}.tmp-*", f".{out_dir.name}.old-*"):
        for tmp in out_dir.parent.glob(pattern):
            try:
                pid = int(tmp.name.rsplit("-", 2)[-2])
            except ValueError:
                continue
            if not _pid_alive(pid):
                shutil.rmtree(tmp, ignore_errors=True)


def _lock_file(out_dir: Path, kind: str) -> Path:
    return out_dir.parent / f".{out_dir.name}.{kind}"


@contextlib.contextmanager
def _build_lock(out_dir: Path) -> Iterator[bool]:
    """Exclusive lock of one world's builders; yields True if another process held it first
    (then the caller looks whether that one already built what it wants)."""
    path = _lock_file(out_dir, "lock")
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        waited = False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            waited = True
            print(f"waiting for another process building {out_dir} ...", file=sys.stderr)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield waited
    finally:
        os.close(fd)  # releases the lock


#: Worlds this process reads: path -> fd holding a shared lock on ``.<world>.readers.lock``.
_READING: dict[str, int] = {}


def _hold_reader(out_dir: Path) -> None:
    key = str(out_dir)
    if key in _READING:
        return
    fd = os.open(_lock_file(out_dir, "readers.lock"), os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(fd, fcntl.LOCK_SH)  # waits only while a writer swaps the folder
    _READING[key] = fd


def _release_reader(out_dir: Path) -> None:
    fd = _READING.pop(str(out_dir), None)
    if fd is not None:
        os.close(fd)


@contextlib.contextmanager
def _no_readers(out_dir: Path) -> Iterator[None]:
    """Exclusive lock on the readers' lock: no other process is reading ``out_dir``."""
    _release_reader(out_dir)  # this process is the one replacing it
    fd = os.open(_lock_file(out_dir, "readers.lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"waiting for processes reading {out_dir} to finish ...", file=sys.stderr)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def generate_world(
    out_dir: str | Path,
    preset: str | SynthPreset = "default",
    seed: int = 0,
    sequences: list[str] | str | None = None,
    progress: bool = True,
    workers: int | None = None,
    sensor_noise: str | SensorNoise | None = DEFAULT_SENSOR_NOISE,
    randomize: bool = False,
) -> Path:
    """Render and write a synthetic KITTI world into ``out_dir`` (replaced atomically); returns it.

    ``sequences`` defaults to the preset's (ranges like "00-10" are accepted; a sequence the
    preset does not list gets a length scaled from the default preset's, see
    ``SynthPreset.n_frames``). ``sensor_noise``: "kitti" (default) or "none" (perfect sensors),
    see sensors.py. Deterministic in ``seed``: the random streams are seeded from
    ``(seed, sequence, stage)`` and each frame's sensor noise from ``(seed, sequence, frame)``,
    so the bytes do not depend on ``workers`` (processes rendering runs of consecutive frames,
    :func:`render_tasks`; default: one per core this process may use, as memory allows, for
    worlds of more than 200 frames, where the start-up of a process pays off). If another
    process is building the same folder, this one waits and returns that world when it is the
    one asked for.
    ``randomize``: the randomized world, each sequence in its own drawn look (randomize.py;
    recorded in the manifest and in ``sequences/NN/appearance.json``).
    """
    p = get_preset(preset)
    noise = get_sensor_noise(sensor_noise)
    seqs = parse_sequences(sequences) or list(p.sequences)
    _check_sequences(p, seqs)
    out_dir = Path(out_dir).absolute()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    with _build_lock(out_dir) as waited:
        if waited and is_complete(out_dir, p, seed, seqs, noise, randomize):
            return out_dir
        _clean_stale_temps(out_dir)
        _build(out_dir, p, seed, seqs, noise, progress, workers, bool(randomize))
    return out_dir


def _build(out_dir: Path, p: SynthPreset, seed: int, seqs: list[str], noise: SensorNoise,
           progress: bool, workers: int | None, randomize: bool = False) -> None:  # fmt: skip
    """Generate into ``.<world>.tmp-<pid>-<hex>`` and swap it in (holding the build lock)."""
    tmp = out_dir.parent / f".{out_dir.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    total = sum(p.n_frames(s) for s in seqs)
    if workers is None:
        workers = default_workers() if total > 200 else 1
    try:
        t_start = time.perf_counter()
        label = f"synth {p.name} seed {seed}" + (" randomized" if randomize else "")
        with _progress(progress, total, label) as advance:
            if workers <= 1:
                timings = {
                    s: _generate_sequence(s, p, seed, noise, tmp, advance, randomize) for s in seqs
                }
            else:
                timings = _generate_parallel(seqs, p, seed, noise, tmp, advance, workers, randomize)
        timings["total_s"] = time.perf_counter() - t_start
        timings["s_per_frame"] = timings["total_s"] / max(total, 1)
        (tmp / "synth_timings.json").write_text(json.dumps(timings, indent=1))
        manifest = _manifest(p, seed, seqs, noise, randomize)
        for s, look in manifest.get("appearance", {}).items():  # what each sequence got
            (tmp / "sequences" / s / APPEARANCE).write_text(json.dumps(look, indent=1))
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1))  # last
        if out_dir.exists() or out_dir.is_symlink():
            with _no_readers(out_dir):
                trash = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
                os.rename(out_dir, trash)
                os.rename(tmp, out_dir)
            if trash.is_symlink():
                trash.unlink()
            else:
                shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _generate_sequence(
    seq: str, p: SynthPreset, seed: int, noise: SensorNoise, root: Path, advance,
    randomize: bool = False,
) -> float:  # fmt: skip
    t0 = time.perf_counter()
    world = build_sequence(seq, p, seed, sensor_noise=noise, randomize=randomize)
    _write_sequence(world, root, advance)
    return time.perf_counter() - t0


#: Memory to allow a render process: one peaked at 186 MB at the default preset and 369 MB at
#: the full (KITTI-size) one, while rendering sequence 09.
WORKER_MEMORY_BYTES = 512 * 2**20


def default_workers() -> int:
    """Render processes ``generate_world`` uses for a large world: one per core this process
    may run on, as many as the available memory holds at :data:`WORKER_MEMORY_BYTES` each."""
    cores = available_cores()
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            kib = next(int(line.split()[1]) for line in f if line.startswith("MemAvailable:"))
    except (OSError, StopIteration, ValueError):  # not Linux: the cores alone
        return cores
    return max(1, min(cores, kib * 1024 // WORKER_MEMORY_BYTES))


#: The fewest frames a render task covers: below this the sequence's build (trajectory, scene,
#: Embree scenes: 0.3-0.6 s at the default preset) outweighs what splitting gains.
MIN_TASK_FRAMES = 30


def render_tasks(p: SynthPreset, seqs: list[str], workers: int) -> list[tuple[str, int, int]]:
    """``(sequence, first frame, stop)`` runs of consecutive frames for ``workers`` processes,
    longest first (the longest-processing-time rule, so the processes finish together).

    A sequence longer than about a quarter of a process's share of the world's frames is cut
    into equal runs (at least :data:`MIN_TASK_FRAMES` each), so that no single sequence bounds
    the world's time on a machine with many cores: 2 processes render the default world's
    600-frame test sequences in two runs each, 8 in nine. Frames are independent (each
    frame's sensor noise has its own seed), so the bytes do not depend on the cut.
    """
    total = sum(p.n_frames(s) for s in seqs)
    size = max(MIN_TASK_FRAMES, -(-total // (4 * max(1, workers))))
    tasks = []
    for s in seqs:
        n = p.n_frames(s)
        parts = max(1, round(n / size))
        cuts = [n * k // parts for k in range(parts + 1)]
        tasks += [(s, a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    return sorted(tasks, key=lambda t: t[2] - t[1], reverse=True)


_TICKS = None  # the worker's progress queue (set by _init_worker)
_BUILT: tuple[tuple, SequenceWorld] | None = None  # the worker's last built sequence


def _init_worker(queue, parent_pid: int) -> None:
    """Worker start: die with the parent (``egofusion.processes.die_with_parent``), keep the
    progress queue, OpenCV at one thread (the processes already use every core). No
    multiprocessing Manager: its server process would outlive a killed parent."""
    import cv2

    from egofusion.processes import die_with_parent

    global _TICKS
    _TICKS = queue
    cv2.setNumThreads(1)
    die_with_parent(parent_pid)


def _worker(seq: str, start: int, stop: int, preset: str | SynthPreset, seed: int,
            noise: str | SensorNoise, root: str, randomize: bool = False) -> float:  # fmt: skip
    """Render frames ``start:stop`` of ``seq`` (and, with frame 0, the sequence's own files);
    consecutive tasks of one sequence reuse the worker's build of it."""
    global _BUILT
    t0 = time.perf_counter()
    key = (seq, preset, seed, noise, randomize)
    if _BUILT is None or _BUILT[0] != key:
        _BUILT = None  # free the previous sequence first
        world = build_sequence(seq, get_preset(preset), seed, sensor_noise=get_sensor_noise(noise),
                               randomize=randomize)  # fmt: skip
        _BUILT = (key, world)
    world = _BUILT[1]
    if start == 0:
        _write_sequence_files(world, Path(root))
    _write_frames(world, Path(root), range(start, stop), lambda: _TICKS.put(1))
    return time.perf_counter() - t0


def _generate_parallel(
    seqs, p: SynthPreset, seed: int, noise: SensorNoise, root: Path, advance, workers: int,
    randomize: bool = False,
) -> dict:  # fmt: skip
    """The :func:`render_tasks` in ``workers`` spawned processes; frame ticks come back by
    queue. Returns each sequence's seconds, summed over its tasks."""
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")  # safe even if the caller has threads (torch, rich)
    preset_arg = p.name if PRESETS_BY_NAME.get(p.name) is p else p
    noise_arg = noise.name if SENSOR_NOISE.get(noise.name) is noise else noise
    tasks = render_tasks(p, seqs, workers)
    for s in seqs:  # before any task writes into them
        _make_sequence_dirs(root, s)
    q = ctx.Queue()
    with ProcessPoolExecutor(
        min(workers, len(tasks)), mp_context=ctx, initializer=_init_worker,
        initargs=(q, os.getpid()),
    ) as pool:  # fmt: skip
        futures = {
            t: pool.submit(_worker, *t, preset_arg, seed, noise_arg, str(root), randomize)
            for t in tasks
        }
        pending = set(futures.values())
        while pending:
            try:
                q.get(timeout=0.2)
                advance()
            except queue_mod.Empty:
                pass
            pending = {f for f in pending if not f.done()}
        while True:
            try:
                q.get_nowait()
                advance()
            except queue_mod.Empty:
                break
        seconds = {s: 0.0 for s in seqs}
        for (s, _, _), future in futures.items():
            seconds[s] += future.result()
        return seconds


def _make_sequence_dirs(root: Path, seq_id: str) -> Path:
    seq_dir = root / "sequences" / seq_id
    (seq_dir / "image_2").mkdir(parents=True, exist_ok=True)
    if seq_id not in NO_VELODYNE:
        (seq_dir / "velodyne").mkdir(exist_ok=True)
    return seq_dir


def _write_sequence_files(world: SequenceWorld, root: Path) -> None:
    """One sequence's calib, times, poses and IMU under ``root``."""
    seq_dir = _make_sequence_dirs(root, world.seq_id)
    write_calib(seq_dir / "calib.txt", world.calib, write_scale=True)
    write_times(seq_dir / "times.txt", world.trajectory.times)
    write_poses(root / "poses" / f"{world.seq_id}.txt", world.trajectory.T_w_cam0)
    r = world.renderer  # its sensor models and seed are the world's
    write_sequence_imu(seq_dir, world.trajectory, world.calib.T_cam0_velo, r.noise.imu, r.seed)


def _write_frames(world: SequenceWorld, root: Path, frames: range, advance) -> None:
    """Render and write frames ``frames`` of one sequence: images and (unless 03) scans."""
    seq_dir = _make_sequence_dirs(root, world.seq_id)
    for i in frames:
        fr = world.renderer.render(i, lidar=world.has_velodyne)
        write_image(seq_dir / "image_2" / f"{i:06d}.png", fr.image)
        if world.has_velodyne:
            write_velodyne(seq_dir / "velodyne" / f"{i:06d}.bin", fr.scan)
        advance()


def _write_sequence(world: SequenceWorld, root: Path, advance) -> None:
    """Write one sequence's calib, times, poses, IMU, images and (unless 03) scans under
    ``root``."""
    _write_sequence_files(world, root)
    _write_frames(world, root, range(len(world.trajectory.times)), advance)


class _progress:
    """A rich progress bar over frames (or nothing when disabled); yields ``advance()``."""

    def __init__(self, enabled: bool, total: int, label: str) -> None:
        self.enabled, self.total, self.label = enabled, total, label
        self._bar = None

    def __enter__(self):
        if not self.enabled:
            return lambda: None
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                             TimeRemainingColumn(), transient=False)  # fmt: skip
        self._bar.__enter__()
        task = self._bar.add_task(self.label, total=self.total)
        return lambda: self._bar.advance(task)

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.__exit__(*exc)
        return False


def world_dir(
    cache_dir: str | Path,
    preset: str | SynthPreset = "default",
    seed: int = 0,
    sensor_noise: str | SensorNoise | None = DEFAULT_SENSOR_NOISE,
    randomize: bool = False,
) -> Path:
    """``cache_dir/synthetic/<preset>-seed<seed>`` for the default sensors ("kitti"), and
    ``cache_dir/synthetic/<preset>-seed<seed>-<sensor noise name>`` for any other, e.g.
    ``tiny-seed0-none``, so worlds of different sensors never share a folder; the randomized
    world (``randomize``) adds ``-randomized``, e.g. ``tiny-seed0-randomized``."""
    noise = get_sensor_noise(sensor_noise)
    suffix = "" if noise.name == DEFAULT_SENSOR_NOISE else f"-{noise.name}"
    suffix += "-randomized" if randomize else ""
    return Path(cache_dir) / "synthetic" / f"{get_preset(preset).name}-seed{int(seed)}{suffix}"


def ensure_world(
    cache_dir: str | Path,
    preset: str | SynthPreset = "default",
    seed: int = 0,
    progress: bool = True,
    workers: int | None = None,
    sensor_noise: str | SensorNoise | None = DEFAULT_SENSOR_NOISE,
    randomize: bool = False,
) -> Path:
    """Path of a complete world of ``preset``, ``seed``, ``sensor_noise`` and look
    (``randomize``: the randomized world, randomize.py) under ``cache_dir``; generates it if
    missing, incomplete (no or a different manifest, e.g. after a killed run) or outdated. Safe to call from many processes at once: one builds, the others
    wait and reuse it. The caller holds a shared reader lock on the world until it exits, so no
    other process replaces the folder under it."""
    out = world_dir(cache_dir, preset, seed, sensor_noise, randomize).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    same = dict(sensor_noise=sensor_noise, randomize=randomize)
    if is_complete(out, preset, seed, **same):
        _hold_reader(out)
        if is_complete(out, preset, seed, **same):
            return out
        _release_reader(out)  # replaced meanwhile by a different world: build ours
    # No reader lock while building: a writer waiting for readers would wait for us.
    generate_world(out, preset, seed, progress=progress, workers=workers, **same)
    _hold_reader(out)
    return out
