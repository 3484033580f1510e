"""`egofusion-report DIR`: tables and figures over a multirun (or a whole ``outputs/`` folder).

The last stage of the flow: after ``train.py -m ...`` (or ``eval.py``) has filled run folders,
this collects every run under ``DIR``, groups them by the parameters that vary across the runs
(seeds are repetitions, never a parameter) and writes, into ``DIR`` or ``--out``:

- ``report.csv``: one row per configuration group, mean and std over seeds (columns in
  :data:`SUMMARY_COLUMNS` after the parameter columns);
- ``report.md``: run counts, the varied parameters, the summary table, the incomplete runs, the
  per-sequence comparison (Table 4.2) and robustness (Table 4.3) tables of every group
  aggregated over seeds, links to the figures;
- ``report_plots/``: loss curves (Fig. 4.1 style: seeds thin, mean thick, train solid, val
  dashed) and bars of test ``rpe_trans`` / ``t_rel`` with std error bars.

A run folder is any folder holding ``.hydra/overrides.yaml``, ``config_resolved.yaml`` or
``metrics.json`` (folders below a run, such as the robustness passes' ``blur-1.5/``, belong to
it). A run without ``metrics.json`` is still running or was killed: it is listed as incomplete,
left out of the metric tables, and its loss curves are still drawn.

Only files are read (Hydra's YAML, the fixed ``metrics.json`` of docs/CONTRACTS.md, TensorBoard
events, ``robustness.csv``); nothing here imports Hydra, Lightning or torch.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from egofusion.atomic import atomic_write_text
from egofusion.evaluation.tables import COLUMNS
from egofusion.metrics.odometry import METRIC_KEYS

__all__ = [
    "BASELINES",
    "SUMMARY_COLUMNS",
    "NoRunsError",
    "Run",
    "Report",
    "find_run_dirs",
    "load_run",
    "read_scalars",
    "collect_runs",
    "varied_keys",
    "group_runs",
    "group_label",
    "summary_table",
    "sequence_table",
    "robustness_summary",
    "plot_loss_curves",
    "plot_test_metrics",
    "write_report",
    "main",
]

PathLike = str | os.PathLike
BASELINES = ("mean_motion", "kiss_icp")  # metrics.json methods that are not the trained model
SEED_KEY = "seed"
INCOMPLETE_REASON = "no metrics.json (still running or killed)"
RUN_MARKERS = (
    Path(".hydra") / "overrides.yaml",
    Path("config_resolved.yaml"),
    Path("metrics.json"),
)
# Per-epoch loss tags, preferred first (module.py logs both names).
TRAIN_TAGS = ("train/loss_epoch", "loss_epoch/train")
VAL_TAGS = ("val/loss", "loss_epoch/val")
PLOTS_DIR = "report_plots"


def _stat_columns(prefix: str) -> list[str]:
    return [f"{prefix}_mean", f"{prefix}_std"]


# report.csv: "group", then one column per grouping parameter, then these.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "model",
    "n_seeds",
    "seeds",
    "n_incomplete",
    "epochs_mean",
    *_stat_columns("val_loss_best"),
    *_stat_columns("val_loss_final"),
    *_stat_columns("train_loss_final"),
    *(c for k in METRIC_KEYS for c in _stat_columns(k)),
    *(c for b in BASELINES for c in _stat_columns(f"{b}_rpe_trans")),
)


class NoRunsError(FileNotFoundError):
    """The folder holds no run folder (or does not exist); the message names it."""


# ---------------------------------------------------------------------------------- reading
@dataclass
class Run:
    """One run folder, read once. Values missing on disk are empty / NaN, never an exception."""

    path: Path
    name: str  # relative to the collected folder, e.g. "optimizer=sgd,seed=1"
    overrides: dict[str, str] = field(default_factory=dict)  # key -> value as typed
    choices: dict[str, str] = field(default_factory=dict)  # Hydra group -> option (hydra.yaml)
    config: dict[str, Any] = field(default_factory=dict)  # config_resolved.yaml
    metrics: dict[str, dict[str, dict[str, float]]] | None = None  # None: incomplete
    problem: str | None = None  # why the run is incomplete
    train_loss: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (E,) per epoch
    val_loss: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (E',) per epoch
    train_epoch: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (E,) 1-based epochs
    val_epoch: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (E',) 1-based epochs
    robustness: pd.DataFrame | None = None  # robustness.csv, if any
    has_last_ckpt: bool = False
    # keys Hydra leaves out of the job folder name (hydra.job.config.override_dirname
    # .exclude_keys: data.root, ckpt_path, resume, ...): not part of a configuration's identity
    dirname_excluded: frozenset[str] = frozenset()

    @property
    def complete(self) -> bool:
        return self.metrics is not None

    @property
    def epochs(self) -> int:
        """Epochs completed: the last epoch with a loss (a resumed run counts the earlier ones)."""
        last = [int(e[-1]) for e in (self.train_epoch, self.val_epoch) if len(e)]
        return max(last, default=0)

    @property
    def model(self) -> str | None:
        """The trained model's method key: the first one that is not a baseline."""
        for method in self.metrics or {}:
            if method not in BASELINES:
                return method
        return None

    def value(self, key: str) -> str | None:
        """The value of ``key`` for this run: the override as typed, else Hydra's group choice,
        else the dotted key in the resolved config; None where none of them has it."""
        if key in self.overrides:
            return self.overrides[key]
        if key in self.choices:
            return str(self.choices[key])
        node: Any = self.config
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                return None
            node = node[part]
        if isinstance(node, list):
            return "[" + ",".join(map(str, node)) + "]"
        return None if isinstance(node, Mapping) else str(node)

    @property
    def seed(self) -> str | None:
        return self.value(SEED_KEY)


