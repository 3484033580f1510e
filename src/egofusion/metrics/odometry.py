"""Odometry metrics on KITTI pose trajectories: t_rel / r_rel (KITTI devkit), ATE and RPE.

Pure numpy functions returning plain floats; the evaluation stage, the report and the
``egofusion-metrics`` CLI all call these. Trajectories are ``T_w_cam`` stacks ``(N, 4, 4)``
(camera 0 to world, KITTI convention, see :mod:`egofusion.geometry`); ``gt`` is the ground
truth, ``pred`` the estimate, one pose per frame.

Every metric has two forms: ``dof=6`` uses the full SE(3) poses, exactly as the KITTI odometry
devkit does; ``dof=3`` first projects both trajectories onto the road plane with
:func:`egofusion.geometry.planar_project` (x, z, yaw about y), so height, pitch and roll errors
do not count and path lengths are measured in the x-z plane. The dissertation evaluates the
3 DoF it estimates (REFERENCE.md, ch. 4 intro).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from typing import NamedTuple

import numpy as np

from egofusion.geometry import planar_project, relative_se3, rotation_angle, se3_inverse

__all__ = [
    "METRIC_KEYS",
    "SEGMENT_LENGTHS",
    "Segment",
    "validate_pair",
    "trajectory_distances",
    "last_frame_from_segment_length",
    "segment_errors",
    "t_rel_r_rel",
    "umeyama",
    "ate",
    "rpe_per_pair",
    "rpe",
    "evaluate_trajectory",
    "summarise",
]

# Keys of the dict returned by evaluate_trajectory, in the order of Table 4.2.
METRIC_KEYS = ("t_rel", "r_rel", "ate", "rpe_trans", "rpe_rot")
# KITTI devkit evaluate_odometry.cpp: `float lengths[] = {100,200,300,400,500,600,700,800};`
SEGMENT_LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
_ALIGNS = ("none", "se3", "sim3")


class Segment(NamedTuple):
    """One devkit sub-sequence error, in devkit units (fraction of length and rad per metre)."""

    first_frame: int
    length: float  # m
    t_err: float  # ||translation error|| / length (m/m)
    r_err: float  # rotation angle of the error / length (rad/m)


# ---------------------------------------------------------------------------------------------
# Input checks and the planar form


def validate_pair(
    gt: np.ndarray, pred: np.ndarray, min_poses: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Check two trajectories for shape ``(N, 4, 4)``, equal N and finite values; float64 copies.

    Raises ``ValueError`` saying what is wrong (the two lengths when they differ, the first
    offending frame when a pose is not finite).
    """
    out = []
    for name, T in (("gt", gt), ("pred", pred)):
        T = np.asarray(T, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"{name} must be a stack of poses with shape (N, 4, 4), got {T.shape}")
        finite = np.isfinite(T).all(axis=(1, 2))
        if not finite.all():
            bad = int(np.flatnonzero(~finite)[0])
            raise ValueError(
                f"{name} has non-finite values (NaN or inf) in {int((~finite).sum())} of "
                f"{T.shape[0]} poses, first at frame {bad}"
            )
        if not np.allclose(T[:, 3, :], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
            bad = int(np.flatnonzero(~np.isclose(T[:, 3, :], [0, 0, 0, 1], atol=1e-6).all(1))[0])
            raise ValueError(f"{name} pose {bad} is not homogeneous: last row must be [0, 0, 0, 1]")
        out.append(T)
    gt, pred = out
    if gt.shape[0] != pred.shape[0]:
        raise ValueError(
            f"gt and pred must have one pose per frame: gt has {gt.shape[0]} poses, "
            f"pred has {pred.shape[0]}"
        )
    if gt.shape[0] < min_poses:
        raise ValueError(f"need at least {min_poses} poses per trajectory, got {gt.shape[0]}")
    return gt, pred


def _prepare(gt, pred, dof: int) -> tuple[np.ndarray, np.ndarray]:
    gt, pred = validate_pair(gt, pred)
    if dof == 6:
        return gt, pred
    if dof == 3:
        return planar_project(gt), planar_project(pred)
    raise ValueError(f"dof must be 3 (planar x, z, yaw) or 6 (full SE(3)), got {dof!r}")


# ---------------------------------------------------------------------------------------------
# t_rel / r_rel: KITTI odometry devkit (evaluate_odometry.cpp) semantics


def trajectory_distances(T_w_cam: np.ndarray) -> np.ndarray:
    """Path length (m) from frame 0 to each frame, ``(N,)``; devkit ``trajectoryDistances``.

    ``dist[0] = 0``, ``dist[i] = dist[i-1] + ||t_i - t_{i-1}||`` on the camera positions.
    """
    t = np.asarray(T_w_cam)[:, :3, 3]
    steps = np.linalg.norm(np.diff(t, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def last_frame_from_segment_length(dist: np.ndarray, first_frame: int, length: float) -> int:
    """First frame ``i`` with ``dist[i] > dist[first_frame] + length``, or -1 if none.

    Devkit ``lastFrameFromSegmentLength``. ``dist`` is non-decreasing, so a right-sided binary
    search finds the same frame as the devkit's linear scan.
    """
    i = int(np.searchsorted(dist, dist[first_frame] + length, side="right"))
    return i if i < len(dist) else -1


def _segment_arrays(gt, pred, lengths, step):
    """Vectorised devkit ``calcSequenceErrors``: (first, length, t_err, r_err) arrays.

    Segments are ordered as the devkit emits them: outer loop over first frames (every
    ``step``-th), inner loop over lengths. Float64 throughout (the devkit keeps distances in
    float32, which can move a segment end by a frame on very long sequences).
    """
    dist = trajectory_distances(gt)
    n = len(dist)
    firsts = np.arange(0, n, step)
    lengths = np.asarray(lengths, dtype=np.float64)
    F = np.repeat(firsts, len(lengths))  # (S,)
    L = np.tile(lengths, len(firsts))  # (S,)
    last = np.searchsorted(dist, dist[F] + L, side="right")
    keep = last < n
    F, L, last = F[keep], L[keep], last[keep]
    delta_gt = relative_se3(gt[F], gt[last])  # inv(G_s) G_e
    delta_pred = relative_se3(pred[F], pred[last])  # inv(P_s) P_e
    E = se3_inverse(delta_pred) @ delta_gt  # devkit pose_error
    t_err = np.linalg.norm(E[:, :3, 3], axis=1) / L
    r_err = rotation_angle(E[:, :3, :3]) / L  # devkit rotationError: acos(clip(0.5 (tr - 1)))
    return F, L, t_err, r_err


def segment_errors(
    gt: np.ndarray,
    pred: np.ndarray,
    lengths: Iterable[float] = SEGMENT_LENGTHS,
    step: int = 10,
    dof: int = 6,
) -> list[Segment]:
    """Per-segment errors of all devkit sub-sequences, as :class:`Segment` tuples.

    A segment starts at every ``step``-th frame and, for each length, ends at the first frame
    whose ground-truth path length exceeds start + length (skipped when there is none). Its error
    pose is ``inv(inv(P_s) P_e) (inv(G_s) G_e)``; ``t_err`` is its translation norm and ``r_err``
    its rotation angle (rad), each divided by the length.
    """
    if step < 1:
        raise ValueError(f"step must be a positive number of frames, got {step}")
    gt, pred = _prepare(gt, pred, dof)
    F, L, t_err, r_err = _segment_arrays(gt, pred, tuple(lengths), step)
    return [
        Segment(int(f), float(length), float(t), float(r))
        for f, length, t, r in zip(F, L, t_err, r_err, strict=True)
    ]


def t_rel_r_rel(
    gt: np.ndarray,
    pred: np.ndarray,
    lengths: Iterable[float] = SEGMENT_LENGTHS,
    step: int = 10,
    dof: int = 6,
) -> tuple[float, float]:
    """KITTI relative errors: ``t_rel`` (%) and ``r_rel`` (deg per 100 m).

    Mean over all segments of :func:`segment_errors`, pooled across lengths as the devkit does
    for its overall figures; ``t_rel = 100 * mean(t_err)``, ``r_rel = mean(r_err) * 180/pi * 100``.
    A trajectory too short for any segment gives ``(nan, nan)`` and a warning.
    """
    if step < 1:
        raise ValueError(f"step must be a positive number of frames, got {step}")
    gt, pred = _prepare(gt, pred, dof)
    lengths = tuple(lengths)
    _, _, t_err, r_err = _segment_arrays(gt, pred, lengths, step)
    if t_err.size == 0:
        warnings.warn(
            f"trajectory too short for t_rel/r_rel: ground-truth path length "
            f"{trajectory_distances(gt)[-1]:.1f} m, shortest segment {min(lengths):g} m; "
            "returning NaN",
            RuntimeWarning,
            stacklevel=2,
        )
        return math.nan, math.nan
    return float(100.0 * t_err.mean()), float(np.degrees(r_err.mean()) * 100.0)


# ---------------------------------------------------------------------------------------------
# ATE


def umeyama(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``(R, t, s)`` with ``dst ~ s R src + t`` for point sets ``(N, 3)``.

    Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", TPAMI 1991 (eq. 40-42); the sign matrix S guards against reflections.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    n = src.shape[0]
    sigma = xd.T @ xs / n  # (3, 3) cross-covariance
    U, d, Vt = np.linalg.svd(sigma)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    if with_scale:
        var_s = (xs**2).sum() / n
        if var_s <= 0:
            raise ValueError("sim3 alignment needs a trajectory that moves (all positions equal)")
        s = float(np.trace(np.diag(d) @ S) / var_s)
    else:
        s = 1.0
    t = mu_d - s * R @ mu_s
    return R, t, s


def ate(gt: np.ndarray, pred: np.ndarray, align: str = "none", dof: int = 6) -> float:
    """Absolute trajectory error (m): RMSE of the position differences.

    Both trajectories are first expressed relative to their first pose (``P_i' = inv(P_0) P_i``).
    ``align="se3"`` or ``"sim3"`` then fits the predicted positions to the ground truth with
    Umeyama's method (rigid, or rigid plus scale) before the RMSE.
    """
    if align not in _ALIGNS:
        raise ValueError(f"align must be one of {_ALIGNS}, got {align!r}")
    gt, pred = _prepare(gt, pred, dof)
    g = relative_se3(gt[:1], gt)[:, :3, 3]
    p = relative_se3(pred[:1], pred)[:, :3, 3]
    if align != "none":
        R, t, s = umeyama(p, g, with_scale=align == "sim3")
        p = s * p @ R.T + t
    return float(np.sqrt(np.mean(np.sum((p - g) ** 2, axis=1))))


# ---------------------------------------------------------------------------------------------
# RPE


def _rotation_angle_accurate(R: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of ``(..., 3, 3)`` from atan2(|axis part|, cos part).

    Used for RPE instead of the devkit's acos of the trace: frame-to-frame errors are often
    below 1e-3 rad, where acos loses about half the digits; this form is accurate at all angles.
    """
    w = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin = 0.5 * np.linalg.norm(w, axis=-1)
    cos = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return np.arctan2(sin, cos)


def rpe_per_pair(gt: np.ndarray, pred: np.ndarray, dof: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose error of each consecutive pair: translation (m) and rotation (deg), ``(N-1,)``.

    ``E_i = inv(inv(P_i) P_{i+1}) (inv(G_i) G_{i+1})``; element i belongs to the step i -> i+1.
    """
    gt, pred = _prepare(gt, pred, dof)
    E = se3_inverse(relative_se3(pred[:-1], pred[1:])) @ relative_se3(gt[:-1], gt[1:])
    trans = np.linalg.norm(E[:, :3, 3], axis=1)
    rot = np.degrees(_rotation_angle_accurate(E[:, :3, :3]))
    return trans, rot


def rpe(gt: np.ndarray, pred: np.ndarray, dof: int = 6) -> tuple[float, float]:
    """Mean relative pose error over consecutive pairs: (translation m, rotation deg)."""
    trans, rot = rpe_per_pair(gt, pred, dof=dof)
    return float(trans.mean()), float(rot.mean())


# ---------------------------------------------------------------------------------------------
# All metrics of one sequence, and the mean over sequences


def evaluate_trajectory(
    gt: np.ndarray, pred: np.ndarray, dof: int = 6, align: str = "none"
) -> dict[str, float]:
    """All metrics of one sequence: ``{"t_rel", "r_rel", "ate", "rpe_trans", "rpe_rot"}``.

    Units: % , deg/100 m, m, m, deg. ``align`` applies to ATE only: t_rel/r_rel and RPE compare
    relative motions (invariant to a rigid alignment), and keep the devkit's unscaled semantics.
    """
    if align not in _ALIGNS:
        raise ValueError(f"align must be one of {_ALIGNS}, got {align!r}")
    gt, pred = _prepare(gt, pred, dof)
    # Already projected when dof=3: the calls below use the poses as given.
    t_rel, r_rel = t_rel_r_rel(gt, pred)
    rpe_t, rpe_r = rpe(gt, pred)
    return {
        "t_rel": t_rel,
        "r_rel": r_rel,
        "ate": ate(gt, pred, align=align),
        "rpe_trans": rpe_t,
        "rpe_rot": rpe_r,
    }


def _nanmean(values: list[float]) -> float:
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(sum(finite) / len(finite)) if finite else math.nan


def summarise(per_seq: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Copy of ``{seq: {metric: value}}`` with ``"mean"`` added: NaN-aware mean per metric.

    A metric that is NaN (or missing) in every sequence has a NaN mean. An existing ``"mean"``
    entry is recomputed, not averaged in.
    """
    seqs = {k: dict(v) for k, v in per_seq.items() if k != "mean"}
    keys: list[str] = []
    for metrics in seqs.values():
        keys += [k for k in metrics if k not in keys]
    out: dict[str, dict[str, float]] = dict(seqs)
    out["mean"] = {k: _nanmean([m.get(k, math.nan) for m in seqs.values()]) for k in keys}
    return out
