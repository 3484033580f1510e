"""Result tables of the evaluation stage: method comparison (Table 4.2) and robustness under
degraded inputs (Table 4.3), as pandas DataFrames, Markdown and CSV.

Input is the ``metrics.json`` layout of docs/CONTRACTS.md, ``{method: {"NN": {t_rel, r_rel,
ate, rpe_trans, rpe_rot}, ..., "mean": {...}}}``. Markdown is written here (no ``tabulate``
dependency); files are written atomically (temporary file in the target folder, then
``os.replace``), so a reader never sees half a table.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from egofusion.atomic import atomic_write_text
from egofusion.metrics.odometry import METRIC_KEYS, summarise

__all__ = [
    "COLUMNS",
    "comparison_table",
    "robustness_table",
    "to_markdown",
    "write_comparison_table",
    "write_robustness_table",
]

# metric key -> column header with its unit
COLUMNS = {
    "t_rel": "t_rel (%)",
    "r_rel": "r_rel (deg/100 m)",
    "ate": "ATE (m)",
    "rpe_trans": "RPE (m)",
    "rpe_rot": "RPE (deg)",
}
DELTA = "Δ "  # prefix of the robustness delta columns

PathLike = str | os.PathLike
Metrics = Mapping[str, Mapping[str, float]]  # {seq: {metric: value}}


def _with_mean(per_seq: Metrics) -> dict[str, dict[str, float]]:
    """Sequences sorted, then ``"mean"`` (kept if given, else the NaN-aware mean)."""
    out = summarise(per_seq)
    if "mean" in per_seq:
        out["mean"] = dict(per_seq["mean"])
    seqs = sorted(k for k in out if k != "mean")
    return {k: out[k] for k in [*seqs, "mean"]}


def _rows(level: str, groups: Mapping[str, Metrics]) -> pd.DataFrame:
    records, index = [], []
    for name, per_seq in groups.items():
        for seq, m in _with_mean(per_seq).items():
            index.append((name, seq))
            records.append([_float(m.get(k)) for k in METRIC_KEYS])
    idx = pd.MultiIndex.from_tuples(index, names=[level, "sequence"])
    return pd.DataFrame(records, index=idx, columns=[COLUMNS[k] for k in METRIC_KEYS])


def _float(v) -> float:
    return math.nan if v is None else float(v)


def comparison_table(metrics: Mapping[str, Metrics]) -> pd.DataFrame:
    """One row per (method, sequence), ``"mean"`` last per method; the five metrics as columns.

    Methods keep their given order, sequences are sorted; a missing ``"mean"`` is computed with
    :func:`egofusion.metrics.summarise`; a missing metric is NaN.
    """
    if not metrics:
        raise ValueError("comparison_table: no methods given")
    return _rows("method", metrics)


def robustness_table(results: Mapping[str, Metrics], clean: str = "clean") -> pd.DataFrame:
    """One row per (degradation, sequence), the ``clean`` rows first, with deltas vs clean.

    ``results`` is ``{degradation: {seq: metrics}}``; columns are the five metrics followed by
    ``"Δ <metric>"`` = value - clean value of the same sequence (0 on the clean rows, NaN where
    the clean run lacks that sequence).
    """
    if clean not in results:
        raise ValueError(
            f"robustness_table: no {clean!r} entry to compare against; got {sorted(results)}"
        )
    ordered = {clean: results[clean], **{k: v for k, v in results.items() if k != clean}}
    df = _rows("degradation", ordered)
    base = df.xs(clean, level="degradation")
    for col in list(df.columns):
        ref = base[col].reindex(df.index.get_level_values("sequence")).to_numpy()
        df[DELTA + col] = df[col].to_numpy() - ref
    return df


def _fmt(value: float, fmt: str, signed: bool) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return format(value, ("+" if signed else "") + fmt)


def _cell(text) -> str:
    return str(text).replace("|", "\\|")


def to_markdown(df: pd.DataFrame, best: str | None = "min", floatfmt: str = ".3f") -> str:
    """GitHub Markdown of ``df``, the best value per column within each sequence in bold.

    ``best`` is ``"min"`` (lower is better, all five metrics), ``"max"`` or ``None`` (no marks).
    Rows are compared within the same value of the index level ``"sequence"`` (the whole column
    if there is no such level), only where at least two finite values compete; ties are all
    marked. Delta columns (``"Δ ..."``) are printed signed and never marked.
    """
    if best not in ("min", "max", None):
        raise ValueError(f"best must be 'min', 'max' or None, got {best!r}")
    index_names = [n or "" for n in df.index.names]
    values = df.to_numpy(dtype=float)
    if "sequence" in df.index.names:
        groups = df.index.get_level_values("sequence")
    else:
        groups = pd.Index(["all"] * len(df))

    bold = [[False] * df.shape[1] for _ in range(df.shape[0])]
    if best is not None:
        for j, col in enumerate(df.columns):
            if str(col).startswith(DELTA):
                continue
            for g in pd.unique(groups):
                rows = [i for i in range(len(df)) if groups[i] == g and math.isfinite(values[i, j])]
                if len(rows) < 2:
                    continue
                pick = min if best == "min" else max
                target = pick(values[i, j] for i in rows)
                for i in rows:
                    bold[i][j] = values[i, j] == target

    header = [*index_names, *map(str, df.columns)]
    lines = [
        "| " + " | ".join(_cell(h) for h in header) + " |",
        "|" + "|".join([":---"] * len(index_names) + ["---:"] * df.shape[1]) + "|",
    ]
    for i, key in enumerate(df.index):
        key = key if isinstance(key, tuple) else (key,)
        cells = [_cell(k) for k in key]
        for j, col in enumerate(df.columns):
            text = _fmt(values[i, j], floatfmt, signed=str(col).startswith(DELTA))
            cells.append(f"**{text}**" if bold[i][j] else text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _write(df: pd.DataFrame, out_dir: PathLike, stem: str, best: str | None) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md, csv = out_dir / f"{stem}.md", out_dir / f"{stem}.csv"
    atomic_write_text(md, to_markdown(df, best=best))
    atomic_write_text(csv, df.to_csv(lineterminator="\n"))
    return md, csv


def write_comparison_table(
    metrics: Mapping[str, Metrics], out_dir: PathLike, stem: str = "comparison"
) -> tuple[Path, Path]:
    """Write ``<stem>.md`` (best per column and sequence in bold) and ``<stem>.csv``; their paths."""
    return _write(comparison_table(metrics), out_dir, stem, best="min")


def write_robustness_table(
    results: Mapping[str, Metrics],
    out_dir: PathLike,
    stem: str = "robustness",
    clean: str = "clean",
) -> tuple[Path, Path]:
    """Write ``<stem>.md`` and ``<stem>.csv`` of :func:`robustness_table`; their paths."""
    return _write(robustness_table(results, clean=clean), out_dir, stem, best=None)
