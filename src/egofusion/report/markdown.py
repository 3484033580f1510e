"""``report.md``: the tables and verdicts of a report rendered as Markdown.

Only formatting lives here; the numbers come from :mod:`egofusion.report.tables`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from egofusion.constants import BASELINES, METRIC_KEYS, METRIC_UNITS
from egofusion.report.grouping import group_label, sort_key
from egofusion.report.plots import LOSS_NOTE
from egofusion.report.runs import Run
from egofusion.report.stats import ALPHA, CONFIDENCE, Comparison, format_p, ranking_status
from egofusion.report.tables import (
    METRIC_LABELS,
    PRIMARY_METRICS,
    STAT_METRICS,
    robustness_summary,
    sequence_table,
)

__all__ = ["pm", "md_table", "render_report"]


def _header(key: str) -> str:
    """Column header with the unit: ``t_rel (%)``, ``val/score``."""
    unit = METRIC_UNITS.get(key)
    name = "val/score" if key == "val_score" else key
    return f"{name} ({unit})" if unit else name


def pm(mean: float, std: float, fmt: str = ".4g") -> str:
    """``mean ± std``; the mean alone where std is NaN (one seed), ``n/a`` without a mean."""
    if not math.isfinite(mean):
        return "n/a"
    text = format(mean, fmt)
    return f"{text} ± {format(std, fmt)}" if math.isfinite(std) else text


def _interval(low: float, high: float, fmt: str = ".4g") -> str:
    if not (math.isfinite(low) and math.isfinite(high)):
        return "n/a"
    return f"[{format(low, fmt)}, {format(high, fmt)}]"


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]], n_left: int = 1) -> str:
    """A GitHub Markdown table; the first ``n_left`` columns left-aligned, the rest right."""

    def cell(x: Any) -> str:
        return str(x).replace("|", "\\|")

    lines = [
        "| " + " | ".join(cell(h) for h in header) + " |",
        "|" + "|".join([":---"] * n_left + ["---:"] * (len(header) - n_left)) + "|",
    ]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _summary_markdown(summary: pd.DataFrame, keys: Sequence[str]) -> str:
    left = list(keys or ["group"])
    header = [
        *left,
        "model",
        "n",
        *(_header(k) for k in STAT_METRICS),
        *(f"{b} RPE (m)" for b in BASELINES),
        "val loss best",
        "train loss final",
    ]
    rows = []
    for _, r in summary.iterrows():
        rows.append(
            [
                *(r[k] for k in left),
                r["model"],
                r["n"],
                *(pm(r[f"{k}_mean"], r[f"{k}_std"]) for k in STAT_METRICS),
                *(pm(r[f"{b}_rpe_trans_mean"], r[f"{b}_rpe_trans_std"]) for b in BASELINES),
                *(pm(r[f"{p}_mean"], r[f"{p}_std"]) for p in ("val_loss_best", "train_loss_final")),
            ]
        )
    return md_table(header, rows, n_left=len(left) + 1)


def _interval_markdown(summary: pd.DataFrame, keys: Sequence[str]) -> str:
    left = list(keys or ["group"])
    header = [*left, "n", *(_header(k) for k in STAT_METRICS)]
    rows = [
        [
            *(r[k] for k in left),
            r["n"],
            *(_interval(r[f"{k}_ci_low"], r[f"{k}_ci_high"]) for k in STAT_METRICS),
        ]
        for _, r in summary.iterrows()
    ]
    return md_table(header, rows, n_left=len(left))


def _significance_markdown(
    tests: Mapping[str, Sequence[Comparison]], detectable: Mapping[str, float] | None = None
) -> list[str]:
    lines: list[str] = []
    for key in STAT_METRICS:
        lines += [f"- {c.verdict}" for c in tests.get(key, [])]
    rows = [
        [
            METRIC_LABELS[c.metric] + ("" if c.primary else " (exploratory)"),
            c.best,
            c.other,
            f"{c.n_best}, {c.n_other}",
            f"{c.mean_best:.4g}",
            f"{c.mean_other:.4g}",
            f"{c.diff:+.3g} {_interval(c.diff_low, c.diff_high, '+.3g')}",
            format_p(c.p),
            format_p(c.p_adjusted),
            ("yes" if c.significant else "no") if c.primary else "-",
        ]
        for key in STAT_METRICS
        for c in tests.get(key, [])
    ]
    if rows:
        level = f"{100 * CONFIDENCE:g} %"
        header = ["metric", "best", "against", "n", "mean best", "mean other"]
        header += [f"difference [{level}]", "p", "p (Holm)", f"p < {ALPHA:g}"]
        lines += ["", md_table(header, rows, n_left=3)]
    if detectable:
        cells = [f"{METRIC_LABELS[k]} {v:.3g}" for k, v in detectable.items() if math.isfinite(v)]
        if cells:
            lines += [
                "Smallest difference these seeds can detect (two-sided, alpha = "
                f"{ALPHA:g}, 80 % power, spread pooled over the configurations): "
                + "; ".join(cells)
                + ". A smaller true difference would most likely read as not established.",
                "",
            ]
    return lines


def _sequence_markdown(table: pd.DataFrame) -> str:
    rows = [
        [method, seq, *(pm(r[f"{k}_mean"], r[f"{k}_std"]) for k in METRIC_KEYS)]
        for (method, seq), r in table.iterrows()
    ]
    return md_table(["method", "sequence", *(_header(k) for k in METRIC_KEYS)], rows, n_left=2)


def _robustness_markdown(table: pd.DataFrame) -> str:
    cols = [c[: -len(" mean")] for c in table.columns if c.endswith(" mean")]
    rows = [
        [deg, seq, int(r["n"]), *(pm(r[f"{c} mean"], r[f"{c} std"]) for c in cols)]
        for (deg, seq), r in table.iterrows()
    ]
    return md_table(["degradation", "sequence", "n", *cols], rows, n_left=2)


def _robustness_verdicts_markdown(groups: Mapping[tuple, Sequence[Run]], keys) -> list[str]:
    """Which configuration's test RPE moves least under each degradation, and each one against
    the dissertation's tolerance (report/robustness.py)."""
    from egofusion.report.robustness import robustness_tests, tolerance_table

    done = {v: [r for r in rs if r.complete] for v, rs in groups.items()}

    def label(values: tuple) -> str:
        return group_label(keys, values)

    lines: list[str] = []
    tests = robustness_tests(done, label)
    if tests:
        level = f"{100 * CONFIDENCE:g} %"
        rows = [
            [c.metric, c.best, c.other, f"{c.n_best}, {c.n_other}", f"{c.mean_best:+.4g}",
             f"{c.mean_other:+.4g}", f"{c.diff:+.3g} {_interval(c.diff_low, c.diff_high, '+.3g')}",
             format_p(c.p), format_p(c.p_adjusted), "yes" if c.significant else "no"]
            for comparisons in tests.values()
            for c in comparisons
        ]  # fmt: skip
        n = sum(math.isfinite(c.p) for cs in tests.values() for c in cs)
        lines += [
            "## Robustness verdicts",
            "",
            "The change of test RPE (mean over the test sequences) from the clean pass, per "
            "degradation: Welch's t-test over seeds of the least-affected configuration against "
            f"each other one, Holm-adjusted over all {n} tests of this section.",
            "",
            *[f"- {c.verdict}" for cs in tests.values() for c in cs if c.significant],
            "",
            md_table(
                ["degradation, change", "least affected", "against", "n", "mean", "mean other",
                 f"difference [{level}]", "p", "p (Holm)", f"p < {ALPHA:g}"],
                rows, n_left=3,
            ),
        ]  # fmt: skip
    tol = tolerance_table(done, label)
    if tol:
        rows = [
            [t.group, t.degradation, t.column, t.n, f"{t.mean:+.4g}",
             _interval(t.ci_low, t.ci_high, "+.3g"), f"±{t.tolerance:g}", t.within]
            for t in tol
        ]  # fmt: skip
        lines += [
            "## Against the dissertation's tolerance",
            "",
            "Table 4.3 of the dissertation reports its model within 0.01 m and 0.03 deg of "
            "clean RPE under every degradation. *yes*: the whole 95 % interval of the mean "
            "change lies within; *no*: the mean lies outside; else not established.",
            "",
            md_table(["configuration", "degradation", "change", "n", "mean", "95 % interval",
                      "tolerance", "within"], rows, n_left=3),
        ]  # fmt: skip
    return lines


