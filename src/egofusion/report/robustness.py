"""Robustness across configurations: which arm's test error moves least under each degradation.

The robustness passes (``degrade=[...]``, :mod:`egofusion.pipeline.robustness`) write each
run's ``robustness.csv``: per degradation and test sequence, the metrics and their change from
the clean pass (``Δ RPE (m)`` ...). Over the seeds of each configuration this module compares
the change on the mean over the test sequences:

- a Welch test of the least-affected configuration against each other one, per degradation, on
  the changes of test RPE (m) and (deg); the p-values are Holm-adjusted together over
  degradations x metrics x comparisons (one family: the robustness verdicts);
- each configuration's mean change with its 95 % interval against the dissertation's tolerance
  (Table 4.3: within 0.01 m and 0.03 deg of clean RPE under every degradation).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from egofusion.report.runs import Run
from egofusion.report.stats import Comparison, adjust_family, compare, describe

__all__ = ["DELTAS", "TOLERANCE", "Tolerance", "robustness_tests", "tolerance_table"]

#: The changes the verdicts compare: ``robustness.csv`` column -> label.
DELTAS: dict[str, str] = {"Δ RPE (m)": "Δ test RPE (m)", "Δ RPE (deg)": "Δ test RPE (deg)"}
#: The dissertation's Table 4.3: its model stays within these of clean RPE under every
#: degradation (the goal of the augmentation study).
TOLERANCE: dict[str, float] = {"Δ RPE (m)": 0.01, "Δ RPE (deg)": 0.03}
_MEAN = "mean"  # the row of robustness.csv averaged over the test sequences


def _deltas(runs: Sequence[Run]) -> dict[str, dict[str, list[float]]]:
    """degradation -> column -> per-run values of the sequence-mean row (clean left out)."""
    out: dict[str, dict[str, list[float]]] = {}
    for run in runs:
        table = run.robustness
        if table is None or "sequence" not in table:
            continue
        rows = table[table["sequence"].astype(str) == _MEAN]
        for _, row in rows.iterrows():
            deg = str(row["degradation"])
            if deg == "clean":
                continue
            for col in DELTAS:
                if col in row:
                    out.setdefault(deg, {}).setdefault(col, []).append(float(row[col]))
    return out


def robustness_tests(
    groups: Mapping[tuple, Sequence[Run]], label: Callable[[tuple], str]
) -> dict[str, list[Comparison]]:
    """``"<degradation> <column>"`` -> Welch comparisons of the configurations' changes, with
    Holm over the whole family; empty with fewer than two configurations with robustness."""
    per_group = {label(values): _deltas(members) for values, members in groups.items()}
    per_group = {g: d for g, d in per_group.items() if d}
    if len(per_group) < 2:
        return {}
    degradations = list(dict.fromkeys(d for deltas in per_group.values() for d in deltas))
    tests: dict[str, list[Comparison]] = {}
    for deg in degradations:
        for col, text in DELTAS.items():
            samples = {g: d.get(deg, {}).get(col, []) for g, d in per_group.items()}
            key = f"{deg} {col}"
            tests[key] = [_relabel(c, key) for c in compare(samples, key, f"{text} under {deg}")]
    return adjust_family(tests, primary=list(tests))


def _relabel(c: Comparison, key: str) -> Comparison:
    from dataclasses import replace

    return replace(c, metric=key)


@dataclass(frozen=True)
class Tolerance:
    """One configuration's mean change under one degradation, against Table 4.3's tolerance."""

    group: str
    degradation: str
    column: str
    n: int
    mean: float
    ci_low: float
    ci_high: float
    tolerance: float

    @property
    def within(self) -> str:
        """``yes`` (the whole interval inside +-tolerance), ``no`` (the mean outside), else
        ``not established``."""
        if not math.isfinite(self.mean):
            return "n/a"
        if abs(self.mean) > self.tolerance:
            return "no"
        if (
            math.isfinite(self.ci_low)
            and max(abs(self.ci_low), abs(self.ci_high)) <= self.tolerance
        ):
            return "yes"
        return "not established"


def tolerance_table(
    groups: Mapping[tuple, Sequence[Run]], label: Callable[[tuple], str]
) -> list[Tolerance]:
    """Every configuration x degradation x column of :data:`TOLERANCE`, in the files' order."""
    rows: list[Tolerance] = []
    for values, members in groups.items():
        for deg, cols in _deltas(members).items():
            for col, tol in TOLERANCE.items():
                d = describe(cols.get(col, []))
                rows.append(
                    Tolerance(label(values), deg, col, d.n, d.mean, d.ci_low, d.ci_high, tol)
                )
    return rows
