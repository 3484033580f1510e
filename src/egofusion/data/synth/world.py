"""Generate a whole synthetic KITTI world on disk: trajectory -> scene -> render -> KITTI files.

Last stage of the synthetic world. ``generate_world`` writes KITTI's odometry layout
(``sequences/NN/{image_2, velodyne, calib.txt, times.txt}``, ``poses/NN.txt``) through the
writers of data/kitti.py into a temporary sibling folder, writes ``synth_manifest.json`` last
and renames the folder into place, so a killed run never looks complete; ``ensure_world``
reuses a complete world and regenerates anything else. Sequence 03 has no velodyne/, as in
KITTI.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from egofusion.data.kitti import (
    Calibration,
    write_calib,
    write_image,
    write_poses,
    write_times,
    write_velodyne,
)
from egofusion.data.synth.presets import PRESETS as PRESETS_BY_NAME
from egofusion.data.synth.presets import SynthPreset, get_preset
from egofusion.data.synth.render import SequenceRenderer
from egofusion.data.synth.rig import calibration_for, image_size_for
from egofusion.data.synth.scene import MovingCars, StaticScene, build_scene
from egofusion.data.synth.trajectory import Trajectory, generate_trajectory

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
]

MANIFEST = "synth_manifest.json"
#: Bump when the generated content changes, so cached worlds are regenerated.
SYNTH_VERSION = 2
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

    @property
    def has_velodyne(self) -> bool:
        return self.seq_id not in NO_VELODYNE


def build_sequence(
    seq_id: str, preset: str | SynthPreset = "default", seed: int = 0, n_frames: int | None = None
) -> SequenceWorld:
    """Trajectory, scene and renderer of one sequence (nothing written, nothing rendered yet)."""
    p = get_preset(preset)
    seq_id = f"{int(seq_id):02d}"
    n = p.n_frames(seq_id) if n_frames is None else int(n_frames)
    traj = generate_trajectory(seq_id, n, seed)
    scene, cars = build_scene(traj, seed)
    calib = calibration_for(seq_id, p.scale)
    size = image_size_for(seq_id, p.scale)
    renderer = SequenceRenderer(
        scene=scene, cars=cars, T_w_cam0=traj.T_w_cam0, times=traj.times, s_ego=traj.s,
        calib=calib, image_size=size, supersample=p.supersample, lidar_azimuth=p.lidar_azimuth,
        lidar_range=p.lidar_range, lidar_min_return=p.lidar_min_return, shadows=p.shadows,
        texture_octaves=p.texture_octaves,
    )  # fmt: skip
    return SequenceWorld(seq_id, p, traj, scene, cars, calib, size, renderer)


def parse_sequences(spec: str | Iterable[str] | None) -> list[str] | None:
    """``"00-10"``, ``"00,04,09"`` or a list -> sorted two-digit ids (None passes through)."""
    if spec is None:
        return None
    parts = spec.split(",") if isinstance(spec, str) else list(spec)
    out: set[str] = set()
    for part in parts:
        part = str(part).strip()
        if not part:
            continue
        try:
            if "-" in part:
                a, b = part.split("-", 1)
                out.update(f"{k:02d}" for k in range(int(a), int(b) + 1))
            else:
                out.add(f"{int(part):02d}")
        except ValueError:
            raise ValueError(f"bad sequence spec {part!r}; use e.g. 00-10 or 00,04,09") from None
    return sorted(out)


def _manifest(p: SynthPreset, seed: int, seqs: list[str]) -> dict:
    return {
        "version": SYNTH_VERSION,
        "preset": p.name,
        "seed": int(seed),
        "sequences": seqs,
        "frames": {s: p.n_frames(s) for s in seqs},
        "scale": p.scale,
    }


def is_complete(
    out_dir: str | Path, preset: str | SynthPreset, seed: int, sequences: list[str] | None = None
) -> bool:
    """True if ``out_dir`` holds a finished world of this preset, seed and sequences."""
    p = get_preset(preset)
    seqs = parse_sequences(sequences) or list(p.sequences)
    try:
        found = json.loads((Path(out_dir) / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    return found == _manifest(p, seed, seqs)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _clean_stale_temps(out_dir: Path) -> None:
    """Remove temporary siblings left by killed generations (their process is gone)."""
    for tmp in out_dir.parent.glob(f".{out_dir.name}.tmp-*"):
        try:
            pid = int(tmp.name.rsplit("-", 2)[-2])
        except ValueError:
            continue
        if not _pid_alive(pid):
            shutil.rmtree(tmp, ignore_errors=True)


def generate_world(
    out_dir: str | Path,
    preset: str | SynthPreset = "default",
    seed: int = 0,
    sequences: list[str] | str | None = None,
    progress: bool = True,
    workers: int | None = None,
) -> Path:
    """Render and write a synthetic KITTI world into ``out_dir`` (replaced atomically); returns it.

    ``sequences`` defaults to the preset's (ranges like "00-10" are accepted). Deterministic in
    ``seed``: the random streams are seeded from ``(seed, sequence, stage)``, so the bytes do
    not depend on ``workers`` (processes, one sequence each; default: up to 2 for worlds of
    more than 200 frames, where the start-up of a process pays off).
    """
    p = get_preset(preset)
    seqs = parse_sequences(sequences) or list(p.sequences)
    out_dir = Path(out_dir).absolute()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    _clean_stale_temps(out_dir)
    tmp = out_dir.parent / f".{out_dir.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    total = sum(p.n_frames(s) for s in seqs)
    if workers is None:
        workers = min(2, os.cpu_count() or 1, len(seqs)) if total > 200 else 1
    try:
        t_start = time.perf_counter()
        with _progress(progress, total, f"synth {p.name} seed {seed}") as advance:
            if workers <= 1:
                timings = {s: _generate_sequence(s, p, seed, tmp, advance) for s in seqs}
            else:
                timings = _generate_parallel(seqs, p, seed, tmp, advance, workers)
        timings["total_s"] = time.perf_counter() - t_start
        timings["s_per_frame"] = timings["total_s"] / max(total, 1)
        (tmp / "synth_timings.json").write_text(json.dumps(timings, indent=1))
        (tmp / MANIFEST).write_text(json.dumps(_manifest(p, seed, seqs), indent=1))  # last
        if out_dir.exists():
            trash = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            os.rename(out_dir, trash)
            shutil.rmtree(trash, ignore_errors=True)
        os.rename(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _generate_sequence(seq: str, p: SynthPreset, seed: int, root: Path, advance) -> float:
    t0 = time.perf_counter()
    _write_sequence(build_sequence(seq, p, seed), root, advance)
    return time.perf_counter() - t0


def _worker(seq: str, preset: str | SynthPreset, seed: int, root: str, queue) -> float:
    return _generate_sequence(seq, get_preset(preset), seed, Path(root), lambda: queue.put(1))


def _generate_parallel(seqs, p: SynthPreset, seed: int, root: Path, advance, workers: int) -> dict:
    """One sequence per task in ``workers`` spawned processes; frame ticks come back by queue."""
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")  # safe even if the caller has threads (torch, rich)
    preset_arg = p.name if PRESETS_BY_NAME.get(p.name) is p else p
    # Longest sequences first, so the two processes finish at about the same time.
    order = sorted(seqs, key=p.n_frames, reverse=True)
    with ctx.Manager() as manager, ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        q = manager.Queue()
        futures = {s: pool.submit(_worker, s, preset_arg, seed, str(root), q) for s in order}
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
        return {s: futures[s].result() for s in seqs}


def _write_sequence(world: SequenceWorld, root: Path, advance) -> None:
    """Write one sequence's calib, times, poses, images and (unless 03) scans under ``root``."""
    seq_dir = root / "sequences" / world.seq_id
    (seq_dir / "image_2").mkdir(parents=True)
    if world.has_velodyne:
        (seq_dir / "velodyne").mkdir()
    write_calib(seq_dir / "calib.txt", world.calib, write_scale=True)
    write_times(seq_dir / "times.txt", world.trajectory.times)
    write_poses(root / "poses" / f"{world.seq_id}.txt", world.trajectory.T_w_cam0)
    for i in range(len(world.trajectory.times)):
        fr = world.renderer.render(i, lidar=world.has_velodyne)
        write_image(seq_dir / "image_2" / f"{i:06d}.png", fr.image)
        if world.has_velodyne:
            write_velodyne(seq_dir / "velodyne" / f"{i:06d}.bin", fr.scan)
        advance()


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


def world_dir(cache_dir: str | Path, preset: str | SynthPreset = "default", seed: int = 0) -> Path:
    """``cache_dir/synthetic/<preset>-seed<seed>``."""
    return Path(cache_dir) / "synthetic" / f"{get_preset(preset).name}-seed{int(seed)}"


def ensure_world(
    cache_dir: str | Path,
    preset: str | SynthPreset = "default",
    seed: int = 0,
    progress: bool = True,
    workers: int | None = None,
) -> Path:
    """Path of a complete world of ``preset`` and ``seed`` under ``cache_dir``; generates it if
    missing, incomplete (no or a different manifest, e.g. after a killed run) or outdated."""
    out = world_dir(cache_dir, preset, seed)
    if not is_complete(out, preset, seed):
        generate_world(out, preset, seed, progress=progress, workers=workers)
    return out
