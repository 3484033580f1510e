"""docs/STUDIES.md's blocks (one per study folder) and docs/EVALUATION.md's robustness table."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from egofusion.report.docs_tables.formatting import _md_table
from egofusion.report.docs_tables.results import (
    RESULTS,
    ROBUSTNESS,
    ROBUSTNESS_CSV,
    _pm,
    _report_provenance,
    robustness_means,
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
    """EVALUATION.md's table: the robustness study's rows averaged over the test sequences,
    each change from the clean pass as mean ± std over seeds."""
    means = robustness_means(root)
    deltas = ("Δ t_rel (%)", "Δ r_rel (deg/100 m)", "Δ RPE (m)", "Δ RPE (deg)")
    rows = []
    for name, r in means.iterrows():
        if name == "clean":
            label = (
                f"clean (t_rel {_pm(r, 't_rel (%)', '.1f')}, RPE {_pm(r, 'RPE (m)', '.3f')} m, "
                f"{_pm(r, 'RPE (deg)', '.3f')} deg)"
            )
            rows.append([label, "-", *("0" for _ in deltas)])
            continue
        parts = str(name).split("-")
        strength = parts[1] if len(parts) > 1 else "-"
        rows.append([parts[0], strength, *(_pm(r, d, ".3f", "+") for d in deltas)])
    lines = _md_table(["degradation", "strength", *deltas], rows, "lrrrrr")
    n = int(means["n"].max())
    where = _report_provenance(root, ROBUSTNESS) or "no provenance.json"
    lines += [
        "",
        f"*Mean over 09 and 10, mean ± std over {n} seeds, from "
        f"`{ROBUSTNESS_CSV.as_posix()}`; {where}.*",
    ]
    return "\n".join(lines)
