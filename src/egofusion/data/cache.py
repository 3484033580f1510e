"""Preprocessing cache: one KITTI sequence -> cropped RGB, optical flow, depth and targets on disk.

Sits between the reader stage (``kitti``, ``flow``, ``depth``, ``crop``) and the torch datasets:
everything expensive (PNG decoding, flow, LiDAR projection) happens once here, and the
datasets only slice memory-mapped ``.npy`` files. Folder layout::

    <cache_dir>/prep/<seq>-<key>/
        rgb.npy          (N, 3, h, w)    uint8    image_2, resampled and Eigen-cropped
        flow.npy         (N-1, 2, h, w)  float16  flow t -> t+1 in pixels of the resampled image
        depth.npy        (N, 1, h, w)    float16  LiDAR depth of frame t in metres, 0 = no return
        targets.npy      (N-1, 3)        float64  (dx, dz, dyaw); absent without ground truth
        poses.npy        (N, 4, 4)       float64  T_w_cam0; absent without ground truth
        flow_stats.npy   (N-1, 2, 5)     float64  per frame and axis: count, sum, sumsq, min, max
        depth_stats.npy  (N, 5)          float64  per frame over valid pixels: same columns
        manifest.json    written last: key, config, shapes, dtypes, resampling, per-sequence stats
    <cache_dir>/prep/<seq>-<key>.lock   fcntl lock: one process builds, the others wait

``<key>`` is a short sha1 of a canonical JSON of everything the arrays depend on: format
version, the :class:`PrepConfig`, the resampling (sizes, crop box, scaled P2), the name, size and
mtime of every input file (images, scans, calib, times, poses; one hash over the list, stat
only), the RAFT weight file's contents (sha256) and the OpenCV, numpy and (for RAFT) torch
versions. Changing any of it builds a new folder instead of silently reusing stale data.

Resampling (:attr:`PrepConfig.image_scale`, :attr:`PrepConfig.target_size`): frames are resized
before flow, so flow is computed (and its magnitudes measured) at the resampled resolution; P2
follows the resize and depth is projected with it; the crop box is the one of the resized image
(``crop.resample_plan``).

Streaming: frames are read lazily and written in order into ``.npy`` files whose headers come
from ``np.lib.format.open_memmap``, with plain sequential writes after that. A memory map would
keep every written page resident in this process (RSS grows with the sequence); sequential
writes leave them to the page cache, so peak RSS stays flat in the sequence length.

Pipeline: PNG decoding and resizing, depth projection and the flow of the previous pair run in
worker threads (OpenCV and numpy release the GIL); the calling thread only writes. Flow is the
bottleneck, so with two cores preprocessing runs at about flow speed.

Kill and concurrency safety: each array is written to ``<name>.npy.tmp-<pid>`` and moved into
place with ``os.replace``; ``manifest.json`` is written (the same way) only after all arrays are
in place, and :func:`load_cache` refuses a folder whose manifest is missing, unreadable or
disagrees with the arrays. A build killed midway leaves nothing loadable, and the next run
rebuilds that sequence while reusing the complete ones. Builds of one folder hold its
``.lock`` (``fcntl.flock``): processes started together build once, the others wait and reuse.
Temporary files are removed only when the pid in their name is dead.

Per-frame statistics (``*_stats.npy``) let the data module combine training-split
normalisation statistics over any subset of frames without touching the arrays.

Numpy/OpenCV only (no torch, except to hash RAFT settings), so builds run in plain processes.
"""

from __future__ import annotations

import collections
import contextlib
import fcntl
import hashlib
import json
import logging
import os
import re
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Literal

import numpy as np

from egofusion.data.crop import ResamplePlan, resample_plan
from egofusion.data.degradation import Degradation
from egofusion.geometry import relative_targets
from egofusion.processes import die_with_parent

__all__ = [
    "CACHE_FORMAT_VERSION",
    "STAT_COLUMNS",
    "PrepConfig",
    "CacheEntry",
    "CacheInvalid",
    "MissingModality",
    "cache_key",
    "cache_folder",
    "resample_plan_for",
    "load_cache",
    "build_sequence_cache",
    "build_caches",
    "files_digest",
    "file_lock",
    "remove_dead_temp_files",
    "frame_progress",
]

log = logging.getLogger(__name__)

CACHE_FORMAT_VERSION = 2
STAT_COLUMNS = ("count", "sum", "sumsq", "min", "max")
MANIFEST = "manifest.json"
_LOOKAHEAD = 3  # frames decoded ahead of the writer (memory: a few frames, flat in N)
# OpenCV flow (DIS, Farneback) runs this many pairs at once, each on one OpenCV thread with its
# own flow object, instead of one pair on every OpenCV thread: the reader threads then share the
# cores with single-threaded flows rather than oversubscribing a spinning OpenCV pool
# (benchmarks/bench_prep_pipeline.py). RAFT keeps one worker (torch threads itself).
_OPENCV_FLOW_WORKERS = 2

