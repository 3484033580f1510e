"""How the generated blocks write numbers, links and Markdown tables."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import pandas as pd


def _num(value: float) -> str:
    """Three significant digits, no exponent; thousands separated above 1000."""
    if value is None or not math.isfinite(value):
        return "n/a"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    if value == 0:
        return "0"
    digits = max(0, 2 - int(math.floor(math.log10(abs(value)))))
    return f"{value:.{digits}f}"


def _mean_std(row: pd.Series, key: str, fmt: str) -> str:
    mean, std = row[f"{key}_mean"], row.get(f"{key}_std")
    if std is None or not math.isfinite(std) or int(row["n"]) < 2:
        return format(mean, fmt)
    return f"{mean:{fmt}} ± {std:{fmt}}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---:" if a == "r" else "---" for a in align) + "|",
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def _link(page: Path, target: Path, text: str | None = None) -> str:
    rel = os.path.relpath(target, page.parent).replace(os.sep, "/")
    return f"[{text or target.name}]({rel})"
