"""Reader and writers for the KITTI odometry layout: the single entry point to data on disk.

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
"""

from __future__ import annotations

import math
import os
import re
import struct
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from egofusion.atomic import atomic_write, atomic_write_text
from egofusion.geometry import poses_from_kitti_rows, poses_to_kitti_rows

__all__ = [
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
]

PathLike = str | os.PathLike

CALIB_KEYS = ("P0", "P1", "P2", "P3", "Tr")
# Aliases found in other KITTI archives (raw data, tracking): accepted when "Tr" is absent.
_TR_ALIASES = ("Tr_velo_to_cam", "Tr_velo_cam")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Sequence folders: two or more digits (KITTI's 00-21, and a user's own recordings: 22, 100).
_SEQ_RE = re.compile(r"^\d{2,}$")

DOWNLOAD_HINT = (
    "Download KITTI odometry from https://www.cvlibs.net/datasets/kitti/eval_odometry.php "
    "(data_odometry_color, data_odometry_velodyne, data_odometry_calib, data_odometry_poses) "
    "and unpack all four into the same folder, or generate a synthetic world in the same "
    "layout with `egofusion-synth --preset tiny --out DIR`."
)
_LAYOUT = (
    "<root>/sequences/NN/{image_2/NNNNNN.png, velodyne/NNNNNN.bin, calib.txt, times.txt} "
    "and <root>/poses/NN.txt"
)


class KittiFormatError(ValueError):
    """A file in the KITTI layout is missing or malformed; the message names the file."""


class NoVelodyneError(KittiFormatError):
    """LiDAR was requested from a sequence that has no ``velodyne/`` folder (KITTI's 03)."""


class MissingLidarWarning(UserWarning):
    """A sequence without ``velodyne/`` was skipped where depth is needed."""


class KittiDataWarning(UserWarning):
    """Usable but suspect input (an empty scan, NaN points, a stray folder); names the file."""


# --------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class Calibration:
    """Calibration of one sequence.

    ``P`` maps "P0".."P3" to ``(3, 4)`` float64 rectified projections (camera i from the
    rectified cam0 frame); ``T_cam0_velo`` is ``(4, 4)`` float64 from ``Tr``; ``scale`` is the
    world scale that synthetic presets write as ``S: <scale>`` (1.0 for real KITTI).
    """

    P: dict[str, np.ndarray]
    T_cam0_velo: np.ndarray
    scale: float = 1.0

    @property
    def P2(self) -> np.ndarray:
        """``(3, 4)`` projection of the left colour camera (image_2)."""
        return self.P["P2"]

    @property
    def K2(self) -> np.ndarray:
        """``(3, 3)`` intrinsics of camera 2 (the left block of P2, rectified images)."""
        return self.P["P2"][:, :3].copy()

    @property
    def T_cam2_velo(self) -> np.ndarray:
        """``(4, 4)`` velodyne -> rectified cam2 frame.

        ``P2 = K2 [I | t2]`` so ``t2 = K2^-1 P2[:, 3]`` (about 6 cm along x for KITTI) and
        ``T_cam2_velo = [I | t2] @ T_cam0_velo``.
        """
        P2 = self.P["P2"]
        t2 = np.linalg.solve(P2[:, :3], P2[:, 3])
        T_cam2_cam0 = np.eye(4)
        T_cam2_cam0[:3, 3] = t2
        return T_cam2_cam0 @ self.T_cam0_velo


def _parse_numbers(text: str, path: Path, lineno: int, key: str, n: int) -> np.ndarray:
    parts = text.split()
    try:
        values = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        raise KittiFormatError(
            f"{path}:{lineno}: '{key}' should hold {n} numbers, got {text.strip()[:80]!r}"
        ) from None
    if values.size != n or not np.all(np.isfinite(values)):
        raise KittiFormatError(
            f"{path}:{lineno}: '{key}' should hold {n} finite numbers, got {values.size} "
            f"value(s): {text.strip()[:80]!r}"
        )
    return values


