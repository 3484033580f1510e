"""Figures of the evaluation stage: trajectories (Fig. 4.4), RPE over time (Fig. 4.5), box plots
of the per-segment KITTI errors (Fig. 4.6) and robustness overlays (Fig. 4.9).

Figures are built as ``matplotlib.figure.Figure`` objects with the Agg canvas, never through
pyplot: nothing is registered in pyplot's global figure list, so there is nothing to close,
no display is needed, and the caller owns the returned figure. With ``path`` the PNG is written
atomically (temporary file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from egofusion.atomic import atomic_write
from egofusion.constants import METRIC_UNITS
from egofusion.geometry import relative_se3, rotation_angle
from egofusion.metrics.odometry import SEGMENT_LENGTHS, rpe_per_pair, segment_errors

__all__ = [
    "plot_trajectories",
    "plot_rpe_over_time",
    "segment_distributions",
    "plot_segment_boxplots",
    "plot_metric_boxplots",
    "plot_overlay",
]

PathLike = str | os.PathLike


def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: PathLike | None, dpi: int = 150) -> None:
    if path is not None:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))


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

    x to the right, z (forward) up, equal aspect; a marker at the common start. The ground
    truth is drawn dashed and on top of every prediction, so a method that follows it closely
    (KISS-ICP) cannot hide it.
    """
    gt = _check_poses("gt", gt)
    fig = _new_figure((6.0, 6.0))
    ax = fig.add_subplot()
    ax.plot(
        gt[:, 0, 3], gt[:, 2, 3], color="black", lw=1.6, ls=(0, (5, 3)), label="ground truth",
        zorder=4,
    )  # fmt: skip
    for name, T in preds.items():
        T = _check_poses(name, T)
        ax.plot(T[:, 0, 3], T[:, 2, 3], lw=1.8, ls=linestyle, alpha=alpha, label=name, zorder=2)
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
    dof: int = 3,
    title: str = "",
) -> Figure:
    """Per-frame RPE of each method with the ground-truth velocities (Fig. 4.5).

    Top: translation RPE (m) and ground-truth linear velocity (m/s, twin axis); bottom:
    rotation RPE (deg) and ground-truth angular velocity (deg/s). Pair i -> i+1 is drawn at
    time ``(i + 1) * dt`` (KITTI records at 10 Hz, ``dt = 0.1`` s). ``dof=3`` (the default)
    is the planar form of metrics.json, so the curves average to its ``rpe_trans``/``rpe_rot``.
    Without ``title`` the figure is titled after what it shows, with the sequence taken from a
    ``rpe_<NN>.png`` file name.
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
    fig.suptitle(title or _rpe_title(path, dof))
    _save(fig, path)
    return fig


def _rpe_title(path: PathLike | None, dof: int) -> str:
    what = f"Relative pose error per frame pair ({dof}-DoF) and ground-truth velocity"
    match = re.fullmatch(r"rpe_(.+)\.png", Path(path).name) if path is not None else None
    return f"Sequence {match.group(1)}: {what}" if match else what


_SEGMENT_KEYS = ("t_rel", "r_rel")


def segment_distributions(
    gt: Mapping[str, np.ndarray],
    trajectories: Mapping[str, Mapping[str, np.ndarray]],
    dof: int = 3,
    lengths: tuple[float, ...] = SEGMENT_LENGTHS,
    step: int = 10,
) -> dict[str, dict[tuple[str, str], np.ndarray]]:
    """Per-segment KITTI errors of every method on every sequence, in the units of metrics.json.

    ``{"t_rel": {(seq, method): (S,) %}, "r_rel": {(seq, method): (S,) deg/100 m}}`` over the
    devkit's segments (:func:`egofusion.metrics.odometry.segment_errors`, lengths 100..800 m,
    a start every ``step`` frames); the mean of each array is that sequence's ``t_rel`` /
    ``r_rel``. A sequence shorter than 100 m gives empty arrays.
    """
    out: dict[str, dict[tuple[str, str], np.ndarray]] = {k: {} for k in _SEGMENT_KEYS}
    for method, per_seq in trajectories.items():
        for seq, pred in per_seq.items():
            segs = segment_errors(gt[seq], pred, lengths=lengths, step=step, dof=dof)
            out["t_rel"][(seq, method)] = 100.0 * np.array([s.t_err for s in segs], dtype=float)
            out["r_rel"][(seq, method)] = 100.0 * np.degrees(
                np.array([s.r_err for s in segs], dtype=float)
            )
    return out


def plot_segment_boxplots(
    gt: Mapping[str, np.ndarray],
    trajectories: Mapping[str, Mapping[str, np.ndarray]],
    path: PathLike | None = None,
    dof: int = 3,
) -> Figure:
    """Fig. 4.6: box plots of the per-segment t_rel and r_rel, per sequence and method.

    One panel per metric; sequences along x, one box per method (colour) within a sequence. A
    box is the distribution over the devkit's segments (100..800 m, one every 10 frames), its
    triangle the mean, which is the sequence's value in metrics.json. ``gt`` is ``{seq:
    (N, 4, 4)}``, ``trajectories`` ``{method: {seq: (N, 4, 4)}}`` as the runner holds them.
    """
    dists = segment_distributions(gt, trajectories, dof=dof)
    methods = list(trajectories)
    seqs = sorted({seq for per_seq in trajectories.values() for seq in per_seq})
    width = max(6.0, 1.0 + 0.55 * len(seqs) * (len(methods) + 1))
    fig = _new_figure((width, 7.5))
    axes = fig.subplots(len(_SEGMENT_KEYS), 1)
    slot = len(methods) + 1  # one empty slot between sequences
    for ax, key in zip(axes, _SEGMENT_KEYS, strict=True):
        for j, method in enumerate(methods):
            colour = f"C{j % 10}"
            data, pos = [], []
            for i, seq in enumerate(seqs):
                values = dists[key].get((seq, method), np.zeros(0))
                if values.size:
                    data.append(values)
                    pos.append(i * slot + j)
            if not data:
                continue
            parts = ax.boxplot(
                data, positions=pos, widths=0.7, patch_artist=True, showmeans=True,
                flierprops={"marker": ".", "markersize": 3, "markeredgecolor": colour},
                meanprops={"marker": "^", "markerfacecolor": "white", "markeredgecolor": "black"},
                medianprops={"color": "black"}, manage_ticks=False,
            )  # fmt: skip
            for box in parts["boxes"]:
                box.set(facecolor=colour, alpha=0.6, gid=f"segments:{method}")
            ax.plot([], [], "s", color=colour, alpha=0.6, label=method)  # legend entry
        empty = {
            s for s in seqs if not any(dists[key].get((s, m), np.zeros(0)).size for m in methods)
        }
        ax.set_xticks(
            [i * slot + (len(methods) - 1) / 2 for i in range(len(seqs))],
            [f"{s}\n(no 100 m segment)" if s in empty else s for s in seqs],
        )
        ax.set_xlim(-1, len(seqs) * slot - 1)
        ax.set_ylabel(f"{key} ({METRIC_UNITS[key]}) per segment")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("sequence")
    fig.suptitle(
        f"Per-segment KITTI errors ({dof}-DoF)\nsegments of 100..800 m, one every 10 frames; "
        "triangle: the mean, as in metrics.json",
        fontsize="medium",
    )
    _save(fig, path)
    return fig


def plot_metric_boxplots(
    metrics: Mapping[str, Mapping[str, Mapping[str, float]]],
    path: PathLike | None = None,
    keys: tuple[str, ...] = ("t_rel", "r_rel"),
    *,
    gt: Mapping[str, np.ndarray] | None = None,
    trajectories: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    dof: int = 3,
) -> Figure:
    """Fig. 4.6. With ``gt`` and ``trajectories``: :func:`plot_segment_boxplots`, the
    distribution over the devkit's segments per sequence and method.

    Without them only ``metrics`` (the ``metrics.json`` layout ``{method: {seq: {metric:
    value}, "mean": ...}}``) is known: one box per method over its per-sequence values, with the
    values drawn on top; the ``"mean"`` entry and NaN values are left out.
    """
    if gt is not None and trajectories is not None:
        return plot_segment_boxplots(gt, trajectories, path, dof=dof)
    labels = {k: f"{k} ({METRIC_UNITS[k]})" for k in METRIC_UNITS}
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
    fig.suptitle("Per-sequence values across the test sequences", fontsize="medium")
    _save(fig, path)
    return fig


def plot_overlay(
    gt: np.ndarray, preds: Mapping[str, np.ndarray], path: PathLike | None, title: str = ""
) -> Figure:
    """Robustness overlay (Fig. 4.9): one method's trajectories under each degradation vs GT."""
    return plot_trajectories(gt, preds, path=path, title=title, alpha=0.8)