PathLike = str | os.PathLike
MissingPolicy = Literal["skip", "error"]


class CacheInvalid(RuntimeError):
    """A cache folder is incomplete (no or bad manifest) or disagrees with its manifest."""


class MissingModality(RuntimeError):
    """A requested modality cannot be produced for a sequence (depth without velodyne/)."""


@dataclass(frozen=True)
class PrepConfig:
    """What the preprocessing computes; every field decides the cache key (the resampling
    through its effect: sizes, crop box and scaled P2).

    Args:
        flow, depth: compute the optional arrays (RGB, and targets and poses where ground truth
            exists, are always stored).
        flow_method, flow_preset: see :class:`egofusion.data.flow.FlowEstimator`.
        raft_weights: RAFT state-dict file (``data.raft_weights``); None = torchvision's hub
            cache file. Its contents' hash is in the key.
        min_depth: points at or nearer than this (m) are dropped before projection.
        max_frames: cap on the frames read per sequence (quick runs); None keeps all.
        degradation: an eval-time :class:`~egofusion.data.degradation.Degradation` applied to
            the raw images/scans before resampling, flow and depth (robustness study).
        image_scale: resize factor applied to every frame before anything else; None = native.
        target_size: ``(w, h)`` of the crop a model was trained at (its checkpoint records it):
            frames of any size are resampled so that the crop has exactly this size. Wins over
            ``image_scale``.
    """

    flow: bool = True
    flow_method: str = "dis"
    flow_preset: str = "medium"
    raft_weights: str | None = None
    depth: bool = True
    min_depth: float = 0.1
    max_frames: int | None = None
    degradation: Degradation | None = None
    image_scale: float | None = None
    target_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        if self.max_frames is not None and self.max_frames < 2:
            raise ValueError(f"max_frames={self.max_frames}: need at least 2 frames per sequence")
        if self.raft_weights is not None and not isinstance(self.raft_weights, str):
            object.__setattr__(self, "raft_weights", os.fspath(self.raft_weights))
        if self.image_scale is not None:
            if not float(self.image_scale) > 0:
                raise ValueError(f"image_scale={self.image_scale}: expected > 0 or None")
            object.__setattr__(self, "image_scale", float(self.image_scale))
        if self.target_size is not None:
            ts = tuple(int(v) for v in self.target_size)
            if len(ts) != 2 or min(ts) < 1:
                raise ValueError(f"target_size={self.target_size}: expected (w, h) > 0 or None")
            object.__setattr__(self, "target_size", ts)
        if self.degradation is not None and not isinstance(self.degradation, Degradation):
            raise TypeError(
                f"degradation must be an egofusion.data.degradation.Degradation or None, got "
                f"{type(self.degradation).__name__}"
            )


# --------------------------------------------------------------------------- key


def _versions(config: PrepConfig) -> dict[str, str]:
    """Library versions that change the stored numbers (decoding, resizing, flow, sums)."""
    import cv2

    out = {"opencv": cv2.__version__, "numpy": np.__version__}
    if config.flow and config.flow_method.startswith("raft"):
        import torch
        import torchvision

        out |= {"torch": torch.__version__, "torchvision": torchvision.__version__}
    return out


def _source_files(seq: Any, config: PrepConfig, n: int) -> list[Path]:
    sdir = Path(seq.root) / "sequences" / seq.seq_id
    files = [sdir / "calib.txt", sdir / "times.txt", Path(seq.root) / "poses" / f"{seq.seq_id}.txt"]
    files += list(seq.image_paths[:n])
    if config.depth and seq.scan_paths is not None:
        files += list(seq.scan_paths[:n])
    return files


def files_digest(root: Path, files: Sequence[Path]) -> dict[str, Any]:
    """One sha1 over (path relative to root, size, mtime_ns) of every file; stat only.

    ~10 us a file: a 4541-frame sequence with scans costs ~0.1 s on each start.
    """
    h = hashlib.sha1()
    for p in files:
        try:
            st = os.stat(p)
            ident = f"{st.st_size}\t{st.st_mtime_ns}"
        except FileNotFoundError:
            ident = "missing"
        rel = os.path.relpath(p, root)
        h.update(f"{rel}\t{ident}\n".encode())
    return {"count": len(files), "sha1": h.hexdigest()}


def _config_payload(config: PrepConfig) -> dict[str, Any]:
    cfg = asdict(config)
    cfg.pop("max_frames")  # n_frames is what matters
    cfg["degradation"] = None if config.degradation is None else config.degradation.key
    # The resampling enters the key as its effect (sizes, crop box, scaled P2), not as the two
    # settings: a training cache at native size is reused by an evaluation that asks for the
    # same crop through target_size.
    cfg.pop("image_scale")
    cfg.pop("target_size")
    if not config.flow:
        cfg.update(flow_method=None, flow_preset=None, raft_weights=None)
    elif config.flow_method.startswith("raft"):
        from egofusion.data.flow import raft_weights_path, weights_digest

        # The contents decide the numbers, not where the file lies.
        cfg["raft_weights"] = weights_digest(
            raft_weights_path(config.flow_method, config.raft_weights)
        )
    else:
        cfg["raft_weights"] = None
    if not config.depth:
        cfg.update(min_depth=None)
    return cfg


