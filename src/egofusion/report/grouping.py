"""Grouping runs into configurations: the second stage of ``egofusion-report``.

A configuration is the set of overrides without the seed: runs that differ only in ``seed``
(and in keys Hydra keeps out of the job folder name, such as ``ckpt_path`` or ``data.root``)
are repetitions of one configuration, and the statistics pool them.
"""

from __future__ import annotations

from collections.abc import Sequence

from egofusion.report.runs import SEED_KEY, Run

__all__ = ["sort_key", "varied_keys", "group_runs", "group_label", "short_label"]


def sort_key(value: str | None) -> tuple:
    """Numbers numerically, then text, then missing values."""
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
    """Runs with the same values of ``keys``, groups sorted by value (numbers numerically);
    within a group, by seed."""
    groups: dict[tuple, list[Run]] = {}
    for run in runs:
        groups.setdefault(tuple(run.value(k) for k in keys), []).append(run)
    for members in groups.values():
        members.sort(key=lambda r: (sort_key(r.seed), r.name))
    return dict(sorted(groups.items(), key=lambda kv: tuple(sort_key(v) for v in kv[0])))


def group_label(keys: Sequence[str], values: Sequence[str | None]) -> str:
    """``optimizer=adamw,optimizer.lr=0.1``; ``all runs`` where nothing varies."""
    if not keys:
        return "all runs"
    return ",".join(f"{k}={'' if v is None else v}" for k, v in zip(keys, values, strict=True))


def short_label(keys: Sequence[str], values: Sequence[str | None]) -> str:
    """The name a verdict line uses: the value alone for one parameter (``adamw``), else the
    full :func:`group_label`."""
    if len(keys) == 1:
        return "" if values[0] is None else str(values[0])
    return group_label(keys, values)