def find_run_dirs(root: PathLike) -> list[Path]:
    """Every run folder under ``root`` (``root`` included), sorted; nothing below a run."""
    root = Path(root)
    found: list[Path] = []
    for dirpath, dirnames, _ in os.walk(root):
        here = Path(dirpath)
        if any((here / marker).is_file() for marker in RUN_MARKERS):
            found.append(here)
            dirnames[:] = []  # e.g. <run>/blur-1.5/metrics.json is part of the run
            continue
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d != PLOTS_DIR)
    return sorted(found)


def _read_yaml(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as f:
            return yaml.safe_load(f)
    except (OSError, yaml.YAMLError):
        return None


def _parse_overrides(items: Any) -> dict[str, str]:
    """``["optimizer=sgd", "+foo=1", "seed=2"]`` -> ``{"optimizer": "sgd", "foo": "1", ...}``."""
    out: dict[str, str] = {}
    for item in items if isinstance(items, list) else []:
        key, sep, value = str(item).partition("=")
        key = key.lstrip("+~")
        if key:
            out[key] = value if sep else ""
    return out


def _read_metrics(path: Path) -> tuple[dict | None, str | None]:
    if not path.is_file():
        return None, INCOMPLETE_REASON
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as err:
        return None, f"metrics.json unreadable ({err})"
    if not isinstance(data, dict) or not data:
        return None, "metrics.json is empty or not {method: {sequence: metrics}}"
    return data, None


def _merge_steps(events: Iterable[tuple[float, int, float]]) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, values)`` sorted by step, one value per step: the latest written wins (a run
    resumed in the same folder rewrites the steps after its checkpoint)."""
    by_step: dict[int, tuple[float, float]] = {}
    for wall_time, step, value in events:
        if step not in by_step or wall_time >= by_step[step][0]:
            by_step[step] = (wall_time, value)
    steps = sorted(by_step)
    return np.array(steps, dtype=int), np.array([by_step[s][1] for s in steps], dtype=float)


def read_scalars(run_dir: PathLike) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """All scalar tags of the TensorBoard events under ``run_dir``: tag -> (steps, values)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events: dict[str, list[tuple[float, int, float]]] = {}
    dirs = sorted({p.parent for p in Path(run_dir).rglob("events.out.tfevents.*") if p.is_file()})
    for d in dirs:
        acc = EventAccumulator(str(d), size_guidance={"scalars": 0})
        try:
            acc.Reload()
        except Exception:  # a truncated file of a killed run: keep what other files hold
            continue
        for tag in acc.Tags().get("scalars", []):
            events.setdefault(tag, []).extend(
                (e.wall_time, e.step, e.value) for e in acc.Scalars(tag)
            )
    return {tag: _merge_steps(ev) for tag, ev in events.items()}


