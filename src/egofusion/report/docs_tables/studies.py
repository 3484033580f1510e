"""docs/STUDIES.md's blocks (one per study folder) and docs/EVALUATION.md's robustness table."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd

from egofusion.report.docs_tables.formatting import _md_table
from egofusion.report.docs_tables.results import (
    RESULTS,
    ROBUSTNESS,
    _report_provenance,
    _robustness_provenance,
    study_summary,
)


def _study_block(folder: str) -> Callable[[Path, Path], str]:
    def block(root: Path, page: Path) -> str:
        source = RESULTS / folder / "report.md"
        if not (root / source).is_file():
            return f"*`{source.as_posix()}` is not published yet.*"
        prov = _report_provenance(root, folder) or "no provenance.json (made before it existed)"
        return (
            study_summary(root, folder)
            + f"\n\n*Summary and verdicts of `{source.as_posix()}`; {prov}.*"
        )

    return block


def robustness_table(root: Path, page: Path) -> str:
    """EVALUATION.md's table: the mean rows of robustness.csv, deltas to the clean pass."""
    source = RESULTS / ROBUSTNESS / "robustness.csv"
    frame = pd.read_csv(root / source, dtype={"sequence": str})
    means = frame[frame["sequence"] == "mean"]
    rows = []
    for _, r in means.iterrows():
        name = str(r["degradation"])
        if name == "clean":
            label = (
                f"clean (t_rel {r['t_rel (%)']:.3f}, RPE {r['RPE (m)']:.3f} m, "
                f"{r['RPE (deg)']:.3f} deg)"
            )
            strength = "-"
        else:
            parts = name.split("-")
            label, strength = parts[0], parts[1] if len(parts) > 1 else "-"
        deltas = ("Δ t_rel (%)", "Δ r_rel (deg/100 m)", "Δ RPE (m)", "Δ RPE (deg)")
        rows.append([label, strength, *(f"{r[d]:+.3f}" for d in deltas)])
    header = ["degradation", "strength", "Δ t_rel (%)", "Δ r_rel (deg/100 m)", "Δ RPE (m)"]
    lines = _md_table([*header, "Δ RPE (deg)"], rows, "lrrrrr")
    prov = root / RESULTS / ROBUSTNESS / "robustness.json"
    where = _robustness_provenance(prov) if prov.is_file() else "no provenance block"
    lines += ["", f"*Mean rows of `{source.as_posix()}`; {where}.*"]
    return "\n".join(lines)
