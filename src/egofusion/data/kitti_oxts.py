"""The IMU of real KITTI odometry sequences, built from the raw drives' unsynced OXTS.

KITTI odometry ships no IMU. Each of its sequences 00-10 but 03 is a stretch of synced frames of
one KITTI raw drive (devkit readme, "Mapping to Raw Data": :data:`ODOMETRY_TO_RAW`), and that
drive's unsynced ``_extract`` recording holds the OXTS RT3003 records at about 100 Hz (the
``_sync`` drive's oxts/ is resampled to the 10 Hz frames, too coarse for the IMU). This module
reads, from ``<raw>/<date>/``::

    <date>_drive_NNNN_extract/oxts/timestamps.txt   one absolute time a line, 2011-10-03 12:55:34.864338432
    <date>_drive_NNNN_extract/oxts/data/*.txt       one file a sample, one line of the 30 OXTS fields
    <date>_drive_NNNN_sync/image_02/timestamps.txt  the camera times of the synced frames
    calib_imu_to_velo.txt                           R (9) and T (3), IMU -> velodyne

and writes the sequence's ``oxts/`` in the format of :mod:`egofusion.data.kitti_imu`
(:func:`~egofusion.data.kitti_imu.write_imu`), on the clock of the sequence's ``times.txt``.

Alignment: odometry frame i is synced frame ``first + i`` of the drive, so a sample's time on
the odometry clock is ``t_abs(sample) - t_abs(image_02 frame first) + times[0]``. The synced
camera times minus their first one are checked against ``times.txt`` (an
:class:`OxtsClockWarning` past ``clock_tolerance``). The samples kept run from the last one at or
before frame 0 to the first one at or after the last frame.

Timestamp faults, decided here: a sample whose time is not after every earlier one (a duplicate
line, or the clock stepping back) or whose line is blank is dropped, as the reader of the written files requires
increasing times and a repeated time carries no new information; a step longer than 1.5 times
the median step is a hole, reported (not filled): :func:`~egofusion.data.kitti_imu.pair_windows`
interpolates across it and flags the frame pairs with too few samples. Both warn with an
:class:`OxtsTimestampWarning` naming the file (KITTI's 2011_10_03_drive_0027, sequence 00, has
such holes). Only the data files of the kept samples are read; each must be one line of 30
finite numbers, else a :class:`~egofusion.data.kitti_errors.KittiFormatError` names file:line.

The command line is :mod:`egofusion.data.kitti_imu_cli` (``egofusion-kitti-imu``).
"""

from __future__ import annotations

import datetime as dt
import math
import os
import re
import time
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from egofusion.data.kitti import read_times, sequence_dir
from egofusion.data.kitti_errors import KittiDataWarning, KittiFormatError
from egofusion.data.kitti_imu import (
    OXTS_FIELDS,
    pair_windows,
    read_calib_imu_to_velo,
    read_imu,
    write_imu,
)
from egofusion.data.kitti_text import numeric_lines, read_text

__all__ = [
    "RawDrive",
    "ODOMETRY_TO_RAW",
    "NO_RAW_IMU",
    "HOLE_FACTOR",
    "CLOCK_TOLERANCE_S",
    "MissingImuWarning",
    "OxtsTimestampWarning",
    "OxtsClockWarning",
    "ImuBuildSummary",
    "parse_raw_timestamp",
    "read_raw_timestamps",
    "read_oxts_file",
    "read_oxts_data",
    "read_calib_time",
    "increasing_mask",
    "find_holes",
    "imu_sequences",
    "build_sequence_imu",
    "build_imu",
]

PathLike = str | os.PathLike

#: A step longer than this many median steps is a timestamp hole.
HOLE_FACTOR = 1.5
#: Largest tolerated difference (s) between the synced camera times and ``times.txt``; KITTI's
#: times.txt has 7 significant digits (0.1 ms at 470 s), so a few ms is well above rounding.
CLOCK_TOLERANCE_S = 0.005


