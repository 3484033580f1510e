"""docs/STUDIES.md's blocks (one per study folder) and docs/EVALUATION.md's robustness table."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from egofusion.report.docs_tables.formatting import _link, _md_table
from egofusion.report.docs_tables.results import (
    RESULTS,
    ROBUSTNESS,
    ROBUSTNESS_CSV,
    STUDIES,
    _cpu_name,
    _pm,
    _report_provenance,
    _short,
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


def provenance_table(root: Path, page: Path) -> str:
    """STUDIES.md's provenance table: for each published folder, from its ``provenance.json``,
    the commits and CPUs of its runs, when they ran, their summed wall time, and the command
    that made the report."""
    import json

    folders = [s.folder for s in STUDIES] + [ROBUSTNESS]
    rows = []
    for folder in folders:
        report = root / RESULTS / folder / "report.md"
        if not report.is_file():
            continue
        link = _link(page, RESULTS / folder / "report.md", folder)
        path = root / RESULTS / folder / "provenance.json"
        if not path.is_file():
            rows.append([link, "not recorded", "not recorded", "-", "-", "not recorded"])
            continue
        record = json.loads(path.read_text(encoding="utf-8"))
        runs = [b for b in (record.get("runs") or {}).values() if isinstance(b, dict)]
        commits = ", ".join(sorted({_short(b) for b in runs})) or "not recorded"
        cpus = ", ".join(sorted({_cpu_name(b.get("machine") or {}) for b in runs}))
        starts = sorted(str(b["start"])[:16].replace("T", " ") for b in runs if b.get("start"))
        ends = sorted(str(b["end"])[:16].replace("T", " ") for b in runs if b.get("end"))
        when = f"{starts[0]} .. {ends[-1]} UTC" if starts and ends else "-"
        hours = sum(float(b.get("wall_s") or 0) for b in runs) / 3600
        command = (record.get("report") or {}).get("command") or "not recorded"
        command = command.split(" --pool")[0]  # the study; the pool and records are this machine's
        rows.append(
            [link, commits, cpus or "-", when, f"{len(runs)}, {hours:.1f} h", f"`{command}`"]
        )
    header = ["folder", "runs at commit", "CPU", "runs from .. to", "runs, summed wall", "report"]
    lines = _md_table(header, rows, "llllrl")
    lines += [
        "",
        "*From each folder's `provenance.json` (the report's block and every run's); "
        '"not recorded": made before the block existed.*',
    ]
    return "\n".join(lines)
