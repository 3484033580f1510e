"""Tiny, valid KITTI-odometry sequences on disk for tests (import: ``from kitti_factory import ...``).

``write_kitti_sequence(tmp_path)`` writes, with the writers of ``egofusion.data.kitti`` only::

    <root>/sequences/NN/image_2/000000.png ...   random texture that slides left as the car moves
    <root>/sequences/NN/velodyne/000000.bin ...  random points in front of the car (optional)
    <root>/sequences/NN/calib.txt                KITTI seq-00 P0..P3 scaled to ``size``, seq-00 Tr
    <root>/sequences/NN/times.txt                0.0, 0.1, ... (10 Hz)
    <root>/poses/NN.txt                          straight line with a little constant yaw rate

Everything is deterministic in ``seed``. Calling it again with another ``seq_id`` adds a
sequence to the same root. Tests that need a broken input corrupt one file afterwards.
"""

from __future__ import annotations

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
    "KITTI_K",
    "KITTI_T_CAM0_VELO",
    "kitti_calibration",
    "straight_poses",
    "write_kitti_sequence",
]

KITTI_SIZE = (1241, 376)  # (W, H) of sequences 00-02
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


def _texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Random texture with structure at a few scales (good for flow), ``(H, W, 3)`` uint8."""
    import cv2

    img = np.zeros((height, width, 3), np.float32)
    for cell, weight in ((1, 0.3), (3, 0.4), (9, 0.3)):
        h, w = -(-height // cell) + 1, -(-width // cell) + 1
        coarse = rng.random((h, w, 3), dtype=np.float32)
        up = cv2.resize(coarse, (w * cell, h * cell), interpolation=cv2.INTER_LINEAR)
        img += weight * up[:height, :width]
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def write_kitti_sequence(
    root: str | Path,
    seq_id: str = "00",
    n_frames: int = 5,
    size: tuple[int, int] = (64, 32),
    with_velodyne: bool = True,
    seed: int = 0,
    motion: tuple[float, float] = (1.0, 0.01),
    with_poses: bool = True,
    points_per_scan: int = 400,
    scale: float = 1.0,
) -> Path:
    """Write a small valid KITTI-layout sequence under ``root``; returns ``<root>/sequences/NN``.

    Args:
        root: dataset root (``data.root``); created if missing.
        seq_id: two-digit sequence id.
        n_frames: frames N (images, scans, poses and times all get N).
        size: image ``(W, H)``; P0..P3 are KITTI's scaled to it.
        with_velodyne: False writes no ``velodyne/`` folder (like KITTI's 03).
        seed: seeds textures and scans.
        motion: ``(forward step m, yaw step rad)`` per frame for the poses.
        with_poses: False writes no ``poses/NN.txt`` (like KITTI 11-21).
        points_per_scan: points M per scan, x in [2, 40] m ahead, y in [-10, 10], z in [-1.7, 1].
        scale: written as ``S`` in calib.txt when != 1 (synthetic worlds).
    """
    root = Path(root)
    W, H = size
    rng = np.random.default_rng(seed)
    seq_dir = root / "sequences" / seq_id

    write_calib(seq_dir / "calib.txt", kitti_calibration(size, scale))
    write_times(seq_dir / "times.txt", np.arange(n_frames) * 0.1)
    if with_poses:
        write_poses(root / "poses" / f"{seq_id}.txt", straight_poses(n_frames, *motion))

    # One wide texture; frame i is a window shifted by i pixels, so flow is roughly (-1, 0).
    base = _texture(rng, H, W + n_frames)
    for i in range(n_frames):
        write_image(seq_dir / "image_2" / f"{i:06d}.png", np.ascontiguousarray(base[:, i : i + W]))
        if with_velodyne:
            pts = np.empty((points_per_scan, 4), np.float32)
            pts[:, 0] = rng.uniform(2.0, 40.0, points_per_scan)
            pts[:, 1] = rng.uniform(-10.0, 10.0, points_per_scan)
            pts[:, 2] = rng.uniform(-1.7, 1.0, points_per_scan)
            pts[:, 3] = rng.uniform(0.0, 1.0, points_per_scan)
            write_velodyne(seq_dir / "velodyne" / f"{i:06d}.bin", pts)
    return seq_dir