def _epoch_curve(
    scalars: Mapping[str, tuple[np.ndarray, np.ndarray]], tags: Sequence[str]
) -> tuple[np.ndarray, np.ndarray]:
    """``(epochs, values)`` of the first of ``tags`` that was logged; epochs are 1-based.

    Lightning logs the scalar ``epoch`` (0-based) at every logging step, which places a run
    resumed into a new folder at its true epochs; without it the i-th value is epoch i.
    """
    for tag in tags:
        if tag in scalars and len(scalars[tag][0]):
            steps, values = scalars[tag]
            break
    else:
        return np.zeros(0), np.zeros(0)
    ordinal = np.arange(1, len(steps) + 1, dtype=float)
    if "epoch" not in scalars:
        return ordinal, values
    at_step = dict(zip(*scalars["epoch"], strict=True))
    epochs = np.array([at_step.get(s, math.nan) + 1 for s in steps], dtype=float)
    if not np.all(np.isfinite(epochs)) or np.any(np.diff(epochs) <= 0):
        return ordinal, values  # "epoch" does not line up with this tag: fall back to order
    return epochs, values


def _read_robustness(path: Path) -> pd.DataFrame | None:
    if not path.is_file():
        return None
    try:
        # "09" must stay a string sequence id, not become the number 9
        df = pd.read_csv(path, dtype={"degradation": str, "sequence": str})
    except (OSError, ValueError, pd.errors.ParserError):
        return None
    if not {"degradation", "sequence"} <= set(df.columns):
        return None
    return df


def _dig(node: Any, *keys: str) -> Any:
    """``node[k1][k2]...``, or None where a level is missing or not a mapping."""
    for key in keys:
        if not isinstance(node, Mapping):
            return None
        node = node.get(key)
    return node


def load_run(run_dir: PathLike, root: PathLike | None = None) -> Run:
    """Read one run folder (see the module docstring for what is read)."""
    path = Path(run_dir)
    root = Path(root) if root is not None else path.parent
    rel = os.path.relpath(path, root)
    name = path.name if rel == "." else rel
    hydra_cfg = _read_yaml(path / ".hydra" / "hydra.yaml")
    choices = _dig(hydra_cfg, "hydra", "runtime", "choices")
    excluded = _dig(hydra_cfg, "hydra", "job", "config", "override_dirname", "exclude_keys")
    config = _read_yaml(path / "config_resolved.yaml")
    if not isinstance(config, dict):
        config = _read_yaml(path / ".hydra" / "config.yaml")
    metrics, problem = _read_metrics(path / "metrics.json")
    scalars = read_scalars(path)
    train, val = _epoch_curve(scalars, TRAIN_TAGS), _epoch_curve(scalars, VAL_TAGS)
    return Run(
        path=path,
        name=name,
        overrides=_parse_overrides(_read_yaml(path / ".hydra" / "overrides.yaml")),
        choices={
            str(k): str(v)
            for k, v in (choices if isinstance(choices, Mapping) else {}).items()
            if v is not None
        },
        config=config if isinstance(config, dict) else {},
        metrics=metrics,
        problem=problem,
        train_epoch=train[0],
        train_loss=train[1],
        val_epoch=val[0],
        val_loss=val[1],
        robustness=_read_robustness(path / "robustness.csv"),
        has_last_ckpt=(path / "checkpoints" / "last.ckpt").is_file(),
        dirname_excluded=frozenset(map(str, excluded if isinstance(excluded, list) else [])),
    )


