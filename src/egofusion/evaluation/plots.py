"""Figures of the evaluation stage: trajectories (Fig. 4.4), RPE over time (Fig. 4.5), metric box
plots (Fig. 4.6) and robustness overlays (Fig. 4.9).

Figures are built as ``matplotlib.figure.Figure`` objects with the Agg canvas, never through
pyplot: nothing is registered in pyplot's global figure list, so there is nothing to close,
no display is needed, and the caller owns the returned figure. With ``path`` the PNG is written
atomically (temporary file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from egofusion.geometry import relative_se3, rotation_angle
from egofusion.metrics.odometry import rpe_per_pair

__all__ = ["plot_trajectories", "plot_rpe_over_time", "plot_metric_boxplots", "plot_overlay"]

PathLike = str | os.PathLike


def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: PathLike | None, dpi: int = 150) -> None:
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=".png")
    try:
        with os.fdopen(fd, "wb") as f:
            fig.savefig(f, format="png", dpi=dpi)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _check_poses(name: str, T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"{name}: expected poses with shape (N, 4, 4), got {T.shape}")
    return T


def plot_trajectories(
    gt: np.ndarray,
    preds: Mapping[str, np.ndarray],
    path: PathLike | None = None,
    title: str = "",
    *,
    linestyle: str = "-",
    alpha: float = 1.0,
) -> Figure:
    """Ground truth and predicted trajectories ``(N, 4, 4)`` in the x-z (road) plane (Fig. 4.4).

    x to the right, z (forward) up, equal aspect; a marker at the common start.
    """
    gt = _check_poses("gt", gt)
    fig = _new_figure((6.0, 6.0))
    ax = fig.add_subplot()
    ax.plot(gt[:, 0, 3], gt[:, 2, 3], color="black", lw=2.0, label="ground truth")
    for name, T in preds.items():
        T = _check_poses(name, T)
        ax.plot(T[:, 0, 3], T[:, 2, 3], lw=1.2, ls=linestyle, alpha=alpha, label=name)
    ax.plot(gt[0, 0, 3], gt[0, 2, 3], "ks", ms=7, label="start", zorder=5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    _save(fig, path)
    return fig


def plot_rpe_over_time(
    gt: np.ndarray,
    preds: Mapping[str, np.ndarray],
    path: PathLike | None = None,
    dt: float = 0.1,
    dof: int = 6,
    title: str = "",
) -> Figure:
    """Per-frame RPE of each method with the ground-truth velocities (Fig. 4.5).

    Top: translation RPE (m) and ground-truth linear velocity (m/s, twin axis); bottom:
    rotation RPE (deg) and ground-truth angular velocity (deg/s). Pair i -> i+1 is drawn at
    time ``(i + 1) * dt`` (KITTI records at 10 Hz, ``dt = 0.1`` s).
    """
    gt = _check_poses("gt", gt)
    rel = relative_se3(gt[:-1], gt[1:])
    lin_vel = np.linalg.norm(rel[:, :3, 3], axis=1) / dt
    ang_vel = np.degrees(rotation_angle(rel[:, :3, :3])) / dt
    t = np.arange(1, gt.shape[0]) * dt

    fig = _new_figure((9.0, 6.0))
    ax_t, ax_r = fig.subplots(2, 1, sharex=True)
    for name, T in preds.items():
        trans, rot = rpe_per_pair(gt, _check_poses(name, T), dof=dof)
        ax_t.plot(t, trans, lw=1.0, label=name)
        ax_r.plot(t, rot, lw=1.0, label=name)
    for ax, vel, ylabel, vlabel in (
        (ax_t, lin_vel, "RPE translation (m)", "GT linear velocity (m/s)"),
        (ax_r, ang_vel, "RPE rotation (deg)", "GT angular velocity (deg/s)"),
    ):
        twin = ax.twinx()
        twin.plot(t, vel, color="gray", lw=0.8, ls="--", label=vlabel)
        twin.set_ylabel(vlabel, color="gray")
        # both are non-negative; a zero floor also keeps a constant velocity readable
        twin.set_ylim(bottom=0.0, top=max(float(np.max(vel, initial=0.0)) * 1.1, 1e-6))
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        handles = ax.get_legend_handles_labels()
        extra = twin.get_legend_handles_labels()
        ax.legend(handles[0] + extra[0], handles[1] + extra[1], loc="upper right", fontsize="small")
    ax_r.set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    _save(fig, path)
    return fig


def plot_metric_boxplots(
    metrics: Mapping[str, Mapping[str, Mapping[str, float]]],
    path: PathLike | None = None,
    keys: tuple[str, ...] = ("t_rel", "r_rel"),
) -> Figure:
    """Box plots of ``t_rel`` and ``r_rel`` across sequences, one box per method (Fig. 4.6).

    ``metrics`` is the ``metrics.json`` layout ``{method: {seq: {metric: value}, "mean": ...}}``;
    the ``"mean"`` entry and NaN values are left out.
    """
    labels = {"t_rel": "t_rel (%)", "r_rel": "r_rel (deg/100 m)"}
    methods = list(metrics)
    fig = _new_figure((4.0 * len(keys), 4.5))
    axes = np.atleast_1d(fig.subplots(1, len(keys)))
    for ax, key in zip(axes, keys, strict=True):
        data = []
        for method in methods:
            vals = [
                float(m[key])
                for seq, m in metrics[method].items()
                if seq != "mean" and m.get(key) is not None and math.isfinite(float(m[key]))
            ]
            data.append(vals)
        ax.boxplot(data, showmeans=True)
        ax.set_xticks(range(1, len(methods) + 1), methods)
        for i, vals in enumerate(data, start=1):  # individual sequences on top of the boxes
            ax.plot(
                np.full(len(vals), i), vals, "o", ms=3, alpha=0.6, color="tab:blue", gid="values"
            )
        ax.set_ylabel(labels.get(key, key))
        ax.grid(True, axis="y", alpha=0.3)
        ax.tick_params(axis="x", labelrotation=20)
    _save(fig, path)
    return fig


def plot_overlay(
    gt: np.ndarray, preds: Mapping[str, np.ndarray], path: PathLike | None, title: str = ""
) -> Figure:
    """Robustness overlay (Fig. 4.9): one method's trajectories under each degradation vs GT."""
    return plot_trajectories(gt, preds, path=path, title=title, alpha=0.8)
