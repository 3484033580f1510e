"""Reading run folders: the first stage of ``egofusion-report``.

A run folder is any folder holding ``.hydra/overrides.yaml``, ``config_resolved.yaml`` or
``metrics.json``; folders below a run (the robustness passes' ``blur-1.5/``) belong to it. A
run without ``metrics.json`` is still running or was killed: it is incomplete, left out of the
metric tables, and its loss curves are still drawn.

Per run this reads Hydra's YAML, ``metrics.json`` (docs/CONTRACTS.md), ``summary.json``
(``{"optimized_metric", "value", "best_epoch", "tested_epoch", "tested_checkpoint",
"val": {"rpe_trans", "rpe_rot", "score"}, "provenance"}``, written by
``egofusion.pipeline.summary.write_summary``; ``val`` holds the figures of the tested epoch,
which is the best one unless ``evaluation.test_ckpt=last``), ``provenance.json`` (the same
block, for runs whose summary lacks it; :attr:`Run.provenance`), the TensorBoard events and
``robustness.csv``. Runs from before ``tested_epoch`` or ``provenance`` existed read as None
there. Values missing on disk become empty or NaN, never an exception: a half-finished
multirun must still give a report.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from egofusion.constants import BASELINES, MONITOR, val_score

__all__ = [
    "INCOMPLETE_REASON",
    "PLOTS_DIR",
    "SEED_KEY",
    "NoRunsError",
    "Run",
    "find_run_dirs",
    "merge_steps",
    "read_scalars",
    "load_run",
    "collect_runs",
    "as_float",
]

PathLike = str | os.PathLike
SEED_KEY = "seed"
INCOMPLETE_REASON = "no metrics.json (still running or killed)"
RUN_MARKERS = (
    Path(".hydra") / "overrides.yaml",
    Path("config_resolved.yaml"),
    Path("metrics.json"),
)
# Per-epoch loss tags, preferred first (older runs logged both names).
TRAIN_TAGS = ("train/loss_epoch", "loss_epoch/train")
VAL_TAGS = ("val/loss", "loss_epoch/val")
VAL_RPE_TAGS = ("val/rpe_trans", "val/rpe_rot")
# The tags egofusion's TensorBoard logger writes (conf/logger/tensorboard.yaml) -> the Lightning
# names read here. Those series are logged at step = epochs completed, without an ``epoch`` tag.
RENAMED_TAGS = {
    "loss/train": "train/loss_epoch",
    "loss/val": "val/loss",
    "metrics/val/score": MONITOR,
    "metrics/val/rpe_trans": "val/rpe_trans",
    "metrics/val/rpe_rot": "val/rpe_rot",
}
PLOTS_DIR = "report_plots"  # the report's own output: never a run folder


class NoRunsError(FileNotFoundError):
    """The folder holds no run folder (or does not exist); the message names it."""


def _empty() -> np.ndarray:
    return np.zeros(0)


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
    summary: dict[str, Any] | None = None  # summary.json, None for runs from before it existed
    train_loss: np.ndarray = field(default_factory=_empty)  # (E,) per epoch
    val_loss: np.ndarray = field(default_factory=_empty)  # (E',) per epoch
    train_epoch: np.ndarray = field(default_factory=_empty)  # (E,) 1-based epochs
    val_epoch: np.ndarray = field(default_factory=_empty)  # (E',) 1-based epochs
    val_score_curve: np.ndarray = field(default_factory=_empty)  # (E'',) val/score per epoch
    robustness: pd.DataFrame | None = None  # robustness.csv, if any
    has_last_ckpt: bool = False
    # keys Hydra leaves out of the job folder name (hydra.job.config.override_dirname
    # .exclude_keys: data.root, ckpt_path, resume, ...): not part of a configuration's identity
    dirname_excluded: frozenset[str] = frozenset()

    @property
    def complete(self) -> bool:
        return self.metrics is not None

    @property
    def provenance(self) -> dict[str, Any] | None:
        """The run's provenance block (summary.json, else provenance.json); None before both."""
        block = (self.summary or {}).get("provenance")
        if block is None:
            block, _ = _read_json(self.path / "provenance.json")
        return block if isinstance(block, dict) else None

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

    @property
    def val_score(self) -> float:
        """``val/score`` of the checkpoint the test stage used, NaN where nothing records it.

        From ``summary.json`` (``val.score``, else ``value`` when it optimised ``val/score``);
        runs from before summary.json fall back to the best (lowest) ``val/score`` in the
        TensorBoard events, the same choice the checkpoint monitor makes.
        """
        return self._val_score()[0]

    @property
    def val_score_source(self) -> str | None:
        """Where :attr:`val_score` came from: ``"summary.json"``, ``"events"`` or None."""
        return self._val_score()[1]

    def _val_score(self) -> tuple[float, str | None]:
        if isinstance(self.summary, Mapping):
            score = as_float(_dig(self.summary, "val", "score"))
            if math.isfinite(score):
                return score, "summary.json"
            if self.summary.get("optimized_metric") == MONITOR:
                score = as_float(self.summary.get("value"))
                if math.isfinite(score):
                    return score, "summary.json"
        curve = self.val_score_curve[np.isfinite(self.val_score_curve)]
        if curve.size:
            return float(curve.min()), "events"
        return math.nan, None