def resample_plan_for(seq: Any, config: PrepConfig) -> ResamplePlan:
    """The resize and crop :func:`build_sequence_cache` applies to an open sequence."""
    plan = resample_plan(seq.image_size, seq.calib.scale, config.image_scale, config.target_size)
    top, left, h, w = plan.crop_box
    W, H = plan.size
    if top < 0 or left < 0 or top + h > H or left + w > W or h <= 0 or w <= 0:
        raise ValueError(
            f"sequence {seq.seq_id}: Eigen crop box {(top, left, h, w)} (top, left, h, w) does "
            f"not fit the {W}x{H} images at scale {seq.calib.scale}"
        )
    return plan


def _crop_box(seq: Any, config: PrepConfig | None = None) -> tuple[int, int, int, int]:
    """The crop box in the (resampled) image; kept for callers of the native-size box."""
    return tuple(int(v) for v in resample_plan_for(seq, config or PrepConfig()).crop_box)


def _key_payload(seq: Any, config: PrepConfig, n_frames: int, plan: ResamplePlan) -> dict:
    root = Path(seq.root).resolve()
    return {
        "format_version": CACHE_FORMAT_VERSION,
        "config": _config_payload(config),
        "crop_box": list(plan.crop_box),
        "image_size": list(plan.size),
        "native_image_size": list(plan.native_size),
        "P2": [round(float(v), 9) for v in np.ravel(plan.scale_P(seq.calib.P2))],
        "root": str(root),
        "sequence": seq.seq_id,
        "n_frames": n_frames,
        "scale": float(seq.calib.scale),
        "files": files_digest(Path(seq.root), _source_files(seq, config, n_frames)),
        "versions": _versions(config),
    }


def _hash(payload: dict) -> str:
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _n_frames(seq: Any, config: PrepConfig) -> int:
    n = len(seq) if config.max_frames is None else min(len(seq), config.max_frames)
    if n < 2:
        raise ValueError(f"sequence {seq.seq_id}: {n} frame(s); need at least 2 for one pair")
    return n


def cache_key(seq: Any, config: PrepConfig) -> str:
    """Short hash of the preprocessing config and the source identity of an open sequence."""
    n = _n_frames(seq, config)
    return _hash(_key_payload(seq, config, n, resample_plan_for(seq, config)))


def cache_folder(cache_dir: PathLike, seq: Any, config: PrepConfig) -> Path:
    """``<cache_dir>/prep/<seq>-<key>``."""
    return Path(cache_dir) / "prep" / f"{seq.seq_id}-{cache_key(seq, config)}"


# --------------------------------------------------------------------------- locks, temp files