@dataclass(frozen=True)
class RawDrive:
    """One KITTI raw drive and the inclusive range ``first..last`` of its synced frames that
    make an odometry sequence."""

    date: str  # "2011_10_03"
    drive: str  # "0027"
    first: int
    last: int

    @property
    def name(self) -> str:
        """``<date>_drive_<NNNN>``, the prefix of the drive's folders and zips."""
        return f"{self.date}_drive_{self.drive}"

    @property
    def n_frames(self) -> int:
        return self.last - self.first + 1

    @property
    def day(self) -> dt.date:
        return dt.datetime.strptime(self.date, "%Y_%m_%d").date()

    def extract_oxts(self, raw_root: PathLike) -> Path:
        """``<raw>/<date>/<name>_extract/oxts``."""
        return Path(raw_root) / self.date / f"{self.name}_extract" / "oxts"

    def sync_camera_times(self, raw_root: PathLike) -> Path:
        """``<raw>/<date>/<name>_sync/image_02/timestamps.txt``."""
        return Path(raw_root) / self.date / f"{self.name}_sync" / "image_02" / "timestamps.txt"

    def calib(self, raw_root: PathLike) -> Path:
        """``<raw>/<date>/calib_imu_to_velo.txt``."""
        return Path(raw_root) / self.date / "calib_imu_to_velo.txt"


#: Odometry sequence -> raw drive and synced frames (KITTI odometry devkit readme, "Mapping to
#: Raw Data"). 03 is listed for completeness; its drive's OXTS was never released (NO_RAW_IMU).
ODOMETRY_TO_RAW: Mapping[str, RawDrive] = MappingProxyType(
    {
        "00": RawDrive("2011_10_03", "0027", 0, 4540),
        "01": RawDrive("2011_10_03", "0042", 0, 1100),
        "02": RawDrive("2011_10_03", "0034", 0, 4660),
        "03": RawDrive("2011_09_26", "0067", 0, 800),
        "04": RawDrive("2011_09_30", "0016", 0, 270),
        "05": RawDrive("2011_09_30", "0018", 0, 2760),
        "06": RawDrive("2011_09_30", "0020", 0, 1100),
        "07": RawDrive("2011_09_30", "0027", 0, 1100),
        "08": RawDrive("2011_09_30", "0028", 1100, 5170),
        "09": RawDrive("2011_09_30", "0033", 0, 1590),
        "10": RawDrive("2011_09_30", "0034", 0, 1200),
    }
)
#: Sequences whose raw drive has no released IMU (skipped with a MissingImuWarning).
NO_RAW_IMU = frozenset({"03"})


class MissingImuWarning(UserWarning):
    """A sequence without a raw IMU (KITTI's 03) was skipped, as a missing LiDAR is."""


class OxtsTimestampWarning(KittiDataWarning):
    """Holes, duplicate or backward times in a raw OXTS timestamps.txt; names the file."""


class OxtsClockWarning(KittiDataWarning):
    """The synced camera times and the odometry ``times.txt`` disagree; names both files."""


_STAMP_RE = re.compile(r"^(\d{4})-(\d{2})-(\d{2})[ T](\d{2}):(\d{2}):(\d{2}(?:\.\d*)?)$")


def parse_raw_timestamp(text: str, day: dt.date) -> float:
    """``"2011-10-03 12:55:34.864338432"`` -> seconds since midnight of ``day`` (float64).

    Seconds of a day keep float64's resolution near 1e-11 s (seconds since 1970 would keep
    only 2e-7 s). Raises ValueError on another format.
    """
    m = _STAMP_RE.match(text.strip())
    if not m:
        raise ValueError(text)
    y, mo, d, h, mi = (int(g) for g in m.groups()[:5])
    days = (dt.date(y, mo, d) - day).days
    return days * 86400.0 + h * 3600.0 + mi * 60.0 + float(m.group(6))


