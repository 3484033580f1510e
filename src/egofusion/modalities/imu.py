"""imu: the accelerometer and gyroscope between frames t and t+1, ``(T=11, C=6)`` float32 a pair.

Read from the sequence's ``oxts/`` folder (KITTI raw's OXTS records at about 100 Hz, on
times.txt's clock: :mod:`egofusion.data.kitti_imu`) and resampled by
:func:`~egofusion.data.kitti_imu.pair_windows` onto 11 evenly spaced times from t_k to t_{k+1}
inclusive (Visual-Selective VIO's window). Channels, in the IMU frame (x forward, y left, z up):
``ax, ay, az`` specific force in m/s^2, gravity included, and ``wx, wy, wz`` in rad/s.

A sequence without ``oxts/`` (KITTI 03 has no raw drive; a real sequence whose IMU was not
imported) is handled like a sequence without ``velodyne/`` for depth: skipped with a warning or,
with ``data.missing_modality=error``, an error; either message names the folder and
``egofusion-kitti-imu``, the command that builds it from KITTI raw.

Normalised per channel with the training split's mean and std (``NormStats.extra["imu"]``, in
the checkpoint). Training augmentation: one constant bias per axis over a sample (its window,
and every pair of a temporal window), uniform in ``[-accel_bias, accel_bias]`` m/s^2 for the
accelerometer and ``[-gyro_bias, gyro_bias]`` rad/s for the gyroscope, the slowly drifting
offsets of a MEMS IMU. Encoded by a 1-D CNN (``cnn1d``: 6 -> 64 -> 128 -> 256 over the 11
samples) unless ``+fusion.sequence_encoder`` names another (``bilstm``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import Any

from egofusion.modalities.base import Modality
from egofusion.modalities.registry import register_modality

__all__ = [
    "IMU",
    "IMU_LENGTH",
    "IMU_CHANNELS",
    "IMU_STD_FLOOR",
    "DEFAULT_BIAS",
    "fit_imu_stats",
    "imu_bias",
    "imu_window_stats",
]

IMU_LENGTH = 11  # samples per frame pair: 100 Hz over a 10 Hz pair, both ends included
IMU_CHANNELS = ("ax", "ay", "az", "wx", "wy", "wz")
#: Smallest standard deviation a channel is divided by (m/s^2 or rad/s): a channel that never
#: moves in the training split (the roll rate of a planar drive) is not blown up by 1/std.
IMU_STD_FLOOR = 1e-3
#: Bias half-ranges of the training augmentation: m/s^2 (accelerometer), rad/s (gyroscope).
DEFAULT_BIAS = {"accel_bias": 0.1, "gyro_bias": 0.005}
_REQUIRES = (
    "oxts/ folder (its IMU; egofusion-kitti-imu builds it from KITTI raw for a real sequence, "
    "the synthetic world writes it)"
)


@functools.lru_cache(maxsize=4)
def _windows(seq_dir: str, times: bytes, mtime_ns: int) -> Any:
    """``(N-1, 11, 6)`` float32 windows of a sequence (memoised: compute runs once a pair)."""
    import numpy as np

    from egofusion.data.kitti_imu import pair_windows, read_imu

    frame_times = np.frombuffer(times, dtype=np.float64)
    windows, _ = pair_windows(read_imu(seq_dir), frame_times, length=IMU_LENGTH)
    windows.setflags(write=False)
    return windows


def imu_window_stats(row: Any) -> Any:
    """``(6, 5)`` per-channel statistics of one ``(T, 6)`` window: count, sum, sumsq, min, max."""
    import numpy as np

    x = np.asarray(row, dtype=np.float64)
    return np.stack(
        [np.full(x.shape[1], x.shape[0]), x.sum(0), (x * x).sum(0), x.min(0), x.max(0)], axis=1
    )


def _compute(frames: Any, t: int) -> tuple[Any, Any]:
    import numpy as np

    from egofusion.data.kitti_imu import imu_files

    seq = frames.seq
    times = np.ascontiguousarray(seq.times, dtype=np.float64)
    data_file = imu_files(seq.path)[0]
    row = _windows(str(seq.path), times.tobytes(), data_file.stat().st_mtime_ns)[t]
    return row, imu_window_stats(row)


def fit_imu_stats(rows: Any, image_size: tuple[int, int]) -> dict[str, Any]:
    """``(K, 6, 5)`` training windows' statistics -> ``{"mean": [6], "std": [6]}`` per channel
    (each std at least :data:`IMU_STD_FLOOR`)."""
    import numpy as np

    n, s, ss = rows[..., 0].sum(0), rows[..., 1].sum(0), rows[..., 2].sum(0)
    n = np.maximum(n, 1.0)
    mean = s / n
    std = np.sqrt(np.maximum(ss / n - mean * mean, 0.0))
    std = np.maximum(std, IMU_STD_FLOOR)
    return {
        "channels": list(IMU_CHANNELS),
        "mean": [float(v) for v in mean],
        "std": [float(v) for v in std],
    }


def _normalizer(norm_stats: Any, **options: Any) -> Callable[[Any], Any]:
    import torch

    st = norm_stats.extra.get("imu")
    if not st:
        raise ValueError(
            "the imu modality needs its training-split statistics in NormStats.extra['imu'] "
            "(mean and std per channel); compute_norm_stats fits them from the training split"
        )
    mean = torch.tensor(st["mean"], dtype=torch.float32)  # (6,), broadcast over (k, T, 6)
    std = torch.tensor(st["std"], dtype=torch.float32)
    return lambda x: (x - mean) / std


def imu_bias(params: Mapping[str, float]) -> Callable[[Any], Any]:
    """One bias draw: ``x (k, T, 6) -> x + b``, ``b`` uniform per axis in
    ``[-accel_bias, accel_bias]`` (ax, ay, az) and ``[-gyro_bias, gyro_bias]`` (wx, wy, wz).

    The draw (torch RNG) happens on the first application, so a sample that does not serve the
    IMU draws nothing: the random stream of rgb, flow and depth runs is the one it was before
    the IMU existed. Later applications (the other pairs of a temporal window) reuse it. No
    batched form (``Modality.augmentation_batch``): the dataset applies it to each sample while
    it draws the batch, so the first-use draw follows the sample's other draws, as it does when
    the sample is augmented alone (``FrameDataset.sample``).
    """
    half = [float(params.get("accel_bias", 0.0))] * 3 + [float(params.get("gyro_bias", 0.0))] * 3
    drawn: list[Any] = []

    def apply(x):
        import torch

        if not drawn:
            drawn.append((torch.rand(6) * 2.0 - 1.0) * torch.tensor(half))
        return x + drawn[0].to(x.dtype)

    return apply


def _available(seq: Any) -> bool:
    from egofusion.data.kitti_imu import has_imu

    return has_imu(seq.path)


def _source_files(seq: Any, n: int) -> list[Any]:
    from egofusion.data.kitti_imu import imu_files

    return list(imu_files(seq.path))


IMU = register_modality(
    Modality(
        name="imu",
        channels=len(IMU_CHANNELS),
        kind="sequence",
        length=IMU_LENGTH,
        rows="pair",
        compute=_compute,
        available=_available,
        requires=_REQUIRES,
        source_files=_source_files,
        key={"version": 1, "length": IMU_LENGTH, "channels": list(IMU_CHANNELS)},
        dtype="float32",
        stats_shape=(len(IMU_CHANNELS), 5),
        fit_stats=fit_imu_stats,
        normalizer=_normalizer,
        augmentation=imu_bias,
        augmentation_params=DEFAULT_BIAS,
        encoder_family="cnn1d",
        encoder="cnn1d",
    )
)