@contextlib.contextmanager
def file_lock(path: PathLike) -> Iterator[None]:
    """Hold an exclusive ``fcntl.flock`` on ``path`` (created if missing) for the block.

    Blocks while another process (or another open of the file) holds it. The lock file is
    left in place: removing it would let a third process lock a new file while the second
    still holds the old one. Local file systems only (flock is advisory and per host).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


_TMP_PID = re.compile(r"\.tmp-(\d+)$")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def remove_dead_temp_files(folder: PathLike, include_own: bool = False) -> list[Path]:
    """Delete ``*.tmp-<pid>`` files in ``folder`` whose writer ``pid`` is dead; returns them.

    A live writer's file is never touched. ``include_own`` also removes this process's own
    (left by an earlier, interrupted attempt; call it only while holding the folder's lock).
    """
    removed = []
    for p in Path(folder).glob("*.tmp-*"):
        m = _TMP_PID.search(p.name)
        if m is None:
            continue
        pid = int(m.group(1))
        if (include_own and pid == os.getpid()) or not _pid_alive(pid):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def _tmp_name(path: Path) -> Path:
    return path.with_name(f"{path.name}.tmp-{os.getpid()}")


# --------------------------------------------------------------------------- entry


class CacheEntry:
    """A loaded (validated) cache folder; arrays are opened lazily with ``mmap_mode="r"``.

    Pickles as its folder path, so DataLoader workers re-open the memory maps instead of
    copying arrays (numpy memmaps would otherwise pickle their whole content).
    """

    _ARRAYS = ("rgb", "flow", "depth", "targets", "poses", "flow_stats", "depth_stats")

    def __init__(self, path: PathLike, manifest: dict) -> None:
        self.path = Path(path)
        self.manifest = manifest
        self._open: dict[str, np.ndarray] = {}

    def __getstate__(self) -> dict:
        return {"path": str(self.path), "manifest": self.manifest}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["path"], state["manifest"])

    def __repr__(self) -> str:
        return (
            f"CacheEntry(seq={self.seq_id!r}, frames={self.n_frames}, "
            f"arrays={sorted(self.manifest['arrays'])}, path={str(self.path)!r})"
        )

    def _array(self, name: str) -> np.ndarray | None:
        if name not in self.manifest["arrays"]:
            return None
        arr = self._open.get(name)
        if arr is None:
            arr = np.load(self.path / f"{name}.npy", mmap_mode="r")
            self._open[name] = arr
        return arr

    @property
    def seq_id(self) -> str:
        return self.manifest["sequence"]

    @property
    def n_frames(self) -> int:
        """N frames (RGB, depth, poses); there are N-1 pairs (flow, targets)."""
        return int(self.manifest["n_frames"])

    @property
    def n_pairs(self) -> int:
        return self.n_frames - 1

    @property
    def image_size(self) -> tuple[int, int]:
        """Cropped ``(w, h)``."""
        _, _, h, w = self.manifest["crop_box"]
        return int(w), int(h)

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(W, H)`` of the resampled full frame the crop was cut from."""
        W, H = self.manifest.get("image_size", (0, 0))
        return int(W), int(H)

    @property
    def native_image_size(self) -> tuple[int, int]:
        """``(W, H)`` of the sequence's image_2 files."""
        W, H = self.manifest.get("native_image_size", (0, 0))
        return int(W), int(H)

    @property
    def has_poses(self) -> bool:
        """False for sequences without ground truth: ``targets`` and ``poses`` are None."""
        return "poses" in self.manifest["arrays"]

    @property
    def has_flow(self) -> bool:
        return "flow" in self.manifest["arrays"]

    @property
    def has_depth(self) -> bool:
        return "depth" in self.manifest["arrays"]

    @property
    def nbytes(self) -> int:
        """Bytes of all array files of this entry."""
        return sum(int(a["nbytes"]) for a in self.manifest["arrays"].values())

    rgb = property(lambda self: self._array("rgb"), doc="(N, 3, h, w) uint8")
    flow = property(lambda self: self._array("flow"), doc="(N-1, 2, h, w) float16 pixels or None")
    depth = property(lambda self: self._array("depth"), doc="(N, 1, h, w) float16 metres or None")
    targets = property(lambda self: self._array("targets"), doc="(N-1, 3) float64 or None")
    poses = property(lambda self: self._array("poses"), doc="(N, 4, 4) float64 or None")
    flow_stats = property(lambda self: self._array("flow_stats"), doc="(N-1, 2, 5) float64")
    depth_stats = property(lambda self: self._array("depth_stats"), doc="(N, 5) float64")


def load_cache(folder: PathLike, expected_key: str | None = None) -> CacheEntry:
    """Validate ``folder`` and return its :class:`CacheEntry`; raises :class:`CacheInvalid`.

    Valid means: ``manifest.json`` parses, has this format version (and ``expected_key`` if
    given), and every array it lists exists with the recorded shape and dtype.
    """
    folder = Path(folder)
    mpath = folder / MANIFEST
    if not mpath.is_file():
        raise CacheInvalid(f"{folder}: no {MANIFEST} (incomplete build)")
    try:
        manifest = json.loads(mpath.read_text())
        if not isinstance(manifest, dict) or not manifest.get("complete"):
            raise ValueError("not marked complete")
        version = manifest["format_version"]
        key = manifest["key"]
        arrays = manifest["arrays"]
    except (ValueError, KeyError, TypeError) as err:
        raise CacheInvalid(f"{mpath}: unreadable manifest ({err})") from err
    if version != CACHE_FORMAT_VERSION:
        raise CacheInvalid(f"{mpath}: format version {version}, expected {CACHE_FORMAT_VERSION}")
    if expected_key is not None and key != expected_key:
        raise CacheInvalid(f"{mpath}: key {key}, expected {expected_key}")
    for name, info in arrays.items():
        apath = folder / f"{name}.npy"
        try:
            arr = np.load(apath, mmap_mode="r")
        except (OSError, ValueError) as err:
            raise CacheInvalid(f"{apath}: cannot be opened ({err})") from err
        if list(arr.shape) != list(info["shape"]) or str(arr.dtype) != info["dtype"]:
            raise CacheInvalid(
                f"{apath}: shape {arr.shape} {arr.dtype}, manifest says "
                f"{tuple(info['shape'])} {info['dtype']}"
            )
    return CacheEntry(folder, manifest)


# --------------------------------------------------------------------------- build


def _make_flow(config: PrepConfig) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """One flow object per sequence (DIS/Farneback/RAFT set-up is not repeated per pair)."""
    from egofusion.data.flow import FlowEstimator

    return FlowEstimator(
        method=config.flow_method, preset=config.flow_preset, raft_weights=config.raft_weights
    )


def _flow_workers(config: PrepConfig) -> int:
    """Flow threads of one build: OpenCV methods one per core (up to
    ``_OPENCV_FLOW_WORKERS``), RAFT one."""
    if config.flow_method not in ("dis", "farneback"):
        return 1
    return max(1, min(_OPENCV_FLOW_WORKERS, len(os.sched_getaffinity(0))))


class _PerThreadFlow:
    """A flow callable that keeps one flow object per thread (OpenCV's DIS object is not
    safe to share between threads that run at once)."""

    def __init__(self, config: PrepConfig) -> None:
        self.config = config
        self._local = threading.local()

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        fn = getattr(self._local, "fn", None)
        if fn is None:
            fn = self._local.fn = _make_flow(self.config)
        return fn(a, b)


@contextlib.contextmanager
def _opencv_threads(n: int | None) -> Iterator[None]:
    """``cv2.setNumThreads(n)`` for the block (process-wide), restored after; None: unchanged."""
    if n is None:
        yield
        return
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def _frame_stats(x: np.ndarray) -> np.ndarray:
    """``(5,)`` (count, sum, sumsq, min, max) of ``x`` in float64; min/max are +-inf when empty."""
    x = x.astype(np.float64).ravel()  # float16 reductions are ~5x slower than cast + float64
    n = x.size
    if n == 0:
        return np.array([0.0, 0.0, 0.0, np.inf, -np.inf])
    # einsum, not np.dot: a BLAS dot wakes OpenBLAS's thread pool, whose spinning threads then
    # take CPU from the flow threads for the rest of the build (and is slower at this size).
    return np.array([n, x.sum(), np.einsum("i,i->", x, x), x.min(), x.max()])


def _half(x: np.ndarray) -> np.ndarray:
    """``x`` (float32, any strides) as a C-contiguous float16 array, rounded to nearest even.

    torch's vectorised cast: numpy's float32 -> float16 loop has no SIMD path here and took
    ~7 of the flow task's ~20 ms of non-flow CPU on a 2x352x1216 crop, and ~2 ms of the depth
    task (benchmarks/bench_prep_stages.py).
    """
    import torch

    # copy_ into a fresh contiguous tensor: `.to(float16)` on a transposed crop is ~6x slower
    # with two intra-op threads (it splits the strided view badly).
    out = torch.empty(x.shape, dtype=torch.float16)
    out.copy_(torch.from_numpy(x))
    return out.numpy()


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_npy(path: Path, arr: np.ndarray) -> None:
    tmp = _tmp_name(path)
    with open(tmp, "wb") as f:
        np.save(f, np.ascontiguousarray(arr))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class _NpyStream:
    """A ``(N, ...)`` ``.npy`` file written one frame at a time, in order, without a memory map.

    The header (and the file's full size) come from ``np.lib.format.open_memmap``; frames are
    then appended with sequential writes, so written pages go to the page cache, not to this
    process's resident set.
    """

    def __init__(self, path: Path, shape: tuple[int, ...], dtype: Any) -> None:
        self.path, self.shape, self.dtype = path, tuple(shape), np.dtype(dtype)
        mm = np.lib.format.open_memmap(path, mode="w+", dtype=self.dtype, shape=self.shape)
        offset = mm.offset
        del mm
        self._f = open(path, "r+b")  # noqa: SIM115 - closed in close()
        self._f.seek(offset)
        self.count = 0

    def append(self, frame: np.ndarray) -> None:
        frame = np.ascontiguousarray(frame, dtype=self.dtype)
        if frame.shape != self.shape[1:] or self.count >= self.shape[0]:
            raise ValueError(
                f"{self.path}: frame {self.count} of shape {frame.shape}; expected "
                f"{self.shape[1:]} and at most {self.shape[0]} frames"
            )
        self._f.write(memoryview(frame).cast("B"))
        self.count += 1

    def close(self) -> None:
        if self._f.closed:
            return
        self._f.flush()
        if self.count == self.shape[0]:
            os.fsync(self._f.fileno())
        self._f.close()
        if self.count != self.shape[0]:
            raise RuntimeError(f"{self.path}: {self.count} of {self.shape[0]} frames written")


def frame_progress(enabled: bool, unit: str = "frames", console: Any = None):
    """A rich progress bar with count, frames (``unit``) per second and time left."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeRemainingColumn,
    )
    from rich.text import Text

    class RateColumn(ProgressColumn):
        def render(self, task) -> Text:
            speed = task.finished_speed or task.speed
            return Text("" if speed is None else f"{speed:.1f} {unit}/s")

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        RateColumn(),
        TimeRemainingColumn(),
        disable=not enabled,
        transient=False,
        console=console,
    )


_progress = frame_progress  # the name older callers used


def build_sequence_cache(
    root: PathLike,
    seq_id: str,
    cache_dir: PathLike,
    config: PrepConfig = PrepConfig(),  # noqa: B008 - frozen dataclass, safe default
    *,
    missing_modality: MissingPolicy = "skip",
    progress: bool = True,
    force: bool = False,
    require_poses: bool = True,
) -> CacheEntry | None:
    """Build (or reuse) the cache of one sequence; returns None when it is skipped.

    A sequence without ``velodyne/`` while ``config.depth`` is set is skipped with a
    :class:`~egofusion.data.kitti.MissingLidarWarning` naming it (``missing_modality="skip"``)
    or raises :class:`MissingModality` (``"error"``). A valid existing folder is reused unless
    ``force``. ``require_poses=False`` accepts sequences without ``poses/NN.txt`` (KITTI
    11-21): their entry has no targets or poses. Concurrent callers on one folder build it once
    (the others wait on its lock, then load it).
    """
    from egofusion.data.kitti import MissingLidarWarning, open_sequence

    if missing_modality not in ("skip", "error"):
        raise ValueError(f"missing_modality={missing_modality!r}; expected 'skip' or 'error'")
    seq = open_sequence(root, seq_id, require_poses=require_poses)
    if config.depth and not seq.has_velodyne:
        msg = f"sequence {seq.seq_id} has no velodyne/ folder ({seq.path}) but depth was requested"
        if missing_modality == "error":
            raise MissingModality(msg + "; drop 'depth' from the modalities or the sequence")
        warnings.warn(msg + "; skipping the sequence", MissingLidarWarning, stacklevel=2)
        return None

    n = _n_frames(seq, config)
    plan = resample_plan_for(seq, config)
    payload = _key_payload(seq, config, n, plan)
    key = _hash(payload)
    folder = Path(cache_dir) / "prep" / f"{seq.seq_id}-{key}"
    if not force:
        try:
            return load_cache(folder, expected_key=key)
        except CacheInvalid:
            pass
    with file_lock(folder.with_name(folder.name + ".lock")):
        if not force:  # another process may have built it while this one waited
            try:
                entry = load_cache(folder, expected_key=key)
                log.info("sequence %s: reusing %s (built by another process)", seq_id, folder)
                return entry
            except CacheInvalid:
                pass
        return _build_locked(seq, config, n, plan, payload, key, folder, progress)


def _load_image_task(seq: Any, i: int, plan: ResamplePlan, config: PrepConfig, gray: bool):
    """Frame i: decode, degrade, resample; ``((3, h, w) uint8 crop, flow input)``."""
    import cv2

    from egofusion.data.crop import resize_image

    img = seq.image(i)  # (H, W, 3) uint8
    if config.degradation is not None:
        img = config.degradation.apply_image(img, i)
    img = resize_image(img, plan.size)
    top, left, h, w = plan.crop_box
    rgb = np.ascontiguousarray(img[top : top + h, left : left + w].transpose(2, 0, 1))
    flow_in = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if gray else img
    return rgb, flow_in


def _depth_task(seq: Any, i: int, P2_crop, T_cam0_velo, size, config: PrepConfig):
    """Frame i's depth ``(h, w)`` float16 in the crop and its stats ``(5,)``."""
    from egofusion.data.depth import project_lidar

    scan = seq.scan(i)
    if config.degradation is not None:
        scan = config.degradation.apply_scan(scan, i)
    di = _half(project_lidar(scan, P2_crop, T_cam0_velo, size, config.min_depth))
    # Returns are the nonzero pixels; depth is never negative or NaN, so testing the bits
    # equals di > 0 (a float16 comparison has no SIMD loop in numpy: ~40x slower).
    return di, _frame_stats(di[di.view(np.uint16) != 0])


def _flow_task(flow_fn, a: np.ndarray, b: np.ndarray, window: tuple[slice, slice]):
    """Pair flow on the full (resampled) frame, for context, then cropped: ``(2, h, w)``."""
    f = np.asarray(flow_fn(a, b), dtype=np.float32)  # (H', W', 2) pixels
    fi = _half(f[window].transpose(2, 0, 1))
    return fi, np.stack([_frame_stats(fi[0]), _frame_stats(fi[1])])


def _build_locked(
    seq: Any,
    config: PrepConfig,
    n: int,
    plan: ResamplePlan,
    payload: dict,
    key: str,
    folder: Path,
    progress: bool,
) -> CacheEntry:
    """Build ``folder`` from scratch; the caller holds the folder's lock."""
    folder.mkdir(parents=True, exist_ok=True)
    # Invalidate first: from here on the folder is not loadable until the new manifest lands.
    (folder / MANIFEST).unlink(missing_ok=True)
    remove_dead_temp_files(folder, include_own=True)

    t0 = time.perf_counter()
    top, left, h, w = plan.crop_box
    window = (slice(top, top + h), slice(left, left + w))
    has_gt = seq.poses is not None
    poses = np.asarray(seq.poses[:n], dtype=np.float64) if has_gt else None

    streams: dict[str, _NpyStream] = {}

    def open_stream(name: str, shape: tuple[int, ...], dtype: Any) -> _NpyStream:
        streams[name] = _NpyStream(_tmp_name(folder / f"{name}.npy"), shape, dtype)
        return streams[name]

    flow_stats = np.zeros((n - 1, 2, 5)) if config.flow else None
    depth_stats = np.zeros((n, 5)) if config.depth else None
    flow_workers = _flow_workers(config) if config.flow else 1
    flow_fn = None
    if config.flow:
        flow_fn = _PerThreadFlow(config) if flow_workers > 1 else _make_flow(config)
    gray = config.flow_method in ("dis", "farneback")
    # Project straight into the crop of the resampled image: P2 scaled with the resize, then
    # the principal point shifted by the crop corner (exactly project-then-crop), which drops
    # the points outside the crop before the z-buffer.
    T_crop_img = np.array([[1.0, 0.0, -left], [0.0, 1.0, -top], [0.0, 0.0, 1.0]])
    P2_crop = T_crop_img @ plan.scale_P(seq.calib.P2)
    T_cam0_velo = seq.calib.T_cam0_velo

    try:
        rgb_out = open_stream("rgb", (n, 3, h, w), np.uint8)
        flow_out = open_stream("flow", (n - 1, 2, h, w), np.float16) if config.flow else None
        depth_out = open_stream("depth", (n, 1, h, w), np.float16) if config.depth else None
        # Decoding/resampling and depth run ahead in two threads, flows of the previous pairs
        # in flow_workers more (each with its own flow object; with several, every OpenCV
        # flow runs on one OpenCV thread); this thread writes in order. At most _LOOKAHEAD
        # frames and 2 flows per worker are in flight: memory flat in N.
        max_flows = 2 * flow_workers
        with (
            _opencv_threads(1 if flow_workers > 1 else None),
            frame_progress(progress) as bar,
            ThreadPoolExecutor(max_workers=2, thread_name_prefix="prep-read") as read_pool,
            ThreadPoolExecutor(
                max_workers=flow_workers, thread_name_prefix="prep-flow"
            ) as flow_pool,
        ):
            task = bar.add_task(f"prep {seq.seq_id} ({Path(seq.root).name})", total=n)
            images: dict[int, Future] = {}
            depths: dict[int, Future] = {}
            flows: collections.deque[tuple[int, Future]] = collections.deque()

            def submit(j: int) -> None:
                if j >= n:
                    return
                images[j] = read_pool.submit(_load_image_task, seq, j, plan, config, gray)
                if depth_out is not None:
                    depths[j] = read_pool.submit(
                        _depth_task, seq, j, P2_crop, T_cam0_velo, (w, h), config
                    )

            def store_flow() -> None:
                j, fut = flows.popleft()
                fi, st = fut.result()
                flow_out.append(fi)
                flow_stats[j] = st

            for j in range(_LOOKAHEAD):
                submit(j)
            prev = None
            for i in range(n):
                rgb, flow_in = images.pop(i).result()
                submit(i + _LOOKAHEAD)
                if flow_out is not None and prev is not None:
                    flows.append(
                        (i - 1, flow_pool.submit(_flow_task, flow_fn, prev, flow_in, window))
                    )
                rgb_out.append(rgb)
                if depth_out is not None:
                    di, st = depths.pop(i).result()
                    depth_out.append(di[None])
                    depth_stats[i] = st
                while flows and (flows[0][1].done() or len(flows) > max_flows):
                    store_flow()
                prev = flow_in
                bar.advance(task)
            while flows:
                store_flow()
        for stream in streams.values():
            stream.close()
    except BaseException:
        for stream in streams.values():
            with contextlib.suppress(Exception):
                stream._f.close()
        remove_dead_temp_files(folder, include_own=True)
        raise

    for name, stream in streams.items():
        os.replace(stream.path, folder / f"{name}.npy")
    if has_gt:
        _write_npy(folder / "targets.npy", relative_targets(poses))
        _write_npy(folder / "poses.npy", poses)
    if flow_stats is not None:
        _write_npy(folder / "flow_stats.npy", flow_stats)
    if depth_stats is not None:
        _write_npy(folder / "depth_stats.npy", depth_stats)

    names = ["rgb"] + (["targets", "poses"] if has_gt else [])
    names += ["flow", "flow_stats"] if config.flow else []
    names += ["depth", "depth_stats"] if config.depth else []
    info = {}
    for name in names:
        arr = np.load(folder / f"{name}.npy", mmap_mode="r")
        info[name] = {
            "shape": list(arr.shape),
            "dtype": str(arr.dtype),
            "nbytes": (folder / f"{name}.npy").stat().st_size,
        }
    stats: dict[str, Any] = {}
    if flow_stats is not None:
        tot = _combine(flow_stats)  # (2, 5)
        stats["flow"] = {c: tot[:, j].tolist() for j, c in enumerate(STAT_COLUMNS)}
    if depth_stats is not None:
        tot = _combine(depth_stats[:, None, :])[0]
        stats["depth"] = {c: float(tot[j]) for j, c in enumerate(STAT_COLUMNS)}
    seconds = time.perf_counter() - t0
    manifest = {
        "complete": True,
        "format_version": CACHE_FORMAT_VERSION,
        "key": key,
        "sequence": seq.seq_id,
        "n_frames": n,
        "crop_box": list(plan.crop_box),
        "image_size": list(plan.size),
        "native_image_size": list(plan.native_size),
        "has_poses": has_gt,
        "source": payload,
        "arrays": info,
        "stats": stats,
        "build_seconds": round(seconds, 3),
        "build_pid": os.getpid(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    mtmp = _tmp_name(folder / MANIFEST)
    with open(mtmp, "w") as f:
        json.dump(manifest, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(mtmp, folder / MANIFEST)
    log.info(
        "sequence %s: built %s, %d frames in %.1f s (%.1f frames/s)",
        seq.seq_id,
        folder,
        n,
        seconds,
        n / max(seconds, 1e-9),
    )
    return load_cache(folder, expected_key=key)


def _combine(stats: np.ndarray) -> np.ndarray:
    """Combine per-frame ``(..., F, A, 5)`` stats over the frame axis -> ``(A, 5)``."""
    stats = np.asarray(stats, dtype=np.float64)
    return np.stack(
        [
            stats[..., 0].sum(0),
            stats[..., 1].sum(0),
            stats[..., 2].sum(0),
            stats[..., 3].min(0),
            stats[..., 4].max(0),
        ],
        axis=-1,
    )


def _init_worker() -> None:
    # One OpenCV thread per process: the processes already use the cores.
    import cv2

    cv2.setNumThreads(1)


def _build_worker(args: tuple) -> tuple[str, str | None, list[str]]:
    _init_worker()
    root, seq_id, cache_dir, config, missing_modality, require_poses = args
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        entry = build_sequence_cache(
            root,
            seq_id,
            cache_dir,
            config,
            missing_modality=missing_modality,
            progress=False,
            require_poses=require_poses,
        )
    return seq_id, None if entry is None else str(entry.path), [str(w.message) for w in caught]


def build_caches(
    root: PathLike,
    seq_ids: Iterable[str],
    cache_dir: PathLike,
    config: PrepConfig = PrepConfig(),  # noqa: B008
    *,
    missing_modality: MissingPolicy = "skip",
    num_workers: int = 0,
    progress: bool = True,
    require_poses: bool = True,
) -> dict[str, CacheEntry]:
    """Build or reuse the caches of several sequences; skipped ones are absent from the result.

    ``num_workers > 1`` builds sequences in parallel spawn processes (one sequence each);
    complete caches are found in the parent first, so only missing ones are dispatched.
    """
    from egofusion.data.kitti import MissingLidarWarning

    seq_ids = list(seq_ids)
    out: dict[str, CacheEntry] = {}
    if num_workers <= 1:
        for s in seq_ids:
            entry = build_sequence_cache(
                root,
                s,
                cache_dir,
                config,
                missing_modality=missing_modality,
                progress=progress,
                require_poses=require_poses,
            )
            if entry is not None:
                out[s] = entry
        return out

    todo = []
    for s in seq_ids:
        entry = _try_existing(root, s, cache_dir, config, require_poses)
        if entry is not None:
            out[s] = entry
        else:
            todo.append(s)
    if todo:
        if config.depth and missing_modality == "error":
            _check_velodyne(root, todo)
        jobs = [
            (str(root), s, str(cache_dir), config, missing_modality, require_poses) for s in todo
        ]
        with (
            ProcessPoolExecutor(
                min(num_workers, len(jobs)),
                mp_context=get_context("spawn"),
                # The initializer is a light module's function, so it runs (and the worker is
                # tied to this process) before the heavy imports of the first task.
                initializer=die_with_parent,
                initargs=(os.getpid(),),
            ) as ex,
            _progress(progress) as bar,
        ):
            task = bar.add_task(
                f"prep {len(jobs)} sequences ({num_workers} workers)", total=len(jobs)
            )
            futures = [ex.submit(_build_worker, j) for j in jobs]
            for fut in as_completed(futures):
                s, path, msgs = fut.result()
                for m in msgs:
                    warnings.warn(m, MissingLidarWarning, stacklevel=2)
                if path is not None:
                    out[s] = load_cache(path)
                bar.advance(task)
    return {s: out[s] for s in seq_ids if s in out}


def _try_existing(
    root: PathLike, seq_id: str, cache_dir: PathLike, config: PrepConfig, require_poses: bool
):
    from egofusion.data.kitti import open_sequence

    seq = open_sequence(root, seq_id, require_poses=require_poses)
    if config.depth and not seq.has_velodyne:
        return None
    folder = cache_folder(cache_dir, seq, config)
    try:
        return load_cache(folder, expected_key=folder.name.rsplit("-", 1)[1])
    except CacheInvalid:
        return None


def _check_velodyne(root: PathLike, seq_ids: Sequence[str]) -> None:
    from egofusion.data.kitti import open_sequence

    for s in seq_ids:
        seq = open_sequence(root, s, require_poses=False)
        if not seq.has_velodyne:
            raise MissingModality(
                f"sequence {s} has no velodyne/ folder ({seq.path}) but depth was requested; "
                "drop 'depth' from the modalities or the sequence"
            )