def read_calib(path: PathLike) -> Calibration:
    """Read a KITTI odometry ``calib.txt``: keys P0..P3 and Tr (12 numbers each, 3x4 row-major).

    Unknown keys (``R0_rect``, ``Tr_imu_velo``, ...) are tolerated and ignored; an optional
    ``S: <scale>`` sets :attr:`Calibration.scale`. ``Tr_velo_to_cam`` is accepted for ``Tr``.
    """
    path = Path(path)
    text = _read_text(path, "a calibration file with lines 'P0: <12 numbers>' ... 'Tr: ...'")
    raw: dict[str, tuple[int, str]] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        key, sep, rest = line.partition(":")
        if not sep:
            raise KittiFormatError(
                f"{path}:{lineno}: expected 'KEY: numbers', got {line.strip()[:80]!r}"
            )
        raw.setdefault(key.strip(), (lineno, rest))
    if "Tr" not in raw:
        for alias in _TR_ALIASES:
            if alias in raw:
                raw["Tr"] = raw[alias]
                break
    missing = [k for k in CALIB_KEYS if k not in raw]
    if missing:
        found = ", ".join(raw) or "none"
        raise KittiFormatError(
            f"{path}: missing calibration key(s) {', '.join(missing)}; expected "
            f"{', '.join(CALIB_KEYS)} (12 numbers each); keys found: {found}"
        )
    P = {}
    for k in ("P0", "P1", "P2", "P3"):
        lineno, rest = raw[k]
        P[k] = _parse_numbers(rest, path, lineno, k, 12).reshape(3, 4)
    lineno, rest = raw["Tr"]
    T_cam0_velo = np.eye(4)
    T_cam0_velo[:3, :] = _parse_numbers(rest, path, lineno, "Tr", 12).reshape(3, 4)
    scale = 1.0
    if "S" in raw:
        lineno, rest = raw["S"]
        scale = float(_parse_numbers(rest, path, lineno, "S", 1)[0])
        if scale <= 0:
            raise KittiFormatError(f"{path}:{lineno}: 'S' (world scale) must be > 0, got {scale}")
    if abs(np.linalg.det(P["P2"][:, :3])) < 1e-12:
        raise KittiFormatError(
            f"{path}: P2[:, :3] is singular; expected K2 [I | t] with fx, fy > 0"
        )
    return Calibration(P=P, T_cam0_velo=T_cam0_velo, scale=scale)


# --------------------------------------------------------------------------- poses, times


