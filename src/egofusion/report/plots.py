"""The report's figures (``report_plots/``): loss curves per configuration and the compared
metrics with their confidence intervals.

Built with matplotlib's object API on the Agg canvas (no pyplot, nothing global, no display);
PNGs are written atomically, so a killed report never leaves a half-written figure.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from egofusion.atomic import atomic_write
from egofusion.constants import BASELINES, METRIC_UNITS
from egofusion.report.runs import Run
from egofusion.report.stats import mean_std
from egofusion.report.tables import METRIC_LABELS

__all__ = ["LOSS_NOTE", "plot_loss_curves", "plot_test_metrics"]

PathLike = str | os.PathLike

# Why a validation curve can sit below the training curve (training/module.py): the training
# loss is averaged over the epoch in train mode, with dropout active and augmentation
# (ColorJitter on RGB) applied, while the weights are still moving; validation runs once, at the
# epoch's end, in eval mode (no dropout) on un-augmented frames.
LOSS_NOTE = (
    "Validation can sit below training: the training loss is measured in train mode "
    "(dropout active, augmented frames) and averaged over the epoch while the weights change; "
    "validation runs at the epoch's end in eval mode on un-augmented frames."
)


def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)  # Agg canvas, no pyplot: nothing global to close, no display needed
    return fig


def _save_figure(fig: Figure, path: Path, dpi: int = 120) -> Path:
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))


def _epoch_mean(curves: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Mean per epoch over the curves that have that epoch (an incomplete run is shorter)."""
    epochs = np.unique(np.concatenate([e for e, _ in curves]))
    stack = np.full((len(curves), len(epochs)), np.nan)
    for i, (e, v) in enumerate(curves):
        stack[i, np.searchsorted(epochs, e)] = v
    return epochs, np.nanmean(stack, axis=0)  # every column has at least one value


def plot_loss_curves(
    groups: Mapping[str, Sequence[Run]], path: PathLike, title: str = "Loss per epoch"
) -> Path | None:
    """Fig. 4.1 style: one colour per configuration, seeds thin, their mean thick; train solid,
    val dashed; :data:`LOSS_NOTE` under the axes. Returns the PNG path, or None where no run has
    loss events."""
    if not any(len(r.train_loss) or len(r.val_loss) for rs in groups.values() for r in rs):
        return None
    fig = _new_figure((7.5, 5.0))
    ax = fig.add_subplot()
    for i, (label, runs) in enumerate(groups.items()):
        colour = f"C{i % 10}"
        for stage, style in (("train", "-"), ("val", "--")):
            curves = [
                (getattr(r, f"{stage}_epoch"), getattr(r, f"{stage}_loss"))
                for r in runs
                if len(getattr(r, f"{stage}_loss"))
            ]
            if not curves:
                continue
            for e, v in curves:
                ax.plot(e, v, style, color=colour, lw=0.8, alpha=0.45, marker=".", ms=3)
            mean_epochs, mean = _epoch_mean(curves)
            ax.plot(
                mean_epochs,
                mean,
                style,
                color=colour,
                lw=2.2,
                label=f"{label} {stage} (n={len(curves)})",
            )
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (eq. 3.1)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.text(0.5, 0.0, LOSS_NOTE, ha="center", va="bottom", fontsize="x-small", wrap=True)
    fig.get_layout_engine().set(rect=(0.0, 0.06, 1.0, 0.94))  # room for the note
    return _save_figure(fig, Path(path))


def plot_test_metrics(
    summary: pd.DataFrame, path: PathLike, keys: Sequence[str] = ("val_score", "rpe_trans", "t_rel")
) -> Path | None:
    """Bars of ``keys`` per configuration (mean over seeds) with 95 % confidence intervals as
    error bars (none for one seed); the baselines' test ``rpe_trans`` as horizontal reference
    lines. None where there is no row."""
    keys = [k for k in keys if summary[f"{k}_mean"].notna().any()]  # e.g. no val/score logged
    if summary.empty or not keys:
        return None
    fig = _new_figure((max(7.0, 1.5 * len(summary) * len(keys) / 2 + 3.0), 4.2))
    labels = list(summary["group"])
    x = np.arange(len(labels))
    for j, key in enumerate(keys):
        ax = fig.add_subplot(1, len(keys), j + 1)
        mean = summary[f"{key}_mean"].to_numpy(dtype=float)
        low = summary[f"{key}_ci_low"].to_numpy(dtype=float)
        high = summary[f"{key}_ci_high"].to_numpy(dtype=float)
        yerr = np.nan_to_num(np.vstack([mean - low, high - mean]), nan=0.0)
        ax.bar(x, np.nan_to_num(mean, nan=0.0), yerr=yerr, capsize=4, color="C0")
        if key == "rpe_trans":
            for k, base in enumerate(BASELINES):
                ref = mean_std(summary[f"{base}_rpe_trans_mean"].to_numpy(dtype=float))[0]
                if math.isfinite(ref):
                    ax.axhline(ref, ls=":", color=f"C{k + 1}", label=f"{base} (mean of groups)")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize="small")
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize="small")
        unit = METRIC_UNITS.get(key, "m + deg" if key == "val_score" else "")
        ax.set_ylabel(f"{METRIC_LABELS.get(key, key)} ({unit})" if unit else key)
        ax.set_title(METRIC_LABELS.get(key, key))
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(
        "Mean over seeds (test metrics: mean over the test sequences); "
        "error bars: 95 % Student-t interval",
        fontsize="medium",
    )
    return _save_figure(fig, Path(path))
