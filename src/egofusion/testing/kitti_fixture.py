"""Valid KITTI-odometry sequences on disk, tiny (tests) or real-sized (``egofusion-bench``).

``write_kitti_sequence(root)`` writes, with the writers of :mod:`egofusion.data.kitti` only::

    <root>/sequences/NN/image_2/000000.png ...   a texture that slides left as the car moves
    <root>/sequences/NN/velodyne/000000.bin ...  uniform points ahead, or an HDL-64E-like scan
    <root>/sequences/NN/calib.txt                KITTI seq-00 P0..P3 scaled to ``size``, seq-00 Tr
    <root>/sequences/NN/times.txt                0.0, 0.1, ... (10 Hz)
    <root>/poses/NN.txt                          straight line with a little constant yaw rate

The defaults are seconds-sized (64x32, 400 points). Real-sized data: ``size=KITTI_SIZE`` (or
any of :data:`KITTI_SIZES`), ``realistic_scan=True`` (64 beams x 1900 azimuth steps = 121,600
points, as a real scan) and ``texture_scales=MULTISCALE_TEXTURE`` (corners at every scale, as
DIS flow needs on full-size frames). Everything is deterministic in ``seed``. Calling it again
with another ``seq_id`` adds a sequence to the same root. Tests that need a broken input
corrupt one file afterwards.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from egofusion.data.kitti import (
    Calibration,
    write_calib,
    write_image,
    write_poses,
    write_times,
    write_velodyne,
)
from egofusion.geometry import integrate_targets

__all__ = [
    "KITTI_SIZE",
    "KITTI_SIZES",
    "KITTI_K",
    "KITTI_T_CAM0_VELO",
    "HDL64_AZIMUTH_STEPS",
    "FINE_TEXTURE",
    "MULTISCALE_TEXTURE",
    "kitti_calibration",
    "straight_poses",
    "texture",
    "hdl64_scan",
    "uniform_scan",
    "write_kitti_sequence",
]

KITTI_SIZE = (1241, 376)  # (W, H) of sequences 00-02
#: (W, H) of the KITTI odometry image sizes: 00-02, 03, 04-21.
KITTI_SIZES = ((1241, 376), (1242, 375), (1226, 370))
# Sequence 00, rectified intrinsics (shared by P0..P3) and per-camera offsets (docs: REFERENCE.md).
KITTI_K = np.array([[718.856, 0.0, 607.1928], [0.0, 718.856, 185.2157], [0.0, 0.0, 1.0]])
_KITTI_P_COL3 = {
    "P0": (0.0, 0.0, 0.0),
    "P1": (-386.1448, 0.0, 0.0),
    "P2": (45.38225, -0.1130887, 0.003779761),
    "P3": (-337.2877, 2.369057, 0.004915215),
}
KITTI_T_CAM0_VELO = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
#: Azimuth steps of a realistic scan: x 64 beams = 121,600 rays, about a KITTI HDL-64E scan.
HDL64_AZIMUTH_STEPS = 1900
#: (cell px, weight) of the texture's noise octaves. FINE: 1-9 px (small test images);
#: MULTISCALE: 2-32 px, corners at every pyramid level for DIS on 1241x376 frames.
FINE_TEXTURE = ((1, 0.3), (3, 0.4), (9, 0.3))
MULTISCALE_TEXTURE = ((2, 0.25), (8, 0.4), (32, 0.35))


def kitti_calibration(size: tuple[int, int] = KITTI_SIZE, scale: float = 1.0) -> Calibration:
    """KITTI seq-00 calibration with intrinsics scaled from 1241x376 to ``size`` ``(W, H)``.

    Each P_i keeps KITTI's camera offset ``t_i = K^-1 P_i[:, 3]`` in metres; only K changes.
    """
    sx, sy = size[0] / KITTI_SIZE[0], size[1] / KITTI_SIZE[1]
    K = KITTI_K.copy()
    K[0] *= sx
    K[1] *= sy
    P = {}
    for key, col3 in _KITTI_P_COL3.items():
        t = np.linalg.solve(KITTI_K, np.asarray(col3))
        P[key] = K @ np.hstack([np.eye(3), t[:, None]])
    return Calibration(P=P, T_cam0_velo=KITTI_T_CAM0_VELO.copy(), scale=scale)


def straight_poses(n_frames: int, step: float = 1.0, yaw_step: float = 0.01) -> np.ndarray:
    """``(n_frames, 4, 4)`` T_w_cam0: ``step`` m forward (z) and ``yaw_step`` rad per frame."""
    targets = np.tile([0.0, step, yaw_step], (max(n_frames - 1, 0), 1))
    return integrate_targets(targets)


def texture(
    rng: np.random.Generator,
    height: int,
    width: int,
    scales: Sequence[tuple[int, float]] = FINE_TEXTURE,
) -> np.ndarray:
    """``(H, W, 3)`` uint8 value noise, the sum of octaves ``(cell px, weight)`` in ``scales``.

    Each octave is uniform noise on a grid of ``cell``-pixel cells, upsampled bilinearly;
    structure at several scales gives optical flow something to lock on at every level.
    """
    import cv2

    img = np.zeros((height, width, 3), np.float32)
    for cell, weight in scales:
        h, w = -(-height // cell) + 1, -(-width // cell) + 1
        coarse = rng.random((h, w, 3), dtype=np.float32)
        up = cv2.resize(coarse, (w * cell, h * cell), interpolation=cv2.INTER_LINEAR)
        img += weight * up[:height, :width]
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


_texture = texture  # the name the tests have used


def hdl64_scan(rng: np.random.Generator, n_azimuth: int = HDL64_AZIMUTH_STEPS) -> np.ndarray:
    """A scan shaped like KITTI's HDL-64E: 64 beams (+2 to -24.8 deg) x ``n_azimuth`` steps.

    Rays hit the ground (sensor 1.73 m above it) or an obstacle 4-80 m away whose range varies
    smoothly with azimuth. Returns ``(64 * n_azimuth, 4)`` float32 x, y, z, reflectance in the
    velodyne frame (x forward, y left, z up).
    """
    if n_azimuth < 1:
        raise ValueError(f"hdl64_scan: n_azimuth must be >= 1, got {n_azimuth}")
    el = np.deg2rad(np.linspace(2.0, -24.8, 64))[:, None]  # (64, 1)
    az = np.linspace(-np.pi, np.pi, n_azimuth, endpoint=False)[None, :]  # (1, A)
    walls = np.interp(
        np.linspace(0, 36, n_azimuth), np.arange(37), rng.uniform(4.0, 80.0, 37)
    )  # (A,) range of the obstacle around the car
    with np.errstate(divide="ignore"):
        r_ground = np.where(np.sin(el) < 0, 1.73 / -np.sin(el), np.inf)  # (64, 1)
    r = np.minimum(r_ground, walls[None, :]) + rng.normal(0.0, 0.02, (64, n_azimuth))
    pts = np.stack(
        [
            r * np.cos(el) * np.cos(az),
            r * np.cos(el) * np.sin(az),
            r * np.sin(el),
            rng.uniform(0.0, 1.0, r.shape),
        ],
        axis=-1,
    ).reshape(-1, 4)
    return pts.astype(np.float32)


def uniform_scan(rng: np.random.Generator, n_points: int) -> np.ndarray:
    """``(n_points, 4)`` float32: x in [2, 40] m ahead, y in [-10, 10], z in [-1.7, 1], refl."""
    pts = np.empty((n_points, 4), np.float32)
    pts[:, 0] = rng.uniform(2.0, 40.0, n_points)
    pts[:, 1] = rng.uniform(-10.0, 10.0, n_points)
    pts[:, 2] = rng.uniform(-1.7, 1.0, n_points)
    pts[:, 3] = rng.uniform(0.0, 1.0, n_points)
    return pts


def write_kitti_sequence(
    root: str | os.PathLike,
    seq_id: str = "00",
    n_frames: int = 5,
    size: tuple[int, int] = (64, 32),
    with_velodyne: bool = True,
    seed: int = 0,
    motion: tuple[float, float] = (1.0, 0.01),
    with_poses: bool = True,
    points_per_scan: int = 400,
    scale: float = 1.0,
    *,
    realistic_scan: bool = False,
    n_points: int | None = None,
    shift_px: int = 1,
    texture_scales: Sequence[tuple[int, float]] = FINE_TEXTURE,
) -> Path:
    """Write a valid KITTI-layout sequence under ``root``; returns ``<root>/sequences/NN``.

    Args:
        root: dataset root (``data.root``); created if missing.
        seq_id: two-digit sequence id.
        n_frames: frames N (images, scans, poses and times all get N).
        size: image ``(W, H)``, e.g. one of :data:`KITTI_SIZES`; P0..P3 are KITTI's scaled to it.
        with_velodyne: False writes no ``velodyne/`` folder (like KITTI's 03).
        seed: seeds textures and scans.
        motion: ``(forward step m, yaw step rad)`` per frame for the poses.
        with_poses: False writes no ``poses/NN.txt`` (like KITTI 11-21).
        points_per_scan: points M per uniform scan (see :func:`uniform_scan`).
        scale: written as ``S`` in calib.txt when != 1 (synthetic worlds; the cache crops at it).
        realistic_scan: HDL-64E-like scans (:func:`hdl64_scan`), 121,600 points unless
            ``n_points`` says otherwise.
        n_points: points per realistic scan, rounded up to a multiple of 64 beams; implies
            ``realistic_scan``.
        shift_px: pixels the texture slides left per frame (flow about ``(-shift_px, 0)``).
        texture_scales: octaves of :func:`texture`; :data:`MULTISCALE_TEXTURE` for big frames.
    """
    root = Path(root)
    W, H = size
    if W < 1 or H < 1 or n_frames < 1 or shift_px < 0:
        raise ValueError(
            f"write_kitti_sequence: need size >= (1, 1), n_frames >= 1 and shift_px >= 0; "
            f"got size={size}, n_frames={n_frames}, shift_px={shift_px}"
        )
    realistic = realistic_scan or n_points is not None
    n_azimuth = HDL64_AZIMUTH_STEPS if n_points is None else max(1, -(-n_points // 64))
    rng = np.random.default_rng(seed)
    seq_dir = root / "sequences" / seq_id

    write_calib(seq_dir / "calib.txt", kitti_calibration(size, scale))
    write_times(seq_dir / "times.txt", np.arange(n_frames) * 0.1)
    if with_poses:
        write_poses(root / "poses" / f"{seq_id}.txt", straight_poses(n_frames, *motion))

    # One wide texture; frame i is a window shifted by i * shift_px pixels.
    base = texture(rng, H, W + shift_px * n_frames, texture_scales)
    for i in range(n_frames):
        frame = np.ascontiguousarray(base[:, shift_px * i : shift_px * i + W])
        write_image(seq_dir / "image_2" / f"{i:06d}.png", frame)
        if with_velodyne:
            pts = hdl64_scan(rng, n_azimuth) if realistic else uniform_scan(rng, points_per_scan)
            write_velodyne(seq_dir / "velodyne" / f"{i:06d}.bin", pts)
    return seq_dir