def _read_text(path: Path, expected: str) -> str:
    try:
        return path.read_text()
    except FileNotFoundError:
        raise KittiFormatError(f"{path}: file not found; expected {expected}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise KittiFormatError(f"{path}: cannot read ({exc}); expected {expected}") from None


def _numeric_lines(path: Path, n: int, what: str) -> np.ndarray:
    """Parse a file of ``n`` finite numbers per line into ``(L, n)``; trailing blank lines ok."""
    text = _read_text(path, f"{what}, {n} number(s) per line")
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    out = np.empty((len(lines), n), dtype=np.float64)
    for i, line in enumerate(lines):
        parts = line.split()
        try:
            if len(parts) != n:
                raise ValueError
            row = [float(p) for p in parts]
            if not all(math.isfinite(v) for v in row):
                raise ValueError
        except ValueError:
            raise KittiFormatError(
                f"{path}:{i + 1}: expected {n} finite number(s) ({what}), got "
                f"{len(parts)} field(s): {line.strip()[:80]!r}"
            ) from None
        out[i] = row
    return out


def read_poses(path: PathLike) -> np.ndarray:
    """Read a KITTI poses file: one ``T_w_cam0`` per line, 3x4 row-major; returns ``(N, 4, 4)``."""
    path = Path(path)
    rows = _numeric_lines(path, 12, "a 3x4 row-major pose T_w_cam0")
    return poses_from_kitti_rows(rows)


def read_times(path: PathLike) -> np.ndarray:
    """Read ``times.txt`` (one timestamp in seconds per line); returns ``(N,)`` float64.

    Raises :class:`KittiFormatError` naming the line (and the frame, line - 1) where a
    timestamp is not after the one before it.
    """
    path = Path(path)
    times = _numeric_lines(path, 1, "a timestamp in seconds")[:, 0].copy()
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        i = int(bad[0]) + 1  # frame i, line i + 1
        raise KittiFormatError(
            f"{path}:{i + 1}: timestamp {times[i]:.9g} s of frame {i} is not after the previous "
            f"line's {times[i - 1]:.9g} s; expected increasing times, one line per frame "
            f"({bad.size} such line(s) in the file)"
        )
    return times


# --------------------------------------------------------------------------- scans, images


def read_velodyne(path: PathLike) -> np.ndarray:
    """Read a velodyne ``.bin``: ``(M, 4)`` float32 x, y, z, reflectance in the velodyne frame.

    A 0-byte file is a frame without points: ``(0, 4)`` and a :class:`KittiDataWarning` (its
    depth map is empty). Points with a NaN or infinite value are dropped with a warning that
    says how many.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise KittiFormatError(
            f"{path}: file not found; expected a velodyne scan (float32 x, y, z, r)"
        ) from None
    if size % 16:
        raise KittiFormatError(
            f"{path}: size {size} bytes is not a multiple of 16; expected float32 records of "
            "(x, y, z, reflectance) = 16 bytes each (truncated or not a KITTI scan?)"
        )
    if size == 0:
        warnings.warn(
            f"{path}: empty scan (0 bytes) for frame {path.stem}; the frame has no LiDAR points "
            "(its depth map is all zeros)",
            KittiDataWarning,
            stacklevel=2,
        )
        return np.empty((0, 4), dtype=np.float32)
    points = np.fromfile(path, dtype="<f4").reshape(-1, 4)
    if np.isfinite(points).all():  # one flat pass (~0.2 ms); the per-row test takes ~3 ms
        return points
    finite = np.isfinite(points).all(axis=1)
    n_bad = int((~finite).sum())
    warnings.warn(
        f"{path}: dropped {n_bad} of {len(points)} points with NaN or infinite values "
        f"(frame {path.stem})",
        KittiDataWarning,
        stacklevel=2,
    )
    return points[finite]


def read_png_size(path: PathLike) -> tuple[int, int]:
    """``(W, H)`` of a PNG from its IHDR chunk (bytes 16-24), without decoding the image."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError as exc:
        raise KittiFormatError(f"{path}: cannot read ({exc}); expected a PNG image") from None
    if len(head) < 24 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise KittiFormatError(f"{path}: not a PNG file (bad signature or IHDR header)")
    width, height = struct.unpack(">II", head[16:24])
    if width == 0 or height == 0:
        raise KittiFormatError(
            f"{path}: PNG header says {width}x{height}; expected a non-empty image"
        )
    return int(width), int(height)


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _spng():
    """``pyspng`` (libspng) where installed: PNG decoding ~1.7x faster than OpenCV's libpng,
    bit-identical RGB8 (benchmarks/bench_prep_stages.py); None otherwise."""
    try:
        import pyspng
    except ImportError:
        return None
    return pyspng


def read_image(path: PathLike) -> np.ndarray:
    """Read an image as ``(H, W, 3)`` uint8 RGB (grayscale files are expanded to 3 channels).

    PNGs are decoded by libspng (``pyspng``) where it is installed, other files and PNGs
    without it by OpenCV; both give the same pixels for 8-bit PNGs.
    """
    path = Path(path)
    if not path.is_file():
        raise KittiFormatError(f"{path}: file not found; expected an image (PNG)")
    data = path.read_bytes()
    spng = _SPNG if data[:8] == PNG_SIGNATURE else None
    if spng is not None:
        try:
            img = spng.load(data, format="RGB")
        except (RuntimeError, ValueError) as err:
            raise KittiFormatError(
                f"{path}: unreadable or corrupt image ({err}); expected a valid PNG"
            ) from err
        if img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3:
            return img
        # 16-bit PNGs: OpenCV's 8-bit reduction, as without pyspng.
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise KittiFormatError(f"{path}: unreadable or corrupt image; expected a valid PNG")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


_SPNG = _spng()


# --------------------------------------------------------------------------- writers


def _fmt_row(values: Iterable[float], fmt: str = "%.12e") -> str:
    return " ".join(fmt % v for v in values)


def write_calib(
    path: PathLike,
    calib: Calibration,
    extra: dict[str, Sequence[float]] | None = None,
    write_scale: bool | None = None,
) -> Path:
    """Write ``calib.txt`` (P0..P3, Tr and, if ``scale != 1`` or ``write_scale``, ``S``).

    ``extra`` adds further keys (e.g. ``{"R0_rect": ...}``) after the standard ones.
    """
    lines = [
        f"{k}: {_fmt_row(np.asarray(calib.P[k], dtype=np.float64).reshape(12))}"
        for k in ("P0", "P1", "P2", "P3")
    ]
    T = np.asarray(calib.T_cam0_velo, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cam0_velo must be (4, 4), got {T.shape}")
    lines.append(f"Tr: {_fmt_row(T[:3, :].reshape(12))}")
    if write_scale or (write_scale is None and calib.scale != 1.0):
        lines.append(f"S: {calib.scale:.12e}")
    for k, v in (extra or {}).items():
        lines.append(f"{k}: {_fmt_row(np.ravel(np.asarray(v, dtype=np.float64)))}")
    return atomic_write_text(path, "\n".join(lines) + "\n")


def write_poses(path: PathLike, T_w_cam: np.ndarray) -> Path:
    """Write poses ``(N, 4, 4)`` (or ``(N, 3, 4)`` / ``(N, 12)``) in KITTI format, ``%.12e``."""
    T = np.asarray(T_w_cam, dtype=np.float64)
    if T.ndim == 3 and T.shape[1:] == (4, 4):
        rows = poses_to_kitti_rows(T)
    elif T.ndim == 3 and T.shape[1:] == (3, 4) or T.ndim == 2 and T.shape[1] == 12:
        rows = T.reshape(-1, 12)
    else:
        raise ValueError(f"poses must be (N, 4, 4), (N, 3, 4) or (N, 12), got {T.shape}")
    if not np.all(np.isfinite(rows)):
        raise ValueError(f"poses for {path} contain non-finite values")
    return atomic_write_text(path, "".join(_fmt_row(r) + "\n" for r in rows))


def write_times(path: PathLike, times: np.ndarray) -> Path:
    """Write ``times.txt``, one timestamp (s) per line in KITTI's ``%.6e``."""
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    return atomic_write_text(path, "".join(f"{v:.6e}\n" for v in t))


def write_velodyne(path: PathLike, points: np.ndarray) -> Path:
    """Write a scan ``(M, 4)`` x, y, z, reflectance (``(M, 3)`` gets reflectance 0) as float32."""
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"points must be (M, 3) or (M, 4), got {pts.shape}")
    if pts.shape[1] == 3:
        pts = np.concatenate([pts, np.zeros((pts.shape[0], 1), np.float32)], axis=1)
    data = np.ascontiguousarray(pts, dtype="<f4").tobytes()
    return atomic_write(path, lambda p: p.write_bytes(data))


def write_image(path: PathLike, rgb: np.ndarray) -> Path:
    """Write an ``(H, W, 3)`` uint8 RGB image as PNG (lossless, so it round-trips exactly)."""
    img = np.asarray(rgb)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    data = buf.tobytes()
    return atomic_write(path, lambda p: p.write_bytes(data))


# --------------------------------------------------------------------------- sequences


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
            f"{seq_root}: folder not found; expected the KITTI odometry layout {_LAYOUT} "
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
