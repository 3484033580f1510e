"""IMU files of a KITTI-layout sequence: KITTI raw's OXTS records at about 100 Hz.

KITTI odometry ships no IMU; the raw drives' unsynced "extract" OXTS does. egofusion stores one
sequence's IMU next to its images, in KITTI raw's oxts conventions, one file where raw has a
folder of one-line files:

    <root>/sequences/NN/oxts/data.txt               one sample a line: the 30 OXTS fields of
                                                    KITTI raw's dataformat.txt (OXTS_FIELDS)
    <root>/sequences/NN/oxts/timestamps.txt         seconds on times.txt's clock, one a line
    <root>/sequences/NN/oxts/calib_imu_to_velo.txt  KITTI raw's R (9) and T (3): IMU -> velodyne

The model reads the accelerometer ``(ax, ay, az)``, the specific force in the IMU frame with
gravity included (``az`` is about +9.81 m/s^2 standing level), and the gyroscope
``(wx, wy, wz)`` in rad/s. The IMU frame is KITTI raw's: x forward, y left, z up. The other
fields (position, attitude, velocities, accuracies, modes) are kept as written.

Writers: the synthetic world (:mod:`egofusion.data.synth.imu`) and ``egofusion-kitti-imu``, which
builds the files of a real odometry sequence from the raw drives (:mod:`egofusion.data.kitti_oxts`).
The reader serves the ``imu`` modality (:mod:`egofusion.modalities.imu`): :func:`pair_windows`
resamples the samples between frames t and t+1 onto ``length`` evenly spaced times.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egofusion.atomic import atomic_write_text
from egofusion.data.kitti_errors import KittiDataWarning, KittiFormatError
from egofusion.data.kitti_text import numeric_lines, read_text

__all__ = [
    "OXTS_FIELDS",
    "ACCEL_FIELDS",
    "GYRO_FIELDS",
    "IMU_DIR",
    "IMU_FILES",
    "ImuRecord",
    "ImuGapWarning",
    "imu_dir",
    "has_imu",
    "imu_files",
    "read_imu",
    "write_imu",
    "read_calib_imu_to_velo",
    "format_calib_imu_to_velo",
    "pair_windows",
]

PathLike = str | os.PathLike

#: KITTI raw's dataformat.txt, in file order (30 fields a line).
OXTS_FIELDS: tuple[str, ...] = (
    "lat", "lon", "alt", "roll", "pitch", "yaw",
    "vn", "ve", "vf", "vl", "vu",
    "ax", "ay", "az", "af", "al", "au",
    "wx", "wy", "wz", "wf", "wl", "wu",
    "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode", "orimode",
)  # fmt: skip
ACCEL_FIELDS = ("ax", "ay", "az")
GYRO_FIELDS = ("wx", "wy", "wz")
_ACCEL = [OXTS_FIELDS.index(f) for f in ACCEL_FIELDS]
_GYRO = [OXTS_FIELDS.index(f) for f in GYRO_FIELDS]

IMU_DIR = "oxts"
IMU_FILES = ("data.txt", "timestamps.txt", "calib_imu_to_velo.txt")


class ImuGapWarning(KittiDataWarning):
    """IMU samples are missing where a frame pair needs them (a timestamp hole)."""


@dataclass(frozen=True)
class ImuRecord:
    """One sequence's IMU: ``times (N,)`` s on times.txt's clock, ``fields (N, 30)`` OXTS rows,
    ``T_velo_imu (4, 4)`` (IMU -> velodyne) and the folder it was read from."""

    times: np.ndarray
    fields: np.ndarray
    T_velo_imu: np.ndarray
    path: Path

    @property
    def accel(self) -> np.ndarray:
        """``(N, 3)`` specific force (ax, ay, az) in the IMU frame, m/s^2, gravity included."""
        return self.fields[:, _ACCEL]

    @property
    def gyro(self) -> np.ndarray:
        """``(N, 3)`` angular rate (wx, wy, wz) in the IMU frame, rad/s."""
        return self.fields[:, _GYRO]

    @property
    def rate_hz(self) -> float:
        """Median sample rate."""
        return float(1.0 / np.median(np.diff(self.times))) if len(self.times) > 1 else 0.0


def imu_dir(seq_dir: PathLike) -> Path:
    """``<seq_dir>/oxts``."""
    return Path(seq_dir) / IMU_DIR


def has_imu(seq_dir: PathLike) -> bool:
    """Whether the sequence folder has an IMU (``oxts/data.txt``)."""
    return (imu_dir(seq_dir) / IMU_FILES[0]).is_file()


def imu_files(seq_dir: PathLike) -> list[Path]:
    """The three IMU files of a sequence (for cache keys)."""
    d = imu_dir(seq_dir)
    return [d / name for name in IMU_FILES]


def read_calib_imu_to_velo(path: PathLike) -> np.ndarray:
    """KITTI raw's ``calib_imu_to_velo.txt`` (lines ``R: 9 numbers``, ``T: 3 numbers``;
    others such as ``calib_time`` ignored) -> ``T_velo_imu (4, 4)``."""
    path = Path(path)
    text = read_text(path, "KITTI raw's calib_imu_to_velo.txt with lines 'R: ...' and 'T: ...'")
    found: dict[str, np.ndarray] = {}
    for i, line in enumerate(text.splitlines()):
        key, sep, rest = line.partition(":")
        key = key.strip()
        if not sep or key not in ("R", "T"):
            continue
        n = 9 if key == "R" else 3
        try:
            vals = np.array([float(v) for v in rest.split()], dtype=np.float64)
        except ValueError:
            vals = np.empty(0)
        if vals.size != n or not np.all(np.isfinite(vals)):
            raise KittiFormatError(
                f"{path}:{i + 1}: expected {key}: followed by {n} finite numbers, got "
                f"{line.strip()[:80]!r}"
            )
        found[key] = vals
    missing = [k for k in ("R", "T") if k not in found]
    if missing:
        raise KittiFormatError(f"{path}: no {' or '.join(missing)} line (expected 'R: 9 numbers' "
                               "and 'T: 3 numbers', as KITTI raw's calib_imu_to_velo.txt)")  # fmt: skip
    T = np.eye(4)
    T[:3, :3] = found["R"].reshape(3, 3)
    T[:3, 3] = found["T"]
    return T


def format_calib_imu_to_velo(T_velo_imu: np.ndarray, calib_time: str = "synthetic") -> str:
    """The text of ``calib_imu_to_velo.txt`` for ``T_velo_imu (4, 4)``."""
    R = " ".join(f"{v:.9e}" for v in np.asarray(T_velo_imu)[:3, :3].ravel())
    t = " ".join(f"{v:.9e}" for v in np.asarray(T_velo_imu)[:3, 3])
    return f"calib_time: {calib_time}\nR: {R}\nT: {t}\n"


def read_imu(seq_dir: PathLike) -> ImuRecord:
    """Read ``<seq_dir>/oxts/``; every malformed line or file is a :class:`KittiFormatError`
    that names the file and line."""
    d = imu_dir(seq_dir)
    data_path, times_path, calib_path = (d / n for n in IMU_FILES)
    fields = numeric_lines(data_path, len(OXTS_FIELDS), "an OXTS record (KITTI raw dataformat)")
    times = numeric_lines(times_path, 1, "an IMU timestamp in seconds")[:, 0].copy()
    if len(times) != len(fields):
        raise KittiFormatError(
            f"{times_path}: {len(times)} timestamps for {len(fields)} samples in {data_path}; "
            "expected one line each"
        )
    if len(times) < 2:
        raise KittiFormatError(f"{data_path}: {len(times)} sample(s); expected at least 2")
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise KittiFormatError(
            f"{times_path}:{i + 1}: timestamp {times[i]:.9g} s is not after the previous line's "
            f"{times[i - 1]:.9g} s; expected increasing times ({bad.size} such line(s))"
        )
    return ImuRecord(times=times, fields=fields, T_velo_imu=read_calib_imu_to_velo(calib_path),
                     path=d)  # fmt: skip


def write_imu(
    seq_dir: PathLike,
    times: np.ndarray,
    fields: np.ndarray,
    T_velo_imu: np.ndarray,
    calib_time: str = "synthetic",
) -> Path:
    """Write the three files of ``<seq_dir>/oxts/`` (each atomically); returns the folder."""
    times = np.asarray(times, dtype=np.float64)
    fields = np.asarray(fields, dtype=np.float64)
    if fields.ndim != 2 or fields.shape[1] != len(OXTS_FIELDS) or len(times) != len(fields):
        raise ValueError(
            f"expected times (N,) and fields (N, 30), got {times.shape}, {fields.shape}"
        )
    d = imu_dir(seq_dir)
    d.mkdir(parents=True, exist_ok=True)
    atomic_write_text(d / IMU_FILES[0], "".join(" ".join(f"{v:.10g}" for v in row) + "\n"
                                                for row in fields))  # fmt: skip
    atomic_write_text(d / IMU_FILES[1], "".join(f"{t:.9f}\n" for t in times))
    atomic_write_text(d / IMU_FILES[2], format_calib_imu_to_velo(T_velo_imu, calib_time))
    return d


def pair_windows(
    record: ImuRecord,
    frame_times: np.ndarray,
    length: int = 11,
    min_samples: int = 3,
    warn: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The IMU between consecutive frames, resampled: ``(N-1, length, 6)`` float32 windows
    (ax, ay, az, wx, wy, wz) at ``length`` evenly spaced times from t_k to t_{k+1} inclusive
    (11 at 100 Hz over a 10 Hz pair, as Visual-Selective VIO), and ``(N-1,)`` bool ``valid``.

    Values are linearly interpolated between the recorded samples. A pair is not valid when fewer
    than ``min_samples`` samples fall within it (a timestamp hole, or a pair outside the
    recording); its window is still filled (interpolated across the hole, held at the ends) and
    one :class:`ImuGapWarning` names the file and the first such frames.
    """
    frame_times = np.asarray(frame_times, dtype=np.float64)
    if length < 2:
        raise ValueError(f"length={length}: a window needs at least its two end samples")
    t0, t1 = frame_times[:-1], frame_times[1:]
    u = np.linspace(0.0, 1.0, length)
    query = t0[:, None] + (t1 - t0)[:, None] * u[None, :]  # (N-1, length)
    values = np.concatenate([record.accel, record.gyro], axis=1)  # (M, 6)
    out = np.empty((*query.shape, 6), dtype=np.float32)
    for c in range(6):
        out[..., c] = np.interp(query, record.times, values[:, c])
    lo = np.searchsorted(record.times, t0, side="left")
    hi = np.searchsorted(record.times, t1, side="right")
    valid = (hi - lo) >= min_samples
    if warn and not valid.all():
        bad = np.flatnonzero(~valid)
        warnings.warn(
            f"{record.path / IMU_FILES[1]}: {bad.size} frame pair(s) have fewer than "
            f"{min_samples} IMU samples (first: pairs {', '.join(str(int(b)) for b in bad[:5])} "
            f"at t={t0[bad[0]]:.3f} s); their windows are interpolated across the gap",
            ImuGapWarning,
            stacklevel=2,
        )
    return out, valid