def read_raw_timestamps(
    path: PathLike, day: dt.date | None = None, allow_blank: bool = False
) -> np.ndarray:
    """A KITTI raw ``timestamps.txt`` -> ``(N,)`` seconds since midnight of ``day`` (default:
    the first line's date). Trailing blank lines are ignored; a blank line before the last is
    NaN with ``allow_blank`` (KITTI raw has such lines where a sample was lost; the line still
    counts, as the data files are numbered by line); any other line that is not
    ``YYYY-MM-DD HH:MM:SS.fraction`` is a :class:`KittiFormatError` naming file:line."""
    path = Path(path)
    what = "one time a line as KITTI raw writes it (2011-10-03 12:55:34.864338432)"
    lines = read_text(path, what).splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    out = np.empty(len(lines), dtype=np.float64)
    for i, line in enumerate(lines):
        if allow_blank and not line.strip():
            out[i] = np.nan
            continue
        try:
            if day is None:
                day = dt.date.fromisoformat(line.strip()[:10])
            out[i] = parse_raw_timestamp(line, day)
        except ValueError:
            raise KittiFormatError(
                f"{path}:{i + 1}: expected {what}, got {line.strip()[:80]!r}"
            ) from None
    return out


def read_oxts_file(path: PathLike) -> np.ndarray:
    """One raw ``oxts/data/NNNNNNNNNN.txt``: one line of the 30 OXTS fields -> ``(30,)``."""
    path = Path(path)
    n = len(OXTS_FIELDS)
    rows = numeric_lines(path, n, "the OXTS fields lat lon alt ... orimode, KITTI raw dataformat")
    if len(rows) != 1:
        raise KittiFormatError(
            f"{path}:{2 if len(rows) else 1}: expected exactly one line of {n} OXTS fields, the "
            f"file has {len(rows)} line(s)"
        )
    return rows[0]


def _data_files(data_dir: Path, n_expected: int, times_path: Path) -> list[Path]:
    """The data files ``0000000000.txt ..`` of an oxts/data folder, one per timestamps line."""
    if not data_dir.is_dir():
        raise KittiFormatError(
            f"{data_dir}: folder not found; expected one OXTS file a line of {times_path}"
        )
    numbered = {}
    for p in data_dir.iterdir():
        if p.suffix == ".txt" and p.stem.isdigit() and not p.name.startswith("."):
            numbered[int(p.stem)] = p
    if len(numbered) != n_expected or (numbered and max(numbered) != n_expected - 1):
        missing = next((i for i in range(n_expected) if i not in numbered), None)
        hint = f"; the first missing is {missing:010d}.txt" if missing is not None else ""
        raise KittiFormatError(
            f"{data_dir}: {len(numbered)} numbered .txt file(s) for {n_expected} line(s) of "
            f"{times_path}; expected 0000000000.txt to {n_expected - 1:010d}.txt{hint}"
        )
    return [numbered[i] for i in range(n_expected)]


def read_oxts_data(oxts_dir: PathLike, indices: Iterable[int] | None = None) -> np.ndarray:
    """The samples ``indices`` (default all) of a raw ``oxts/`` folder -> ``(K, 30)``.

    The folder's ``data/`` must hold one file per line of its ``timestamps.txt``; each file read
    is validated (:func:`read_oxts_file`).
    """
    oxts_dir = Path(oxts_dir)
    times_path = oxts_dir / "timestamps.txt"
    n = len(read_raw_timestamps(times_path))
    files = _data_files(oxts_dir / "data", n, times_path)
    return _read_rows(files, range(n) if indices is None else indices)


def _read_rows(files: list[Path], indices: Iterable[int]) -> np.ndarray:
    rows = [read_oxts_file(files[i]) for i in indices]
    return np.asarray(rows, dtype=np.float64).reshape(len(rows), len(OXTS_FIELDS))


def read_calib_time(path: PathLike) -> str:
    """The ``calib_time:`` value of a KITTI raw calibration file ("unknown" when absent)."""
    for line in read_text(Path(path), "a KITTI raw calibration file").splitlines():
        key, sep, rest = line.partition(":")
        if sep and key.strip() == "calib_time":
            return rest.strip() or "unknown"
    return "unknown"


