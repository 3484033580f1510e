"""KITTI odometry layout: sequence discovery and opening; the single entry point to data on disk.

Every later stage (the synthetic world, the cache, the datasets, the figure) reads and writes
sequences through this module only, so its checks are the data's contract::

    <root>/sequences/NN/image_2/NNNNNN.png   left colour camera, RGB
    <root>/sequences/NN/velodyne/NNNNNN.bin  (M, 4) float32 x, y, z, reflectance (velodyne frame)
    <root>/sequences/NN/calib.txt            P0..P3 (3x4), Tr (velodyne -> cam0, 3x4)
    <root>/sequences/NN/times.txt            one timestamp (s) per frame
    <root>/poses/NN.txt                      T_w_cam0, 12 numbers per line (3x4 row-major)

Bad input raises :class:`KittiFormatError` naming the file, the line where it applies and what
was expected, never a bare numpy traceback. Input that can still be used warns with a
:class:`KittiDataWarning` naming the file: an empty (0-byte) scan is a frame without LiDAR
points, non-finite points are dropped, folders under ``sequences/`` that are not sequence ids
(two or more digits) are ignored. Hidden files (macOS ``._*`` and ``.DS_Store``) are skipped.
Sequence 03 of KITTI ships without ``velodyne/``; it opens with ``has_velodyne=False`` and
:func:`sequences_with_depth` skips it with a warning, as the dissertation excluded it
(§3.2, ch. 4). Any image size opens (KITTI's 1241x376, 1226x370 and 1242x375 alike), one size
per sequence.

Numpy and OpenCV only: no torch, Lightning or Hydra (docs/CONTRACTS.md).

This module owns discovery (:func:`list_sequences`, :func:`sequences_with_depth`) and
:func:`open_sequence`; the calibration parser (``kitti_calib``), the pose and time readers
(``kitti_text``), the scan and image readers (``kitti_sensors``), the writers
(``kitti_writers``) and the errors (``kitti_errors``) have their own modules, re-exported here.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egofusion.data.kitti_calib import CALIB_KEYS, Calibration, read_calib
from egofusion.data.kitti_errors import (
    DOWNLOAD_HINT,
    LAYOUT,
    KittiDataWarning,
    KittiFormatError,
    MissingLidarWarning,
    NoVelodyneError,
)
from egofusion.data.kitti_sensors import read_image, read_png_size, read_velodyne
from egofusion.data.kitti_text import read_poses, read_times
from egofusion.data.kitti_writers import (
    write_calib,
    write_image,
    write_poses,
    write_times,
    write_velodyne,
)

__all__ = [
    "parse_sequences",
    "KittiFormatError",
    "NoVelodyneError",
    "MissingLidarWarning",
    "KittiDataWarning",
    "Calibration",
    "read_calib",
    "read_poses",
    "read_times",
    "read_velodyne",
    "read_image",
    "read_png_size",
    "write_calib",
    "write_poses",
    "write_times",
    "write_velodyne",
    "write_image",
    "list_sequences",
    "sequences_with_depth",
    "KittiSequence",
    "open_sequence",
    "sequence_dir",
    "pose_path",
    "DOWNLOAD_HINT",
    "CALIB_KEYS",
]

PathLike = str | os.PathLike

# Sequence folders: two or more digits (KITTI's 00-21, and a user's own recordings: 22, 100).
_SEQ_RE = re.compile(r"^\d{2,}$")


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


def _seq_id(seq_id: str | int) -> str:
    """Folder name of a sequence: ``5`` and ``"5"`` become ``"05"``; ``"100"``, ``"007"`` stay."""
    if isinstance(seq_id, int | np.integer):
        return f"{int(seq_id):02d}"
    s = str(seq_id)
    return s.zfill(2) if s.isdigit() and len(s) == 1 else s


def _looks_like_sequences(folder: Path) -> bool:
    """Whether ``folder`` is itself a ``sequences/`` folder (NN/ subfolders with KITTI files)."""
    if folder.name == "sequences":
        return True
    try:
        subs = [p for p in folder.iterdir() if p.is_dir() and p.name.isdigit()]
    except OSError:
        return False
    return any((p / "image_2").is_dir() or (p / "calib.txt").is_file() for p in subs)


def _sequences_root(root: PathLike) -> Path:
    root = Path(root)
    seq_root = root / "sequences"
    if not seq_root.is_dir():
        if root.is_dir() and _looks_like_sequences(root):
            raise KittiFormatError(
                f"{seq_root}: folder not found: data.root={root} looks like the sequences/ "
                f"folder itself; set data.root to its parent, data.root={root.resolve().parent}"
            )
        raise KittiFormatError(
            f"{seq_root}: folder not found; expected the KITTI odometry layout {LAYOUT} "
            f"under data.root={root}. {DOWNLOAD_HINT}"
        )
    return seq_root


def sequence_dir(root: PathLike, seq_id: str | int) -> Path:
    """``<root>/sequences/NN`` (not checked)."""
    return Path(root) / "sequences" / _seq_id(seq_id)


def pose_path(root: PathLike, seq_id: str | int) -> Path:
    """``<root>/poses/NN.txt`` (not checked)."""
    return Path(root) / "poses" / f"{_seq_id(seq_id)}.txt"


def list_sequences(root: PathLike) -> list[str]:
    """Sequence ids (folders of two or more digits) under ``<root>/sequences``, in numeric order.

    Other folders (``1``, ``abc``) are ignored with one :class:`KittiDataWarning` naming them;
    hidden ones (``.ipynb_checkpoints``) silently.
    """
    seq_root = _sequences_root(root)
    folders = [p.name for p in seq_root.iterdir() if p.is_dir() and not p.name.startswith(".")]
    ids = sorted((n for n in folders if _SEQ_RE.match(n)), key=lambda n: (int(n), n))
    stray = sorted(n for n in folders if not _SEQ_RE.match(n))
    if stray:
        short = [n for n in stray if n.isdigit()]
        hint = f" (rename {short[0]} to {short[0].zfill(2)} to use it)" if short else ""
        warnings.warn(
            f"{seq_root}: ignoring folder(s) {', '.join(stray)}: a sequence folder is named with "
            f"two or more digits (00, 09, 22, 100){hint}",
            KittiDataWarning,
            stacklevel=2,
        )
    return ids


def sequences_with_depth(root: PathLike, seq_ids: Iterable[str | int] | None = None) -> list[str]:
    """The given sequences (all by default) that have ``velodyne/``; warns for each one skipped.

    KITTI's sequence 03 has no LiDAR; the dissertation excluded it wherever depth is used.
    """
    ids = list_sequences(root) if seq_ids is None else [_seq_id(s) for s in seq_ids]
    kept = []
    for s in ids:
        if (sequence_dir(root, s) / "velodyne").is_dir():
            kept.append(s)
        else:
            warnings.warn(
                f"sequence {s} has no velodyne/ folder ({sequence_dir(root, s)}); skipping it "
                "where depth is needed (KITTI's 03 ships without LiDAR)",
                MissingLidarWarning,
                stacklevel=2,
            )
    return kept


@dataclass
class KittiSequence:
    """One validated sequence; build it with :func:`open_sequence`.

    ``times`` ``(N,)``; ``poses`` ``(N, 4, 4)`` T_w_cam0 or None (no ground truth);
    ``image_paths`` N PNGs of image_2; ``scan_paths`` N scans or None (``has_velodyne`` False);
    ``image_size`` ``(W, H)``, the same for every frame.
    """

    root: Path
    seq_id: str
    calib: Calibration
    times: np.ndarray
    poses: np.ndarray | None
    image_paths: list[Path]
    scan_paths: list[Path] | None
    has_velodyne: bool
    image_size: tuple[int, int]
    frame_ids: list[str] = field(default_factory=list)

    @property
    def path(self) -> Path:
        """``<root>/sequences/NN``."""
        return sequence_dir(self.root, self.seq_id)

    def __len__(self) -> int:
        return len(self.image_paths)

    def _check_index(self, i: int) -> int:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range for sequence {self.seq_id} ({n} frames)")
        return i % n

    def image(self, i: int) -> np.ndarray:
        """Frame ``i`` of image_2 as ``(H, W, 3)`` uint8 RGB."""
        path = self.image_paths[self._check_index(i)]
        img = read_image(path)
        W, H = self.image_size
        if img.shape[:2] != (H, W):
            raise KittiFormatError(
                f"{path}: decoded size {img.shape[1]}x{img.shape[0]} differs from the "
                f"sequence's {W}x{H}"
            )
        return img

    def scan(self, i: int) -> np.ndarray:
        """Scan ``i`` as ``(M, 4)`` float32 in the velodyne frame."""
        if self.scan_paths is None:
            raise NoVelodyneError(
                f"{self.path}: sequence {self.seq_id} has no velodyne/ folder, so no LiDAR scans "
                "(KITTI's 03); use sequences_with_depth() to skip it"
            )
        return read_velodyne(self.scan_paths[self._check_index(i)])

    def depth(self, i: int, min_depth: float = 0.1) -> np.ndarray:
        """Scan ``i`` projected into image_2: ``(H, W)`` float32, 0 where no return."""
        from egofusion.data.depth import project_lidar

        return project_lidar(
            self.scan(i), self.calib.P2, self.calib.T_cam0_velo, self.image_size, min_depth
        )


def _frames(folder: Path, suffix: str) -> list[Path]:
    # Hidden files are skipped: macOS writes ._000000.png next to each file on some drives.
    return sorted(
        p
        for p in folder.iterdir()
        if p.suffix == suffix and not p.name.startswith(".") and p.is_file()
    )


def open_sequence(root: PathLike, seq_id: str | int, require_poses: bool = True) -> KittiSequence:
    """Open and validate ``<root>/sequences/NN``.

    Checks: calib.txt keys, times.txt, one PNG per frame in image_2 with one size (from PNG
    headers, nothing is decoded), matching scan names in velodyne/ (if present), and equal
    counts of images, scans, poses and times. ``require_poses=False`` opens sequences without
    ground truth (KITTI 11-21); poses are still read and checked when the file exists.
    """
    root = Path(root)
    seq_root = _sequences_root(root)
    sid = _seq_id(seq_id)
    sdir = seq_root / sid
    if not sdir.is_dir():
        with warnings.catch_warnings():  # the listing's own warning is beside the point here
            warnings.simplefilter("ignore", KittiDataWarning)
            found = ", ".join(list_sequences(root)) or "none"
        raise KittiFormatError(
            f"{sdir}: sequence folder not found under data.root={root}; sequences found: {found}"
        )
    calib = read_calib(sdir / "calib.txt")
    times = read_times(sdir / "times.txt")

    img_dir = sdir / "image_2"
    if not img_dir.is_dir():
        raise KittiFormatError(
            f"{img_dir}: folder not found: sequence {sid} ({sdir}) has no left colour images; "
            "expected image_2/NNNNNN.png (KITTI data_odometry_color)"
        )
    image_paths = _frames(img_dir, ".png")
    if not image_paths:
        raise KittiFormatError(f"{img_dir}: no .png images; expected image_2/NNNNNN.png")

    image_size = read_png_size(image_paths[0])
    for p in image_paths[1:]:
        size = read_png_size(p)
        if size != image_size:
            raise KittiFormatError(
                f"{p}: image size {size[0]}x{size[1]} differs from {image_paths[0].name}'s "
                f"{image_size[0]}x{image_size[1]}; expected one size per sequence"
            )

    velo_dir = sdir / "velodyne"
    has_velodyne = velo_dir.is_dir()
    scan_paths = _frames(velo_dir, ".bin") if has_velodyne else None

    ppath = pose_path(root, sid)
    poses = None
    if ppath.is_file():
        poses = read_poses(ppath)
    elif require_poses:
        raise KittiFormatError(
            f"{ppath}: ground-truth poses of sequence {sid} not found; expected 12 numbers per "
            "line (KITTI data_odometry_poses has 00-10 only). Training and validation need "
            "poses; a sequence without them (KITTI 11-21, your own recording) can only be "
            f"predicted, without metrics: python eval.py ckpt_path=... data.test_sequences=[{sid}]"
        )

    counts = {f"images ({img_dir})": len(image_paths), f"times ({sdir / 'times.txt'})": len(times)}
    if scan_paths is not None:
        counts[f"scans ({velo_dir})"] = len(scan_paths)
    if poses is not None:
        counts[f"poses ({ppath})"] = len(poses)
    if len(set(counts.values())) > 1:
        detail = ", ".join(f"{v} {k}" for k, v in counts.items())
        raise KittiFormatError(
            f"sequence {sid}: frame counts differ: {detail}; expected one of each per frame"
        )

    frame_ids = [p.stem for p in image_paths]
    if scan_paths is not None:
        scan_ids = {p.stem for p in scan_paths}
        no_scan = [f for f in frame_ids if f not in scan_ids]
        extra = sorted(scan_ids - set(frame_ids))
        if no_scan or extra:
            detail = []
            if no_scan:
                detail.append(f"no scan for image {no_scan[0]}.png (expected {no_scan[0]}.bin)")
            if extra:
                detail.append(f"scan {extra[0]}.bin has no image {extra[0]}.png")
            raise KittiFormatError(
                f"{velo_dir}: scan names do not match image_2: {'; '.join(detail)}"
            )

    return KittiSequence(
        root=root,
        seq_id=sid,
        calib=calib,
        times=times,
        poses=poses,
        image_paths=image_paths,
        scan_paths=scan_paths,
        has_velodyne=has_velodyne,
        image_size=image_size,
        frame_ids=frame_ids,
    )
