"""LiDAR depth as an image: project a velodyne scan into the left colour camera (image_2).

The depth modality of the dissertation (§3.2, Fig. 3.3c) is the scan projected onto the image
plane with KITTI's calibration. Numpy only; it sits between the reader (kitti.py) and the cache.

Pixel convention: pixel ``(row i, col j)`` has its centre at image coordinates ``(u=j, v=i)``
and covers ``[j - 0.5, j + 0.5) x [i - 0.5, i + 0.5)``, so a projection ``(u, v)`` lands in
``(floor(v + 0.5), floor(u + 0.5))``. The value stored is ``w``, the third row of
``P2 @ T_cam0_velo @ X``: the depth along camera 2's optical axis (rectified frames share the
z axis, so it equals z in cam0 plus P2's tiny t_z).
"""

from __future__ import annotations

import numpy as np

__all__ = ["project_lidar", "project_points"]


def project_points(
    points_velo: np.ndarray, P2: np.ndarray, T_cam0_velo: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project ``(M, 3|4)`` velodyne points; returns ``u (M,)``, ``v (M,)``, depth ``w (M,)``.

    Points with ``w <= 0`` get ``u = v = nan``; nothing is clipped to the image here.
    """
    pts = np.asarray(points_velo)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"points_velo must be (M, 3) or (M, 4), got {pts.shape}")
    P2 = np.asarray(P2, dtype=np.float64)
    T_cam0_velo = np.asarray(T_cam0_velo, dtype=np.float64)
    if P2.shape != (3, 4) or T_cam0_velo.shape != (4, 4):
        raise ValueError(
            f"P2 must be (3, 4) and T_cam0_velo (4, 4), got {P2.shape}, {T_cam0_velo.shape}"
        )
    M = P2 @ T_cam0_velo  # (3, 4): velodyne -> image_2 homogeneous pixels
    x, y, z = (pts[:, k].astype(np.float64) for k in range(3))
    # Row by row instead of an (M, 3) @ (3, 3) matmul: no BLAS threads, steadier on 2 cores.
    su, sv, w = (M[r, 0] * x + M[r, 1] * y + M[r, 2] * z + M[r, 3] for r in range(3))
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(w > 0, w, np.nan)
        u = su / safe
        v = sv / safe
    return u, v, w


def project_lidar(
    points_velo: np.ndarray,
    P2: np.ndarray,
    T_cam0_velo: np.ndarray,
    image_size: tuple[int, int],
    min_depth: float = 0.1,
) -> np.ndarray:
    """Sparse depth image ``(H, W)`` float32 from a scan ``(M, 3|4)`` in the velodyne frame.

    ``image_size`` is ``(W, H)``. Points with depth ``w <= min_depth`` (behind or at the camera)
    and points outside the image are dropped; where several points hit one pixel the nearest
    wins (z-buffer); pixels without a return are 0.
    """
    W, H = (int(s) for s in image_size)
    pts = np.asarray(points_velo)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"points_velo must be (M, 3) or (M, 4), got {pts.shape}")
    P2 = np.asarray(P2, dtype=np.float64)
    T_cam0_velo = np.asarray(T_cam0_velo, dtype=np.float64)
    if P2.shape != (3, 4) or T_cam0_velo.shape != (4, 4):
        raise ValueError(
            f"P2 must be (3, 4) and T_cam0_velo (4, 4), got {P2.shape}, {T_cam0_velo.shape}"
        )
    M = P2 @ T_cam0_velo  # (3, 4)
    x, y, z = (pts[:, k].astype(np.float64) for k in range(3))
    # The same arithmetic as project_points, but depth first: about half of a 360-degree scan
    # is behind the camera and is dropped before the two other rows and the divisions.
    w = M[2, 0] * x + M[2, 1] * y + M[2, 2] * z + M[2, 3]
    keep = np.flatnonzero(w > min_depth)  # NaN compares False
    x, y, z, w = x[keep], y[keep], z[keep], w[keep]
    u = (M[0, 0] * x + M[0, 1] * y + M[0, 2] * z + M[0, 3]) / w
    v = (M[1, 0] * x + M[1, 1] * y + M[1, 2] * z + M[1, 3]) / w
    col = np.floor(u + 0.5)
    row = np.floor(v + 0.5)
    inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    col, row, w = col[inside].astype(np.int64), row[inside].astype(np.int64), w[inside]
    # z-buffer: an unbuffered minimum per pixel (nearest wins, whatever the point order, so
    # deterministic). Rounding to float32 first keeps the result exact: the cast is monotone,
    # so the float32 minimum is the float32 of the float64 minimum. ~15x faster than sorting
    # by (pixel, depth) with lexsort at 120k points.
    depth = np.full(H * W, np.inf, dtype=np.float32)
    if w.size:
        np.minimum.at(depth, row * W + col, w.astype(np.float32))
    depth[np.isinf(depth)] = 0.0
    return depth.reshape(H, W)
