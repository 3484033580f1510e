"""Preprocessing cache: one KITTI sequence -> cropped RGB, optical flow, depth and targets on disk.

Sits between the reader stage (``kitti``, ``flow``, ``depth``, ``crop``) and the torch datasets:
everything expensive (PNG decoding, flow, LiDAR projection) happens once here, and the
datasets only slice memory-mapped ``.npy`` files. Folder layout::

    <cache_dir>/prep/<seq>-<key>/
        rgb.npy          (N, 3, h, w)    uint8    image_2, Eigen-cropped (all N frames)
        flow.npy         (N-1, 2, h, w)  float16  flow t -> t+1 in pixels (u right, v down)
        depth.npy        (N, 1, h, w)    float16  LiDAR depth of frame t in metres, 0 = no return
        targets.npy      (N-1, 3)        float64  (dx, dz, dyaw) from geometry.relative_targets
        poses.npy        (N, 4, 4)       float64  T_w_cam0
        flow_stats.npy   (N-1, 2, 5)     float64  per frame and axis: count, sum, sumsq, min, max
        depth_stats.npy  (N, 5)          float64  per frame over valid pixels: same columns
        manifest.json    written last: key, config, shapes, dtypes, per-sequence stats

``<key>`` is a short sha1 of a canonical JSON of everything the arrays depend on (format
version, flow method/preset, crop box, min depth, frame count and the identity of the source
files), so changing any of it builds a new folder instead of silently reusing stale data.

Kill safety: each array is written to a temporary file and moved into place with
``os.replace``; ``manifest.json`` is written (the same way) only after all arrays are in
place, and :func:`load_cache` refuses a folder whose manifest is missing, unreadable or
disagrees with the arrays. A build killed midway therefore leaves nothing loadable and the
next run rebuilds that sequence while reusing the complete ones.

Per-frame statistics (``*_stats.npy``) let the data module combine training-split
normalisation statistics over any subset of frames without touching the arrays.

Numpy/OpenCV only (no torch), so builds can run in plain worker processes.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Literal

import numpy as np

from egofusion.geometry import relative_targets

__all__ = [
    "CACHE_FORMAT_VERSION",
    "STAT_COLUMNS",
    "PrepConfig",
    "CacheEntry",
    "CacheInvalid",
    "MissingModality",
    "cache_key",
    "cache_folder",
    "load_cache",
    "build_sequence_cache",
    "build_caches",
]

CACHE_FORMAT_VERSION = 1
STAT_COLUMNS = ("count", "sum", "sumsq", "min", "max")
MANIFEST = "manifest.json"

PathLike = str | os.PathLike
MissingPolicy = Literal["skip", "error"]


class CacheInvalid(RuntimeError):
    """A cache folder is incomplete (no or bad manifest) or disagrees with its manifest."""


class MissingModality(RuntimeError):
    """A requested modality cannot be produced for a sequence (depth without velodyne/)."""


@dataclass(frozen=True)
class PrepConfig:
    """What the preprocessing computes; every field is part of the cache key.

    ``flow``/``depth`` select the optional arrays (RGB, targets and poses are always stored).
    ``max_frames`` caps the frames read per sequence (quick runs); None keeps all.
    """

    flow: bool = True
    flow_method: str = "dis"
    flow_preset: str = "medium"
    raft_weights: str | None = None
    depth: bool = True
    min_depth: float = 0.1
    max_frames: int | None = None
    # An eval-time degradation (egofusion.evaluation.degrade.Degradation) applied to the raw
    # images/scans before flow and depth are computed (robustness study); None = clean.
    degradation: Any | None = None

    def __post_init__(self) -> None:
        if self.max_frames is not None and self.max_frames < 2:
            raise ValueError(f"max_frames={self.max_frames}: need at least 2 frames per sequence")


# --------------------------------------------------------------------------- key


def _file_identity(path: Path) -> list[Any]:
    st = path.stat()
    return [path.name, st.st_size, st.st_mtime_ns]


def _key_payload(seq: Any, config: PrepConfig, n_frames: int, box: tuple[int, ...]) -> dict:
    sdir = Path(seq.root) / "sequences" / seq.seq_id
    files = [sdir / "calib.txt", sdir / "times.txt", Path(seq.root) / "poses" / f"{seq.seq_id}.txt"]
    # First and last frame files stand in for the image/scan folders (hashing every file of a
    # 4541-frame sequence on each start would cost more than it protects).
    files += [seq.image_paths[0], seq.image_paths[n_frames - 1]]
    if config.depth and seq.scan_paths is not None:
        files += [seq.scan_paths[0], seq.scan_paths[n_frames - 1]]
    cfg = asdict(config)
    cfg.pop("max_frames")  # n_frames below is what matters
    if config.degradation is None:
        cfg.pop("degradation")  # clean caches keep the keys they had before degradations existed
    else:
        cfg["degradation"] = config.degradation.key
    if not config.flow:
        cfg.update(flow_method=None, flow_preset=None, raft_weights=None)
    if not config.depth:
        cfg.update(min_depth=None)
    return {
        "format_version": CACHE_FORMAT_VERSION,
        "config": cfg,
        "crop_box": list(box),
        "root": str(Path(seq.root).resolve()),
        "sequence": seq.seq_id,
        "n_frames": n_frames,
        "image_size": list(seq.image_size),
        "scale": float(seq.calib.scale),
        "files": [_file_identity(Path(p)) for p in files if Path(p).exists()],
    }


def _hash(payload: dict) -> str:
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _crop_box(seq: Any) -> tuple[int, int, int, int]:
    from egofusion.data.crop import eigen_crop_box

    top, left, h, w = (int(v) for v in eigen_crop_box(seq.image_size, seq.calib.scale))
    W, H = seq.image_size
    if top < 0 or left < 0 or top + h > H or left + w > W or h <= 0 or w <= 0:
        raise ValueError(
            f"sequence {seq.seq_id}: Eigen crop box {(top, left, h, w)} (top, left, h, w) does "
            f"not fit the {W}x{H} images at scale {seq.calib.scale}"
        )
    return top, left, h, w


def _n_frames(seq: Any, config: PrepConfig) -> int:
    n = len(seq) if config.max_frames is None else min(len(seq), config.max_frames)
    if n < 2:
        raise ValueError(f"sequence {seq.seq_id}: {n} frame(s); need at least 2 for one pair")
    return n


def cache_key(seq: Any, config: PrepConfig) -> str:
    """Short hash of the preprocessing config and the source identity of an open sequence."""
    return _hash(_key_payload(seq, config, _n_frames(seq, config), _crop_box(seq)))


def cache_folder(cache_dir: PathLike, seq: Any, config: PrepConfig) -> Path:
    """``<cache_dir>/prep/<seq>-<key>``."""
    return Path(cache_dir) / "prep" / f"{seq.seq_id}-{cache_key(seq, config)}"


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
    targets = property(lambda self: self._array("targets"), doc="(N-1, 3) float64")
    poses = property(lambda self: self._array("poses"), doc="(N, 4, 4) float64")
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


def _store_flow(
    i: int, pending: Future, flow: np.ndarray, stats: np.ndarray, window: tuple[slice, slice]
) -> None:
    """Crop, store as float16 and summarise the flow of pair (i, i+1) once it is computed."""
    f = pending.result()  # (H, W, 2) float32 pixels, computed on the full frame for context
    fi = np.asarray(f[window], dtype=np.float16).transpose(2, 0, 1)  # (2, h, w)
    flow[i] = fi
    for a in range(2):
        stats[i, a] = _frame_stats(fi[a])


def _frame_stats(x: np.ndarray) -> np.ndarray:
    """``(5,)`` (count, sum, sumsq, min, max) of ``x`` in float64; min/max are +-inf when empty."""
    x = x.astype(np.float64).ravel()
    n = x.size
    if n == 0:
        return np.array([0.0, 0.0, 0.0, np.inf, -np.inf])
    return np.array([n, x.sum(), np.dot(x, x), x.min(), x.max()])


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_npy(path: Path, arr: np.ndarray) -> None:
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        np.save(f, np.ascontiguousarray(arr))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _progress(enabled: bool):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=not enabled,
        transient=False,
    )


def build_sequence_cache(
    root: PathLike,
    seq_id: str,
    cache_dir: PathLike,
    config: PrepConfig = PrepConfig(),  # noqa: B008 - frozen dataclass, safe default
    *,
    missing_modality: MissingPolicy = "skip",
    progress: bool = True,
    force: bool = False,
) -> CacheEntry | None:
    """Build (or reuse) the cache of one sequence; returns None when it is skipped.

    A sequence without ``velodyne/`` while ``config.depth`` is set is skipped with a
    :class:`~egofusion.data.kitti.MissingLidarWarning` naming it (``missing_modality="skip"``)
    or raises :class:`MissingModality` (``"error"``). A valid existing folder is reused unless
    ``force``.
    """
    from egofusion.data.depth import project_lidar
    from egofusion.data.kitti import MissingLidarWarning, open_sequence

    if missing_modality not in ("skip", "error"):
        raise ValueError(f"missing_modality={missing_modality!r}; expected 'skip' or 'error'")
    seq = open_sequence(root, seq_id, require_poses=True)
    if config.depth and not seq.has_velodyne:
        msg = f"sequence {seq.seq_id} has no velodyne/ folder ({seq.path}) but depth was requested"
        if missing_modality == "error":
            raise MissingModality(msg + "; drop 'depth' from the modalities or the sequence")
        warnings.warn(msg + "; skipping the sequence", MissingLidarWarning, stacklevel=2)
        return None

    n = _n_frames(seq, config)
    box = _crop_box(seq)
    payload = _key_payload(seq, config, n, box)
    key = _hash(payload)
    folder = Path(cache_dir) / "prep" / f"{seq.seq_id}-{key}"
    if not force:
        try:
            return load_cache(folder, expected_key=key)
        except CacheInvalid:
            pass

    folder.mkdir(parents=True, exist_ok=True)
    # Invalidate first: from here on the folder is not loadable until the new manifest lands.
    (folder / MANIFEST).unlink(missing_ok=True)
    for stale in folder.glob("*.tmp-*"):
        stale.unlink(missing_ok=True)

    t0 = time.perf_counter()
    top, left, h, w = box
    rows, cols = slice(top, top + h), slice(left, left + w)
    poses = np.asarray(seq.poses[:n], dtype=np.float64)
    targets = relative_targets(poses)

    tmp: dict[str, Path] = {}
    arrays: dict[str, np.ndarray] = {}

    def open_tmp(name: str, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        tmp[name] = folder / f"{name}.npy.tmp-{os.getpid()}"
        arrays[name] = np.lib.format.open_memmap(tmp[name], mode="w+", dtype=dtype, shape=shape)
        return arrays[name]

    rgb = open_tmp("rgb", (n, 3, h, w), np.uint8)
    flow = open_tmp("flow", (n - 1, 2, h, w), np.float16) if config.flow else None
    depth = open_tmp("depth", (n, 1, h, w), np.float16) if config.depth else None
    flow_stats = np.zeros((n - 1, 2, 5)) if config.flow else None
    depth_stats = np.zeros((n, 5)) if config.depth else None
    flow_fn = _make_flow(config) if config.flow else None
    # Project straight into the crop: shifting the principal point by the crop corner gives
    # exactly project-then-crop (integer shift of the pixel grid) and drops the points outside
    # the crop before the z-buffer sort, the dominant cost of preprocessing.
    T_crop_img = np.array([[1.0, 0.0, -left], [0.0, 1.0, -top], [0.0, 0.0, 1.0]])
    P2_crop, T_cam0_velo = T_crop_img @ seq.calib.P2, seq.calib.T_cam0_velo

    degradation = config.degradation

    # Optical flow dominates preprocessing; OpenCV releases the GIL, so one worker thread
    # computes the flow of pair (t-1, t) while this thread reads frame t+1, projects its
    # depth and writes the arrays (one thread keeps the flow object single-user).
    prev, pending = None, None
    with _progress(progress) as bar, ThreadPoolExecutor(max_workers=1) as flow_pool:
        task = bar.add_task(f"prep {seq.seq_id} ({seq.root.name})", total=n)
        for i in range(n):
            img = seq.image(i)  # (H, W, 3) uint8
            if degradation is not None:
                img = degradation.apply_image(img, i)
            if flow is not None and prev is not None:
                submitted = flow_pool.submit(flow_fn, prev, img)
                if pending is not None:
                    _store_flow(*pending, flow, flow_stats, (rows, cols))
                pending = (i - 1, submitted)
            rgb[i] = img[rows, cols].transpose(2, 0, 1)
            if depth is not None:
                scan = seq.scan(i)
                if degradation is not None:
                    scan = degradation.apply_scan(scan, i)
                d = project_lidar(scan, P2_crop, T_cam0_velo, (w, h), config.min_depth)
                di = d.astype(np.float16)  # (h, w) metres, 0 = no return
                depth[i, 0] = di
                valid = di[di > 0]
                depth_stats[i] = _frame_stats(valid)
            prev = img
            bar.advance(task)
        if pending is not None:
            _store_flow(*pending, flow, flow_stats, (rows, cols))

    for arr in arrays.values():
        arr.flush()
    arrays.clear()  # close the memmaps before moving the files
    del rgb, flow, depth
    for name, path in tmp.items():
        _fsync(path)
        os.replace(path, folder / f"{name}.npy")
    _write_npy(folder / "targets.npy", targets)
    _write_npy(folder / "poses.npy", poses)
    if flow_stats is not None:
        _write_npy(folder / "flow_stats.npy", flow_stats)
    if depth_stats is not None:
        _write_npy(folder / "depth_stats.npy", depth_stats)

    names = ["rgb", "targets", "poses"]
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
    manifest = {
        "complete": True,
        "format_version": CACHE_FORMAT_VERSION,
        "key": key,
        "sequence": seq.seq_id,
        "n_frames": n,
        "crop_box": list(box),
        "source": payload,
        "arrays": info,
        "stats": stats,
        "build_seconds": round(time.perf_counter() - t0, 3),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    mtmp = folder / f"{MANIFEST}.tmp-{os.getpid()}"
    with open(mtmp, "w") as f:
        json.dump(manifest, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(mtmp, folder / MANIFEST)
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
    root, seq_id, cache_dir, config, missing_modality = args
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        entry = build_sequence_cache(
            root, seq_id, cache_dir, config, missing_modality=missing_modality, progress=False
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
                root, s, cache_dir, config, missing_modality=missing_modality, progress=progress
            )
            if entry is not None:
                out[s] = entry
        return out

    todo = []
    for s in seq_ids:
        entry = _try_existing(root, s, cache_dir, config)
        if entry is not None:
            out[s] = entry
        else:
            todo.append(s)
    if todo:
        if config.depth and missing_modality == "error":
            _check_velodyne(root, todo)
        jobs = [(str(root), s, str(cache_dir), config, missing_modality) for s in todo]
        with (
            ProcessPoolExecutor(
                min(num_workers, len(jobs)),
                mp_context=get_context("spawn"),
                initializer=_init_worker,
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


def _try_existing(root: PathLike, seq_id: str, cache_dir: PathLike, config: PrepConfig):
    from egofusion.data.kitti import open_sequence

    seq = open_sequence(root, seq_id)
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
        seq = open_sequence(root, s)
        if not seq.has_velodyne:
            raise MissingModality(
                f"sequence {s} has no velodyne/ folder ({seq.path}) but depth was requested; "
                "drop 'depth' from the modalities or the sequence"
            )