def collect_runs(root: PathLike) -> list[Run]:
    """Every run under ``root``; raises :class:`NoRunsError` naming ``root`` if there is none."""
    root = Path(root)
    if not root.is_dir():
        raise NoRunsError(f"{root} is not a folder")
    dirs = find_run_dirs(root)
    if not dirs:
        raise NoRunsError(
            f"no runs under {root}: expected folders holding .hydra/overrides.yaml, "
            "config_resolved.yaml or metrics.json (a train.py / eval.py output folder)"
        )
    return [load_run(d, root) for d in dirs]


# ---------------------------------------------------------------------------------- grouping
def _sort_key(value: str | None) -> tuple:
    if value is None:
        return (2, 0.0, "")
    try:
        return (0, float(value), value)
    except ValueError:
        return (1, 0.0, value)


def varied_keys(runs: Sequence[Run]) -> list[str]:
    """Override keys whose values differ across ``runs``, in first-seen order; ``seed`` and the
    keys Hydra excludes from the job folder name (``ckpt_path``, ``data.root``, ...) are not
    parameters.

    A key overridden in only some runs is looked up in the others (Hydra's group choice or the
    resolved config), so ``optimizer=sgd`` next to a default run compares ``sgd`` with ``adamw``.
    """
    ignored = {SEED_KEY}.union(*(r.dirname_excluded for r in runs))
    keys: list[str] = []
    for run in runs:
        keys += [k for k in run.overrides if k not in keys and k not in ignored]
    return [k for k in keys if len({run.value(k) for run in runs}) > 1]


def group_runs(runs: Sequence[Run], keys: Sequence[str]) -> dict[tuple, list[Run]]:
    """Runs with the same values of ``keys``, groups sorted by value (numbers numerically)."""
    groups: dict[tuple, list[Run]] = {}
    for run in runs:
        groups.setdefault(tuple(run.value(k) for k in keys), []).append(run)
    for members in groups.values():
        members.sort(key=lambda r: (_sort_key(r.seed), r.name))
    return dict(sorted(groups.items(), key=lambda kv: tuple(_sort_key(v) for v in kv[0])))


def group_label(keys: Sequence[str], values: Sequence[str | None]) -> str:
    if not keys:
        return "all runs"
    return ",".join(f"{k}={'' if v is None else v}" for k, v in zip(keys, values, strict=True))


# ---------------------------------------------------------------------------------- statistics
def _num(value: Any) -> float:
    try:
        return math.nan if value is None else float(value)
    except (TypeError, ValueError):
        return math.nan


def _mean_std(values: Iterable[float]) -> tuple[float, float]:
    """NaN-aware mean and sample std (ddof=1; NaN for fewer than two finite values)."""
    arr = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if arr.size == 0:
        return math.nan, math.nan
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else math.nan


def _method_mean(per_seq: Mapping[str, Any], key: str) -> float:
    """``per_seq["mean"][key]``, or the NaN-aware mean over the sequences if there is no mean."""
    if isinstance(per_seq.get("mean"), Mapping):
        return _num(per_seq["mean"].get(key))
    values = [_num(m.get(key)) for s, m in per_seq.items() if isinstance(m, Mapping)]
    return _mean_std(values)[0]


def _last(curve: np.ndarray) -> float:
    return float(curve[-1]) if len(curve) else math.nan


