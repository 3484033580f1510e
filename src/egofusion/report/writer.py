"""``write_report``: the report pipeline, from a folder of runs to ``report.md``,
``report.csv`` and ``report_plots/``.

read runs (:mod:`.runs`) -> group into configurations (:mod:`.grouping`) -> tables and tests
(:mod:`.tables`, :mod:`.stats`) -> figures (:mod:`.plots`) -> Markdown (:mod:`.markdown`).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from egofusion.atomic import atomic_write_text
from egofusion.provenance import provenance
from egofusion.report.grouping import group_label, group_runs, varied_keys
from egofusion.report.markdown import render_report
from egofusion.report.plots import plot_loss_curves, plot_test_metrics
from egofusion.report.runs import PLOTS_DIR, Run, collect_runs
from egofusion.report.stats import Comparison
from egofusion.report.tables import (
    detectable_differences,
    robustness_summary,
    significance,
    summary_table,
)

__all__ = ["Report", "write_report"]

PathLike = str | os.PathLike


@dataclass
class Report:
    """What :func:`write_report` wrote and the tables behind it."""

    root: Path
    out_dir: Path
    runs: list[Run]
    keys: list[str]  # the grouping parameters
    summary: pd.DataFrame  # the report.csv table
    tests: dict[str, list[Comparison]]  # metric -> Welch tests, best against each other
    markdown: Path
    csv: Path
    figures: dict[str, Path]

    @property
    def incomplete(self) -> list[Run]:
        return [r for r in self.runs if not r.complete]

    @property
    def verdicts(self) -> list[str]:
        """Every verdict line, metric by metric."""
        return [c.verdict for tests in self.tests.values() for c in tests]


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def _grouping_keys(runs: Sequence[Run], root: Path, group_by: Sequence[str] | None) -> list[str]:
    if not group_by:
        return varied_keys(runs)
    keys = list(dict.fromkeys(group_by))
    unknown = [k for k in keys if all(r.value(k) is None for r in runs)]
    if unknown:
        raise ValueError(
            f"--group-by {' '.join(unknown)}: no run under {root} has this key in its "
            ".hydra/overrides.yaml, Hydra choices or config_resolved.yaml"
        )
    return keys


#: Table 4.3 over seeds, per configuration (written where the runs have robustness passes).
ROBUSTNESS_CSV = "report_robustness.csv"


def robustness_frame(labelled: dict[str, Sequence[Run]]) -> pd.DataFrame | None:
    """``report_robustness.csv``: a row per configuration, degradation and test sequence (and
    their mean): ``group``, ``degradation``, ``sequence``, ``n``, then ``<column> mean`` and
    ``<column> std`` over seeds of each metric of the runs' ``robustness.csv`` and its change
    from the clean pass (``Δ RPE (m) mean`` ...)."""
    frames = []
    for label, members in labelled.items():
        table = robustness_summary([r for r in members if r.robustness is not None])
        if table is not None:
            frames.append(table.reset_index().assign(group=label))
    if not frames:
        return None
    frame = pd.concat(frames, ignore_index=True)
    return frame[["group", *[c for c in frame.columns if c != "group"]]]


def write_report(
    root: PathLike, out_dir: PathLike | None = None, group_by: Sequence[str] | None = None
) -> Report:
    """Collect the runs under ``root`` and write ``report.md``, ``report.csv`` and
    ``report_plots/`` into ``out_dir`` (default ``root``).

    ``group_by`` replaces the automatic varied parameters: any override key, Hydra group or
    dotted key of the resolved config (e.g. ``optimizer``, ``data.batch_size``). Raises
    :class:`~egofusion.report.runs.NoRunsError` where ``root`` has no run, ``ValueError`` for a
    ``group_by`` key that no run has.
    """
    started = time.time()
    root = Path(root)
    runs = collect_runs(root)
    keys = _grouping_keys(runs, root, group_by)
    out = Path(out_dir) if out_dir is not None else root
    out.mkdir(parents=True, exist_ok=True)
    groups = group_runs(runs, keys)
    labelled = {group_label(keys, v): rs for v, rs in groups.items()}
    summary = summary_table(groups, keys)
    tests = significance(groups, keys)

    figures: dict[str, Path] = {}
    plots = out / PLOTS_DIR
    fig = plot_loss_curves(labelled, plots / "loss_curves.png")
    if fig is not None:
        figures["Loss curves per configuration (train solid, val dashed)"] = fig
    if len(keys) > 1:  # one figure per parameter, the others pooled
        for key in keys:
            by_key = {group_label([key], v): rs for v, rs in group_runs(runs, [key]).items()}
            fig = plot_loss_curves(
                by_key, plots / f"loss_curves_{_slug(key)}.png", title=f"Loss per epoch by {key}"
            )
            if fig is not None:
                figures[f"Loss curves by {key}"] = fig
    fig = plot_test_metrics(summary, plots / "test_metrics.png")
    if fig is not None:
        figures["val/score, test RPE and t_rel per configuration (95 % intervals)"] = fig

    csv_path, md_path = out / "report.csv", out / "report.md"
    atomic_write_text(csv_path, summary.to_csv(index=False, lineterminator="\n"))
    robust = robustness_frame(labelled)
    if robust is not None:
        atomic_write_text(out / ROBUSTNESS_CSV, robust.to_csv(index=False, lineterminator="\n"))
    own = provenance(started=started)
    detectable = detectable_differences(groups, keys)
    text = render_report(
        root, out, runs, keys, bool(group_by), groups, summary, tests, figures, own, detectable
    )
    atomic_write_text(md_path, text)
    record = {"report": own, "runs": {r.name: r.provenance for r in runs}}
    atomic_write_text(out / "provenance.json", json.dumps(record, indent=1, default=str) + "\n")
    return Report(root, out, runs, keys, summary, tests, md_path, csv_path, figures)