def as_float(value: Any) -> float:
    """``float(value)``, NaN for None, text or a bool-free non-number."""
    if isinstance(value, bool):
        return math.nan
    try:
        return math.nan if value is None else float(value)
    except (TypeError, ValueError):
        return math.nan


def _dig(node: Any, *keys: str) -> Any:
    """``node[k1][k2]...``, or None where a level is missing or not a mapping."""
    for key in keys:
        if not isinstance(node, Mapping):
            return None
        node = node.get(key)
    return node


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


def _read_json(path: Path) -> tuple[Any, str | None]:
    """``(data, None)``, or ``(None, why)`` for a missing or unreadable file."""
    if not path.is_file():
        return None, f"no {path.name}"
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f), None
    except (OSError, json.JSONDecodeError) as err:
        return None, f"{path.name} unreadable ({err})"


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
    data, problem = _read_json(path)
    if problem:
        return None, problem
    if not isinstance(data, dict) or not data:
        return None, "metrics.json is empty or not {method: {sequence: metrics}}"
    return data, None


def merge_steps(events: Iterable[tuple[float, int, float]]) -> tuple[np.ndarray, np.ndarray]:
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
    return {tag: merge_steps(ev) for tag, ev in events.items()}


def lightning_names(
    scalars: Mapping[str, tuple[np.ndarray, np.ndarray]],
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``scalars`` under the Lightning names, with the 0-based ``epoch`` series that
    ``_epoch_curve`` reads, for runs of egofusion's TensorBoard logger (``RENAMED_TAGS``)."""
    if "epoch" in scalars or not any(tag in scalars for tag in RENAMED_TAGS):
        return dict(scalars)
    out = {RENAMED_TAGS.get(tag, tag): series for tag, series in scalars.items()}
    steps = sorted({int(s) for tag in RENAMED_TAGS if tag in scalars for s in scalars[tag][0]})
    out["epoch"] = (np.array(steps, dtype=int), np.array(steps, dtype=float) - 1)
    return out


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
        return _empty(), _empty()
    ordinal = np.arange(1, len(steps) + 1, dtype=float)
    if "epoch" not in scalars:
        return ordinal, values
    at_step = dict(zip(*scalars["epoch"], strict=True))
    epochs = np.array([at_step.get(s, math.nan) + 1 for s in steps], dtype=float)
    if not np.all(np.isfinite(epochs)) or np.any(np.diff(epochs) <= 0):
        return ordinal, values  # "epoch" does not line up with this tag: fall back to order
    return epochs, values


def _val_score_curve(scalars: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """``val/score`` per validation epoch: the logged tag, else recomputed from the logged
    ``val/rpe_trans`` and ``val/rpe_rot`` with the fixed weighting of egofusion.constants."""
    if MONITOR in scalars and len(scalars[MONITOR][1]):
        return scalars[MONITOR][1]
    if all(tag in scalars for tag in VAL_RPE_TAGS):
        (s_t, v_t), (s_r, v_r) = (scalars[tag] for tag in VAL_RPE_TAGS)
        rot = dict(zip(s_r.tolist(), v_r.tolist(), strict=True))
        return np.array(
            [
                val_score(t, rot[s])
                for s, t in zip(s_t.tolist(), v_t.tolist(), strict=True)
                if s in rot
            ]
        )
    return _empty()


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
    summary, _ = _read_json(path / "summary.json")
    scalars = lightning_names(read_scalars(path))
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
        summary=summary if isinstance(summary, dict) else None,
        train_epoch=train[0],
        train_loss=train[1],
        val_epoch=val[0],
        val_loss=val[1],
        val_score_curve=_val_score_curve(scalars),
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