def _run_samples(runs: Sequence[Run]) -> dict[str, list[float]]:
    """Per-run values (one per seed) of every ``<prefix>_mean``/``_std`` pair of report.csv."""
    out: dict[str, list[float]] = {
        "val_loss_best": [float(r.val_loss.min()) if len(r.val_loss) else math.nan for r in runs],
        "val_loss_final": [_last(r.val_loss) for r in runs],
        "train_loss_final": [_last(r.train_loss) for r in runs],
    }
    for key in METRIC_KEYS:
        out[key] = [_method_mean((r.metrics or {}).get(r.model) or {}, key) for r in runs]
    for base in BASELINES:
        out[f"{base}_rpe_trans"] = [
            _method_mean((r.metrics or {}).get(base) or {}, "rpe_trans") for r in runs
        ]
    return out


def summary_table(groups: Mapping[tuple, Sequence[Run]], keys: Sequence[str]) -> pd.DataFrame:
    """The ``report.csv`` table: one row per group that has at least one complete run."""
    rows = []
    for values, members in groups.items():
        done = [r for r in members if r.complete]
        if not done:
            continue
        row: dict[str, Any] = {"group": group_label(keys, values)}
        row.update({k: v for k, v in zip(keys, values, strict=True)})
        row["model"] = ",".join(dict.fromkeys(r.model for r in done if r.model)) or None
        row["n_seeds"] = len(done)
        row["seeds"] = ",".join(str(r.seed) for r in done if r.seed is not None)
        row["n_incomplete"] = len(members) - len(done)
        row["epochs_mean"] = _mean_std(float(r.epochs) for r in done)[0]

        for prefix, samples in _run_samples(done).items():
            row[f"{prefix}_mean"], row[f"{prefix}_std"] = _mean_std(samples)
        rows.append(row)
    return pd.DataFrame(rows, columns=["group", *keys, *SUMMARY_COLUMNS])


def sequence_table(runs: Sequence[Run]) -> pd.DataFrame:
    """Table 4.2 over seeds: rows (method, sequence), columns ``<metric>_mean``/``_std``.

    The trained model(s) first, then the baselines; sequences sorted, ``mean`` last.
    """
    samples: dict[tuple[str, str], dict[str, list[float]]] = {}
    for run in runs:
        for method, per_seq in (run.metrics or {}).items():
            if not isinstance(per_seq, Mapping):
                continue
            seqs = {s: m for s, m in per_seq.items() if isinstance(m, Mapping)}
            if "mean" not in seqs:
                seqs["mean"] = {k: _method_mean(per_seq, k) for k in METRIC_KEYS}
            for seq, m in seqs.items():
                cell = samples.setdefault((method, seq), {k: [] for k in METRIC_KEYS})
                for key in METRIC_KEYS:
                    cell[key].append(_num(m.get(key)))
    methods = list(dict.fromkeys(m for m, _ in samples))
    methods = [m for m in methods if m not in BASELINES] + [m for m in BASELINES if m in methods]
    index, records = [], []
    for method in methods:
        seqs = sorted((s for m, s in samples if m == method and s != "mean"), key=_sort_key)
        for seq in [*seqs, "mean"] if (method, "mean") in samples else seqs:
            index.append((method, seq))
            rec = []
            for key in METRIC_KEYS:
                rec += list(_mean_std(samples[(method, seq)][key]))
            records.append(rec)
    columns = [c for k in METRIC_KEYS for c in _stat_columns(k)]
    idx = pd.MultiIndex.from_tuples(index, names=["method", "sequence"])
    return pd.DataFrame(records, index=idx, columns=columns)