def increasing_mask(times: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: True where a time is finite and after every earlier finite one. False
    marks blank lines (NaN), duplicates and the samples after a backward step until the clock
    passes its earlier peak."""
    times = np.asarray(times, dtype=np.float64)
    finite = np.isfinite(times)
    peak = np.maximum.accumulate(np.where(finite, times, -np.inf))  # (N,) running maximum
    keep = finite.copy()
    keep[1:] &= times[1:] > peak[:-1]
    return keep


def find_holes(times: np.ndarray, factor: float = HOLE_FACTOR) -> tuple[np.ndarray, float]:
    """Indices ``k`` where ``times[k + 1] - times[k]`` exceeds ``factor`` median steps, and the
    median step. ``times`` must be increasing."""
    steps = np.diff(np.asarray(times, dtype=np.float64))
    if steps.size == 0:
        return np.empty(0, dtype=np.int64), 0.0
    median = float(np.median(steps))
    return np.flatnonzero(steps > factor * median), median


@dataclass(frozen=True)
class ImuBuildSummary:
    """What :func:`build_sequence_imu` wrote for one sequence."""

    seq_id: str
    drive: RawDrive
    out_dir: Path
    n_samples: int
    rate_hz: float
    n_holes: int
    max_gap_s: float
    n_dropped: int
    n_pairs: int
    n_short_pairs: int
    clock_diff_s: float
    seconds: float

    def line(self) -> str:
        """One line of the command's summary."""
        d = self.drive
        holes = f"{self.n_holes} hole(s)" + (
            f" (largest {self.max_gap_s:.3f} s)" if self.n_holes else ""
        )
        return (
            f"{self.seq_id}  {d.name} frames {d.first}-{d.last}: {self.n_samples} samples, "
            f"{self.rate_hz:.1f} Hz, {holes}, {self.n_dropped} dropped, "
            f"{self.n_short_pairs}/{self.n_pairs} pairs short of samples, clock "
            f"{self.clock_diff_s * 1e3:.2f} ms, {self.seconds:.1f} s -> {self.out_dir}"
        )


def _need(path: Path, seq_id: str, drive: RawDrive, zip_name: str, raw_root: Path) -> Path:
    """``path``, or a KittiFormatError saying which sequence needs it and which zip holds it."""
    if path.exists():
        return path
    raise KittiFormatError(
        f"{path}: not found; odometry sequence {seq_id} needs KITTI raw drive {drive.name} "
        f"(synced frames {drive.first}-{drive.last}): download {zip_name} from "
        f"https://www.cvlibs.net/datasets/kitti/raw_data.php and unzip it in --raw {raw_root} "
        f"(it unpacks to {drive.date}/...)"
    )


def imu_sequences(seq_ids: Iterable[str | int]) -> list[str]:
    """The given sequence ids that have a raw IMU, as two-digit strings; each one of
    :data:`NO_RAW_IMU` is skipped with a :class:`MissingImuWarning`, and one without a raw
    drive in :data:`ODOMETRY_TO_RAW` is a ValueError."""
    kept = []
    for s in seq_ids:
        sid = f"{int(s):02d}" if str(s).isdigit() and len(str(s)) < 2 else str(s)
        if sid in NO_RAW_IMU:
            d = ODOMETRY_TO_RAW[sid]
            warnings.warn(
                f"sequence {sid} has no raw IMU (KITTI released no OXTS for {d.name}); skipping "
                "it where the IMU is needed, as its missing LiDAR is skipped",
                MissingImuWarning,
                stacklevel=2,
            )
        elif sid not in ODOMETRY_TO_RAW:
            raise ValueError(
                f"sequence {sid}: no raw drive is known for it; the devkit maps "
                f"{', '.join(ODOMETRY_TO_RAW)} (without an IMU: {', '.join(sorted(NO_RAW_IMU))})"
            )
        else:
            kept.append(sid)
    return kept


def build_sequence_imu(
    raw_root: PathLike,
    odometry_root: PathLike,
    seq_id: str,
    *,
    drive: RawDrive | None = None,
    min_samples: int = 3,
    clock_tolerance: float = CLOCK_TOLERANCE_S,
) -> ImuBuildSummary:
    """Write ``<odometry_root>/sequences/<seq_id>/oxts/`` from the raw drive of ``seq_id``.

    ``drive`` overrides :data:`ODOMETRY_TO_RAW` (a drive of one's own, or a test's). Warns
    (:class:`OxtsClockWarning`, :class:`OxtsTimestampWarning`,
    :class:`~egofusion.data.kitti_imu.ImuGapWarning`) and raises :class:`KittiFormatError` as
    the module docstring says. Rerunning overwrites the files (each written atomically).
    """
    t_start = time.perf_counter()
    raw_root = Path(raw_root)
    if drive is None:
        if seq_id in NO_RAW_IMU or seq_id not in ODOMETRY_TO_RAW:
            raise ValueError(
                f"sequence {seq_id}: no raw IMU to build it from (the devkit maps "
                f"{', '.join(s for s in ODOMETRY_TO_RAW if s not in NO_RAW_IMU)}); pass drive= "
                "for a drive of your own"
            )
        drive = ODOMETRY_TO_RAW[seq_id]
    seq_dir = sequence_dir(odometry_root, seq_id)
    times_path = seq_dir / "times.txt"
    times = read_times(times_path)  # (F,) s

    oxts = _need(drive.extract_oxts(raw_root), seq_id, drive, f"{drive.name}_extract.zip",
                 raw_root)  # fmt: skip
    cam_path = _need(drive.sync_camera_times(raw_root), seq_id, drive,
                     f"{drive.name}_sync.zip", raw_root)  # fmt: skip
    calib_path = _need(drive.calib(raw_root), seq_id, drive, f"{drive.date}_calib.zip", raw_root)
    T_velo_imu = read_calib_imu_to_velo(calib_path)
    calib_time = read_calib_time(calib_path)

    # Odometry frame i is synced frame first + i; one offset maps raw time onto times.txt's.
    cam = read_raw_timestamps(cam_path, drive.day, allow_blank=True)
    if len(cam) <= drive.last:
        raise KittiFormatError(
            f"{cam_path}: {len(cam)} frame time(s); sequence {seq_id} is synced frames "
            f"{drive.first}-{drive.last} of {drive.name}, so at least {drive.last + 1} expected"
        )
    cam = cam[drive.first : drive.last + 1]
    if not np.isfinite(cam[0]):
        raise KittiFormatError(
            f"{cam_path}:{drive.first + 1}: blank line; the time of synced frame {drive.first}, "
            f"frame 0 of sequence {seq_id}, is what aligns the IMU"
        )
    if len(cam) != len(times):
        raise KittiFormatError(
            f"{times_path}: {len(times)} frame(s), but sequence {seq_id} is synced frames "
            f"{drive.first}-{drive.last} of {drive.name} ({len(cam)} frames in {cam_path})"
        )
    clock = (cam - cam[0]) - (times - times[0])  # NaN at blank lines, left out
    worst = int(np.nanargmax(np.abs(clock)))
    clock_diff = float(abs(clock[worst]))
    if clock_diff > clock_tolerance:
        warnings.warn(
            f"{cam_path} (frames {drive.first}-{drive.last}) and {times_path} disagree by up to "
            f"{clock_diff * 1e3:.1f} ms (at frame {worst}: {clock[worst] * 1e3:+.1f} ms, "
            f"tolerance {clock_tolerance * 1e3:.1f} ms); the IMU is aligned at frame 0, so later "
            "frames may be off by as much",
            OxtsClockWarning,
            stacklevel=2,
        )
    offset = times[0] - cam[0]

    stamps_path = oxts / "timestamps.txt"
    t_raw = read_raw_timestamps(stamps_path, drive.day, allow_blank=True)
    keep = increasing_mask(t_raw)
    index = np.flatnonzero(keep)  # (K,) line numbers - 1 of the samples kept
    t = t_raw[keep] + offset  # on times.txt's clock
    # From the last sample at or before frame 0 to the first at or after the last frame.
    lo = max(int(np.searchsorted(t, times[0], side="right")) - 1, 0)
    hi = min(int(np.searchsorted(t, times[-1], side="left")), len(t) - 1)
    if hi - lo < 1:
        raise KittiFormatError(
            f"{stamps_path}: the OXTS recording ({t[0] if len(t) else math.nan:.3f} to "
            f"{t[-1] if len(t) else math.nan:.3f} s on {times_path}'s clock) does not overlap "
            f"the frames ({times[0]:.3f} to {times[-1]:.3f} s); expected the extract of "
            f"{drive.name}"
        )
    index, t = index[lo : hi + 1], t[lo : hi + 1]
    # Drops are counted between the first and last line kept: the rest of the drive is unused.
    span = slice(int(index[0]), int(index[-1]) + 1)
    dropped = np.flatnonzero(~keep[span]) + span.start
    n_dropped = int(dropped.size)
    if n_dropped:
        n_blank = int(np.isnan(t_raw[dropped]).sum())
        warnings.warn(
            f"{stamps_path}: dropped {n_dropped} sample(s) within frames {drive.first}-"
            f"{drive.last}: {n_blank} blank line(s) and {n_dropped - n_blank} whose time is not "
            f"after every earlier line's (duplicates or a backward step); the first at line "
            f"{int(dropped[0]) + 1}",
            OxtsTimestampWarning,
            stacklevel=2,
        )

    holes, median = find_holes(t)
    gaps = np.diff(t)[holes]
    late = t[0] - times[0]
    early = times[-1] - t[-1]
    if holes.size or late > 0 or early > 0:
        parts = []
        if holes.size:
            k = int(holes[np.argmax(gaps)])
            frame = int(np.searchsorted(times, t[k], side="right")) - 1
            parts.append(
                f"{holes.size} timestamp hole(s) longer than {HOLE_FACTOR}x the median step "
                f"({median * 1e3:.1f} ms) within frames {drive.first}-{drive.last}; the largest "
                f"{float(gaps.max()):.3f} s from t={t[k]:.3f} s (odometry frame {max(frame, 0)})"
            )
        if late > 0:
            parts.append(f"the recording starts {late:.3f} s after frame 0")
        if early > 0:
            parts.append(f"the recording ends {early:.3f} s before the last frame")
        warnings.warn(
            f"{stamps_path}: {'; '.join(parts)}; not filled, the frame pairs short of samples "
            "are reported when the windows are checked",
            OxtsTimestampWarning,
            stacklevel=2,
        )

    fields = _read_rows(_data_files(oxts / "data", len(t_raw), stamps_path), index)
    out = write_imu(seq_dir, t, fields, T_velo_imu, calib_time)
    record = read_imu(seq_dir)
    _, valid = pair_windows(record, times, min_samples=min_samples)
    return ImuBuildSummary(
        seq_id=seq_id,
        drive=drive,
        out_dir=out,
        n_samples=len(t),
        rate_hz=record.rate_hz,
        n_holes=int(holes.size),
        max_gap_s=float(gaps.max()) if gaps.size else 0.0,
        n_dropped=n_dropped,
        n_pairs=len(valid),
        n_short_pairs=int((~valid).sum()),
        clock_diff_s=clock_diff,
        seconds=time.perf_counter() - t_start,
    )


def build_imu(
    raw_root: PathLike,
    odometry_root: PathLike,
    seq_ids: Iterable[str | int] | None = None,
    **kwargs,
) -> list[ImuBuildSummary]:
    """:func:`build_sequence_imu` for each of ``seq_ids`` (default 00-10) that has a raw IMU;
    03 is skipped with a :class:`MissingImuWarning`. ``kwargs`` go to build_sequence_imu."""
    ids = imu_sequences(ODOMETRY_TO_RAW if seq_ids is None else seq_ids)
    return [build_sequence_imu(raw_root, odometry_root, s, **kwargs) for s in ids]
