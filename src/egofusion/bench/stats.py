"""Medians and ranges: every ratio of the bench is reported as ``KEY`` (the median over its
repetitions) with ``KEY_min`` and ``KEY_max``, so one noisy figure is seen as noise."""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence

__all__ = ["median", "ratio", "spread", "paired_ratios", "all_pair_ratios"]


def median(xs: Iterable[float]) -> float:
    xs = list(xs)
    return float(statistics.median(xs)) if xs else math.nan


def ratio(a: float, b: float) -> float:
    return float(a / b) if b > 0 else math.nan


def spread(key: str, values: Iterable[float]) -> dict[str, float]:
    """``{key: median, key_min: min, key_max: max}`` over the finite ``values`` (NaN if none)."""
    xs = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not xs:
        return {key: math.nan, f"{key}_min": math.nan, f"{key}_max": math.nan}
    return {key: median(xs), f"{key}_min": min(xs), f"{key}_max": max(xs)}


def paired_ratios(num: Sequence[float], den: Sequence[float]) -> list[float]:
    """``num[r] / den[r]``: both sides measured in the same repetition ``r`` (interleaved)."""
    if len(num) != len(den):
        raise ValueError(f"paired_ratios: {len(num)} numerators but {len(den)} denominators")
    return [ratio(a, b) for a, b in zip(num, den, strict=True)]


def all_pair_ratios(num: Sequence[float], den: Sequence[float]) -> list[float]:
    """Every ``num[i] / den[j]``: for two sides measured in separate loops (not paired), the
    range then spans the worst and best combination of the two sides' repetitions."""
    return [ratio(a, b) for a in num for b in den]