def robustness_summary(runs: Sequence[Run]) -> pd.DataFrame | None:
    """Table 4.3 over seeds: rows (degradation, sequence) in the files' order, and for each
    numeric column of ``robustness.csv`` (metrics and their deltas) ``<column> mean``/``std``."""
    frames = [r.robustness.assign(_run=r.name) for r in runs if r.robustness is not None]
    if not frames:
        return None
    df = pd.concat(frames, ignore_index=True)
    value_cols = [
        c
        for c in df.columns
        if c not in ("degradation", "sequence", "_run") and pd.api.types.is_numeric_dtype(df[c])
    ]
    order = list(dict.fromkeys(zip(df["degradation"], df["sequence"], strict=True)))
    out = {}
    for col in value_cols:
        grouped = df.groupby(["degradation", "sequence"], sort=False)[col]
        out[f"{col} mean"] = grouped.mean()
        out[f"{col} std"] = grouped.std(ddof=1)
    table = pd.DataFrame(out).reindex(pd.MultiIndex.from_tuples(order))
    table.index.names = ["degradation", "sequence"]
    table.insert(
        0, "n", df.groupby(["degradation", "sequence"], sort=False).size().reindex(table.index)
    )
    return table


# ---------------------------------------------------------------------------------- figures
def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)  # Agg canvas, no pyplot: nothing global to close, no display needed
    return fig


def _save_figure(fig: Figure, path: Path, dpi: int = 120) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}-", suffix=".tmp")
    os.close(fd)
    try:
        fig.savefig(tmp, format="png", dpi=dpi)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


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
    """Fig. 4.1 style: one colour per group, seeds thin, their mean thick; train solid, val
    dashed. Returns the PNG path, or None where no run has loss events."""
    if not any(len(r.train_loss) or len(r.val_loss) for rs in groups.values() for r in rs):
        return None
    fig = _new_figure((7.5, 4.5))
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
    return _save_figure(fig, Path(path))


def plot_test_metrics(summary: pd.DataFrame, path: PathLike) -> Path | None:
    """Bars of the test ``rpe_trans`` and ``t_rel`` per group with std error bars (over seeds);
    the baselines' ``rpe_trans`` as horizontal reference lines. None where there is no row."""
    if summary.empty:
        return None
    fig = _new_figure((max(6.0, 1.2 * len(summary) + 3.0), 4.0))
    labels = list(summary["group"])
    x = np.arange(len(labels))
    for j, key in enumerate(("rpe_trans", "t_rel")):
        ax = fig.add_subplot(1, 2, j + 1)
        std = summary[f"{key}_std"].to_numpy(dtype=float)  # NaN (one seed): no error bar
        ax.bar(x, summary[f"{key}_mean"].to_numpy(dtype=float), yerr=std, capsize=4, color="C0")
        if key == "rpe_trans":
            for k, base in enumerate(BASELINES):
                ref = _mean_std(summary[f"{base}_rpe_trans_mean"].to_numpy(dtype=float))[0]
                if math.isfinite(ref):
                    ax.axhline(ref, ls=":", color=f"C{k + 1}", label=f"{base} (mean of groups)")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize="small")
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize="small")
        ax.set_ylabel(COLUMNS[key])
        ax.set_title(f"test {key}")
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("Mean over the test sequences, error bars: std over seeds", fontsize="medium")
    return _save_figure(fig, Path(path))


# ---------------------------------------------------------------------------------- markdown
def _pm(mean: float, std: float, fmt: str = ".4g") -> str:
    if not math.isfinite(mean):
        return "n/a"
    text = format(mean, fmt)
    return f"{text} ± {format(std, fmt)}" if math.isfinite(std) else text


def _md_table(header: Sequence[str], rows: Iterable[Sequence[Any]], n_left: int = 1) -> str:
    def cell(x: Any) -> str:
        return str(x).replace("|", "\\|")

    lines = [
        "| " + " | ".join(cell(h) for h in header) + " |",
        "|" + "|".join([":---"] * n_left + ["---:"] * (len(header) - n_left)) + "|",
    ]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _summary_markdown(summary: pd.DataFrame, keys: Sequence[str]) -> str:
    header = [
        *(keys or ["group"]),
        "model",
        "n",
        "val loss best",
        "val loss final",
        "train loss final",
        *(COLUMNS[k] for k in METRIC_KEYS),
        *(f"{b} RPE (m)" for b in BASELINES),
    ]
    rows = []
    for _, r in summary.iterrows():
        rows.append(
            [
                *(r[k] for k in keys or ["group"]),
                r["model"],
                r["n_seeds"],
                *(
                    _pm(r[f"{p}_mean"], r[f"{p}_std"])
                    for p in ("val_loss_best", "val_loss_final", "train_loss_final")
                ),
                *(_pm(r[f"{k}_mean"], r[f"{k}_std"]) for k in METRIC_KEYS),
                *(_pm(r[f"{b}_rpe_trans_mean"], r[f"{b}_rpe_trans_std"]) for b in BASELINES),
            ]
        )
    return _md_table(header, rows, n_left=len(keys or ["group"]) + 1)