def _val_score_sources(runs: Sequence[Run]) -> str:
    done = [r for r in runs if r.complete]
    counts: dict[str, int] = {}
    for r in done:
        source = r.val_score_source or "missing"
        counts[source] = counts.get(source, 0) + 1
    parts = [f"{n} from {s}" for s, n in counts.items() if s != "missing"]
    if counts.get("missing"):
        parts.append(f"{counts['missing']} missing (no summary.json and no val/score events)")
    return "; ".join(parts) if parts else "none"


def _provenance_markdown(runs: Sequence[Run], own: Mapping[str, Any] | None) -> list[str]:
    """Where the runs and this report came from: commits, data, machines, versions, times."""
    from collections import Counter

    lines = ["## Provenance", ""]
    if own:
        commit = (own.get("commit") or "unknown")[:12] + (" (dirty)" if own.get("dirty") else "")
        lines += [
            f"This report: `{own['command']}` at commit {commit}, {own.get('end', '')}; the "
            "full blocks of the report and of every run are in provenance.json beside it.",
            "",
        ]
    blocks = {r.name: r.provenance for r in runs}
    missing = sorted(n for n, b in blocks.items() if b is None)
    have = [b for b in blocks.values() if b is not None]
    if not have:
        return [*lines, "No run recorded its provenance (runs from before it was recorded).", ""]

    def count(values) -> str:
        return ", ".join(f"{v} ({n})" for v, n in Counter(values).most_common())

    def short(b: Mapping[str, Any]) -> str:
        c = (b.get("commit") or "unknown")[:12]
        return c + (" dirty" if b.get("dirty") else "")

    def machine(b: Mapping[str, Any]) -> str:
        m = b.get("machine") or {}
        flags = [f for f, on in (m.get("cpu_flags") or {}).items() if on]
        tag = "AMX" if "amx_bf16" in flags else "AVX-512" if "avx512f" in flags else "AVX2"
        return f"{m.get('cpu_model', '?')}, {m.get('cpu_cores', '?')} cores, {tag}"

    def data(b: Mapping[str, Any]) -> str:
        d = b.get("data_digest") or {}
        return f"{str(d.get('sha256', 'n/a'))[:16]} ({', '.join(d.get('sequences', []))})"

    def version(b: Mapping[str, Any]) -> str:
        v = b.get("versions") or {}
        return f"torch {v.get('torch')}, lightning {v.get('lightning')}, egofusion {v.get('egofusion')}"

    walls = sorted(float(b["wall_s"]) for b in have if b.get("wall_s") is not None)
    rows = [
        ["commits (runs)", count(short(b) for b in have)],
        ["data digests (runs)", count(data(b) for b in have)],
        ["machines (runs)", count(machine(b) for b in have)],
        ["versions (runs)", count(version(b) for b in have)],
        ["config hashes", str(len({b.get("config_hash") for b in have}))],
        ["first start, last end", f"{min(b.get('start', '') for b in have)}, "
         f"{max(b.get('end', '') for b in have)}"],
    ]  # fmt: skip
    if walls:
        mid = walls[len(walls) // 2]
        rows.append(
            ["wall time per run", f"median {mid:.0f} s [{walls[0]:.0f} .. {walls[-1]:.0f}]"]
        )
    lines += [md_table(["", "value"], rows, 2)]
    if len({short(b) for b in have}) > 1 or len({data(b) for b in have}) > 1:
        lines += [
            "**The runs come from more than one commit or data digest**: compare arms only "
            "within one of them.",
            "",
        ]
    if missing:
        lines += [f"Runs without a provenance record: {', '.join(f'`{n}`' for n in missing)}", ""]
    return lines


def render_report(
    root: Path,
    out: Path,
    runs: Sequence[Run],
    keys: Sequence[str],
    explicit: bool,
    groups: Mapping[tuple, Sequence[Run]],
    summary: pd.DataFrame,
    tests: Mapping[str, Sequence[Comparison]],
    figures: Mapping[str, Path],
    own_provenance: Mapping[str, Any] | None = None,
    detectable: Mapping[str, float] | None = None,
) -> str:
    """The whole ``report.md`` (``out`` is the folder it is written to, for relative links).

    The collected folder is named by its last component only: a report names no machine's
    folders (the runs' provenance names commit, command and machine instead).
    """
    n_done = sum(r.complete for r in runs)
    lines = ["# egofusion report", "", f"Runs: the folder `{root.resolve().name}`", ""]
    if keys:
        how = "grouped by (--group-by)" if explicit else "varied parameters"
        values = [
            f"`{k}` ({', '.join(sorted({str(r.value(k)) for r in runs}, key=sort_key))})"
            for k in keys
        ]
        lines += [f"{how.capitalize()}: " + "; ".join(values), ""]
    else:
        lines += ["Varied parameters: none (every run has the same configuration)", ""]
    level = f"{100 * CONFIDENCE:g} %"
    lines += [
        f"**{len(runs)} runs: {n_done} complete, {len(runs) - n_done} incomplete**",
        "",
        "A configuration is the set of overrides without the seed; seeds are repetitions. "
        "Values are mean ± std (sample std) over the complete seeds of a configuration, "
        f"n = number of seeds; intervals are {level} Student-t intervals of the mean. Test "
        "metrics are the mean over the test sequences (3-DoF, KITTI devkit semantics; RPE is a "
        "mean over frame pairs, ATE an RMSE). val/score is the validation score of the "
        f"checkpoint the test stage used ({_val_score_sources(runs)}). Lower is better "
        "everywhere.",
        "",
        "## Summary",
        "",
        _summary_markdown(summary, keys) if not summary.empty else "No complete run yet.\n",
    ]
    if not summary.empty:
        lines += [
            f"## {level} confidence intervals over seeds",
            "",
            _interval_markdown(summary, keys),
        ]
    if len(summary) > 1:
        status = ranking_status(dict(zip(summary["group"], summary["n"], strict=True)))
        lines += [
            "## Significance",
            "",
            f"Welch's t-test over seeds (two-sided, alpha = {ALPHA:g}) of the best "
            "configuration (lowest mean) against each other one. **Primary metrics: "
            f"{' and '.join(METRIC_LABELS[k] for k in PRIMARY_METRICS)}**; their p-values are "
            "Holm-adjusted together over metrics x comparisons, and only they give verdicts. "
            "The other metrics are exploratory (Holm over their own comparisons, no claim). "
            'Each difference is best - other with its Welch interval. "not established" '
            "means the seeds do not show a difference; it does not show that there is none.",
            "",
        ]
        if status:
            lines += [f"**{status}**", ""]
        lines += [*_significance_markdown(tests, detectable), ""]
    incomplete = [r for r in runs if not r.complete]
    if incomplete:
        rows = [
            [f"`{r.name}`", r.problem, r.epochs, "yes" if r.has_last_ckpt else "no"]
            for r in incomplete
        ]
        lines += [
            "## Incomplete runs",
            "",
            "Left out of the metric tables; their loss curves are still plotted.",
            "",
            md_table(["run", "reason", "epochs completed", "checkpoints/last.ckpt"], rows, 2),
        ]
    lines += ["## Per-sequence comparison (Table 4.2), mean ± std over seeds", ""]
    for values, members in groups.items():
        done = [r for r in members if r.complete]
        if done:
            lines += [
                f"### {group_label(keys, values)} (n={len(done)})",
                "",
                _sequence_markdown(sequence_table(done)),
            ]
    robust = [
        (v, robustness_summary([r for r in rs if r.robustness is not None]))
        for v, rs in groups.items()
    ]
    robust = [(v, t) for v, t in robust if t is not None]
    if robust:
        lines += ["## Robustness (Table 4.3), mean ± std over seeds", ""]
        for values, table in robust:
            lines += [f"### {group_label(keys, values)}", "", _robustness_markdown(table)]
        lines += _robustness_verdicts_markdown(groups, keys)
    lines += _provenance_markdown(runs, own_provenance)
    if figures:
        lines += ["## Figures", ""]
        for caption, path in figures.items():
            rel = os.path.relpath(path, out).replace(os.sep, "/")
            lines += [f"- [{caption}]({rel})", "", f"![{caption}]({rel})", ""]
            if "Loss curves" in caption:
                lines += [f"*{LOSS_NOTE}*", ""]
    return "\n".join(lines).rstrip() + "\n"
