"""Rigid-body geometry shared by every stage: SE(3), the planar SE(2) projection and 3-DoF targets.

Pure numpy, no torch, Lightning or Hydra. Conventions follow KITTI odometry:

- Poses are 4x4 homogeneous matrices ``T_w_cam`` (camera 0 to world), shape ``(N, 4, 4)``.
- The camera frame is x right, y down, z forward, so the road plane is x-z and yaw is the
  rotation about the (downward) y axis: ``yaw = atan2(R[0, 2], R[2, 2])``.
- A 3-DoF relative pose ``(dx, dz, dyaw)`` moves frame t to frame t+1 and is expressed in frame t.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "se3_inverse",
    "relative_se3",
    "pose_inverse",
    "relative_pose",
    "rotation_angle",
    "yaw_of",
    "wrap_angle",
    "se2_to_se3",
    "planar_project",
    "planar_params",
    "relative_targets",
    "integrate_targets",
    "poses_from_kitti_rows",
    "poses_to_kitti_rows",
]


def se3_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of one ``(4, 4)`` or a stack ``(N, 4, 4)`` of rigid transforms.

    Uses ``R^T``, so it is exact only for orthonormal rotations; poses read from files (written
    with finite precision) are orthonormal to about 1e-7 only: see :func:`pose_inverse`.
    """
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -Rt @ t
    out[..., 3, 3] = 1.0
    return out


def relative_se3(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """``inv(T_a) @ T_b``: pose b expressed in frame a (broadcasts over stacks)."""
    return se3_inverse(T_a) @ T_b


def pose_inverse(T: np.ndarray) -> np.ndarray:
    """General matrix inverse of one ``(4, 4)`` pose or a stack ``(N, 4, 4)``.

    The KITTI odometry devkit (evaluate_odometry.cpp, ``Matrix::inv``) inverts the poses as read,
    whose rotations are orthonormal only to the precision they were written with; the metrics use
    this inverse so that they reproduce the devkit on real pose files.
    """
    return np.linalg.inv(np.asarray(T, dtype=np.float64))


def relative_pose(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """``inv(T_a) @ T_b`` with the general inverse (:func:`pose_inverse`); broadcasts over stacks."""
    return pose_inverse(T_a) @ T_b


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of ``(..., 3, 3)`` rotations from the trace, clipped as the KITTI devkit does."""
    trace = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    return np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0))


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles (rad) to ``[-pi, pi)``."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_of(T: np.ndarray) -> np.ndarray:
    """Yaw (rad) about the camera's y axis: ``atan2(R[0, 2], R[2, 2])``; shape ``(...)``."""
    return np.arctan2(T[..., 0, 2], T[..., 2, 2])


def se2_to_se3(x: np.ndarray, z: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Embed planar poses (x, z, yaw) in SE(3) as rotations about y; returns ``(N, 4, 4)``.

    ``R_y(yaw) = [[cos, 0, sin], [0, 1, 0], [-sin, 0, cos]]`` so that ``yaw_of`` inverts it.
    """
    x, z, yaw = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (x, z, yaw))
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.zeros((x.shape[0], 4, 4))
    T[:, 0, 0] = c
    T[:, 0, 2] = s
    T[:, 1, 1] = 1.0
    T[:, 2, 0] = -s
    T[:, 2, 2] = c
    T[:, 0, 3] = x
    T[:, 2, 3] = z
    T[:, 3, 3] = 1.0
    return T


def planar_params(T: np.ndarray) -> np.ndarray:
    """(x, z, yaw) of each pose in a stack ``(N, 4, 4)``; returns ``(N, 3)``."""
    return np.stack([T[..., 0, 3], T[..., 2, 3], yaw_of(T)], axis=-1)


def planar_project(T: np.ndarray) -> np.ndarray:
    """Project ``(N, 4, 4)`` poses onto the x-z plane (drop height, pitch and roll); ``(N, 4, 4)``."""
    p = planar_params(T)
    return se2_to_se3(p[:, 0], p[:, 1], p[:, 2])


def relative_targets(T_w_cam: np.ndarray) -> np.ndarray:
    """3-DoF targets ``(N-1, 3)`` = (dx, dz, dyaw) from frame t to t+1 in frame t.

    Taken from the planar projection of the poses, so integrating them with
    :func:`integrate_targets` reproduces the planar trajectory exactly.
    """
    P = planar_project(T_w_cam)
    rel = relative_se3(P[:-1], P[1:])
    return planar_params(rel)


def integrate_targets(targets: np.ndarray, T_w_start: np.ndarray | None = None) -> np.ndarray:
    """Chain 3-DoF relative poses ``(N-1, 3)`` into a planar trajectory ``(N, 4, 4)``.

    The first pose is ``T_w_start`` (identity by default), as in KITTI's poses files.
    """
    targets = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
    steps = se2_to_se3(targets[:, 0], targets[:, 1], targets[:, 2])
    out = np.empty((targets.shape[0] + 1, 4, 4))
    out[0] = np.eye(4) if T_w_start is None else T_w_start
    for i, step in enumerate(steps):
        out[i + 1] = out[i] @ step
    return out


def poses_from_kitti_rows(rows: np.ndarray) -> np.ndarray:
    """``(N, 12)`` KITTI rows (3x4 row-major) to ``(N, 4, 4)``."""
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, 12)
    T = np.zeros((rows.shape[0], 4, 4))
    T[:, :3, :] = rows.reshape(-1, 3, 4)
    T[:, 3, 3] = 1.0
    return T


def poses_to_kitti_rows(T: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` poses to ``(N, 12)`` KITTI rows."""
    return np.asarray(T)[:, :3, :].reshape(-1, 12)