def _sequence_markdown(table: pd.DataFrame) -> str:
    rows = [
        [method, seq, *(_pm(r[f"{k}_mean"], r[f"{k}_std"]) for k in METRIC_KEYS)]
        for (method, seq), r in table.iterrows()
    ]
    return _md_table(["method", "sequence", *(COLUMNS[k] for k in METRIC_KEYS)], rows, n_left=2)


def _robustness_markdown(table: pd.DataFrame) -> str:
    cols = [c[: -len(" mean")] for c in table.columns if c.endswith(" mean")]
    rows = [
        [deg, seq, int(r["n"]), *(_pm(r[f"{c} mean"], r[f"{c} std"]) for c in cols)]
        for (deg, seq), r in table.iterrows()
    ]
    return _md_table(["degradation", "sequence", "n", *cols], rows, n_left=2)


# ---------------------------------------------------------------------------------- the report
@dataclass
class Report:
    """What :func:`write_report` wrote and the tables behind it."""

    root: Path
    out_dir: Path
    runs: list[Run]
    keys: list[str]  # the grouping parameters
    summary: pd.DataFrame  # the report.csv table
    markdown: Path
    csv: Path
    figures: dict[str, Path]

    @property
    def incomplete(self) -> list[Run]:
        return [r for r in self.runs if not r.complete]


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def write_report(
    root: PathLike, out_dir: PathLike | None = None, group_by: Sequence[str] | None = None
) -> Report:
    """Collect the runs under ``root`` and write ``report.md``, ``report.csv`` and
    ``report_plots/`` into ``out_dir`` (default ``root``).

    ``group_by`` replaces the automatic varied parameters: any override key, Hydra group or
    dotted key of the resolved config (e.g. ``optimizer``, ``data.batch_size``). Raises
    :class:`NoRunsError` where ``root`` has no run, ``ValueError`` for a ``group_by`` key that
    no run has.
    """
    root = Path(root)
    runs = collect_runs(root)
    if group_by:
        keys = list(dict.fromkeys(group_by))
        unknown = [k for k in keys if all(r.value(k) is None for r in runs)]
        if unknown:
            raise ValueError(
                f"--group-by {' '.join(unknown)}: no run under {root} has this key in its "
                ".hydra/overrides.yaml, Hydra choices or config_resolved.yaml"
            )
    else:
        keys = varied_keys(runs)
    out = Path(out_dir) if out_dir is not None else root
    out.mkdir(parents=True, exist_ok=True)
    groups = group_runs(runs, keys)
    labelled = {group_label(keys, v): rs for v, rs in groups.items()}
    summary = summary_table(groups, keys)

    figures: dict[str, Path] = {}
    plots = out / PLOTS_DIR
    fig = plot_loss_curves(labelled, plots / "loss_curves.png")
    if fig is not None:
        figures["Loss curves per group (train solid, val dashed)"] = fig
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
        figures["Test rpe_trans and t_rel per group (std over seeds)"] = fig

    csv_path, md_path = out / "report.csv", out / "report.md"
    atomic_write_text(csv_path, summary.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(
        md_path, _markdown(root, out, runs, keys, bool(group_by), groups, summary, figures)
    )
    return Report(root, out, runs, keys, summary, md_path, csv_path, figures)


def _markdown(
    root: Path,
    out: Path,
    runs: Sequence[Run],
    keys: Sequence[str],
    explicit: bool,
    groups: Mapping[tuple, Sequence[Run]],
    summary: pd.DataFrame,
    figures: Mapping[str, Path],
) -> str:
    n_done = sum(r.complete for r in runs)
    lines = [
        "# egofusion report",
        "",
        f"Folder: `{root.resolve()}`",
        "",
    ]
    if keys:
        how = "grouped by (--group-by)" if explicit else "varied parameters"
        values = [
            f"`{k}` ({', '.join(sorted({str(r.value(k)) for r in runs}, key=_sort_key))})"
            for k in keys
        ]
        lines += [f"{how.capitalize()}: " + "; ".join(values), ""]
    else:
        lines += ["Varied parameters: none (every run has the same configuration)", ""]
    lines += [
        f"**{len(runs)} runs: {n_done} complete, {len(runs) - n_done} incomplete**",
        "",
        "Seeds are repetitions: values are mean ± std (sample std) over the complete runs of a "
        "group, n = number of seeds; test metrics are the mean over the test sequences "
        "(3-DoF, KITTI devkit semantics).",
        "",
        "## Summary",
        "",
        _summary_markdown(summary, keys) if not summary.empty else "No complete run yet.\n",
    ]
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
            _md_table(
                ["run", "reason", "epochs completed", "checkpoints/last.ckpt"], rows, n_left=2
            ),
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
    if figures:
        lines += ["## Figures", ""]
        for caption, path in figures.items():
            rel = os.path.relpath(path, out).replace(os.sep, "/")
            lines += [f"- [{caption}]({rel})", "", f"![{caption}]({rel})", ""]
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------------------------------------- console
def _print_summary(report: Report) -> None:
    from rich.console import Console
    from rich.table import Table

    n_done = len(report.runs) - len(report.incomplete)
    table = Table(
        title=f"{len(report.runs)} runs: {n_done} complete, {len(report.incomplete)} incomplete"
        f" - {report.root}"
    )
    for name in ("group", "n", "val loss best", "t_rel (%)", "RPE (m)", "mean_motion RPE (m)"):
        if name == "group":
            widest = max((len(str(g)) for g in report.summary["group"]), default=5)
            table.add_column(name, overflow="fold", min_width=min(widest, 40))
        else:
            table.add_column(name, justify="right")
    for _, r in report.summary.iterrows():
        table.add_row(
            str(r["group"]),
            str(r["n_seeds"]),
            _pm(r["val_loss_best_mean"], r["val_loss_best_std"]),
            _pm(r["t_rel_mean"], r["t_rel_std"]),
            _pm(r["rpe_trans_mean"], r["rpe_trans_std"]),
            _pm(r["mean_motion_rpe_trans_mean"], r["mean_motion_rpe_trans_std"]),
        )
    console = Console()
    console.print(table)
    for run in report.incomplete:
        console.print(f"[yellow]incomplete[/yellow] {run.name}: {run.problem}, {run.epochs} epochs")
    console.print(f"wrote {report.markdown} and {report.csv}")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="egofusion-report",
        description="Tables and figures over a multirun or outputs folder (report.md, "
        "report.csv, report_plots/).",
    )
    p.add_argument("folder", type=Path, help="a multirun folder, a run folder or outputs/")
    p.add_argument("--out", type=Path, default=None, help="where to write (default: the folder)")
    p.add_argument(
        "--group-by",
        nargs="+",
        default=None,
        metavar="KEY",
        help="group by these keys instead of the varied overrides (e.g. optimizer data.batch_size)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit code (2: no runs or a bad ``--group-by``)."""
    args = _parser().parse_args(argv)
    try:
        report = write_report(args.folder, args.out, args.group_by)
    except (NoRunsError, ValueError) as err:
        print(f"egofusion-report: error: {err}", file=sys.stderr)
        return 2
    _print_summary(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
