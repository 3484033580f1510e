"""Where the generated figures come from: reading the committed files under ``docs/results/``.

The study reports (``report.md``: its summary table, verdicts and per-sequence tables;
``report.csv``), the robustness study's files, the bench JSONs under ``docs/results/bench/``
and the provenance blocks they carry (:mod:`egofusion.provenance`). :data:`STUDIES` is the
table of study folders the README and docs/STUDIES.md show, in their order.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from egofusion.report.docs_tables.formatting import _link

REPO = Path(__file__).resolve().parents[4]
RESULTS = Path("docs") / "results"
BENCH = RESULTS / "bench"
COMMAND = "python -m egofusion.report.docs_tables --write"


@dataclass(frozen=True)
class Study:
    """A published study folder under docs/results and how the README names it."""

    folder: str
    label: str


# (folder -> label), in the README's order. A folder that does not exist is skipped.
STUDIES: tuple[Study, ...] = (
    Study("optimizer", "optimizer"),
    Study("batch_size", "batch size"),
    Study("fusion_vs_deepvo", "fusion vs DeepVO"),
    Study("deepvo_augmentation", "DeepVO's augmentation"),
    Study("precision", "precision"),
    Study("fusion", "fusion stage"),
    Study("modality", "modalities"),
    Study("augmentation", "augmentation"),
    Study("imu", "IMU"),
    Study("temporal", "temporal"),
)
# The default configuration: which study folder holds it, as which arm.
DEFAULT_ARM = ("optimizer", "adamw")
ROBUSTNESS = "robustness"


def _read_json(root: Path, rel: Path) -> dict[str, Any]:
    with open(root / rel, encoding="utf-8") as f:
        return json.load(f)


def _section(text: str, heading: str) -> list[str]:
    """The lines below the Markdown heading ``heading`` (any level) up to the next heading of
    the same or a higher level."""
    lines = text.splitlines()
    level = None
    out: list[str] = []
    for line in lines:
        m = re.match(r"^(#+) (.*)$", line)
        if level is None:
            if m and m.group(2).strip() == heading:
                level = len(m.group(1))
            continue
        if m and len(m.group(1)) <= level:
            break
        out.append(line)
    if level is None:
        raise ValueError(f"no heading {heading!r}")
    return out


def _table_lines(lines: Sequence[str]) -> list[str]:
    """The first Markdown table in ``lines``."""
    out: list[str] = []
    for line in lines:
        if line.startswith("|"):
            out.append(line)
        elif out:
            break
    return out


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _report_md(root: Path, folder: str) -> str:
    return (root / RESULTS / folder / "report.md").read_text(encoding="utf-8")


def study_summary(root: Path, folder: str) -> str:
    """The summary table and the verdicts of ``docs/results/<folder>/report.md``."""
    text = _report_md(root, folder)
    table = _table_lines(_section(text, "Summary"))
    verdicts = [line for line in _section(text, "Significance") if line.startswith("- ")]
    head = "Verdicts (Welch over seeds; the report's Significance section says how p is adjusted):"
    return "\n".join([*table, "", head, "", *verdicts])


def per_sequence(root: Path, folder: str, arm: str) -> dict[str, dict[str, dict[str, float]]]:
    """``{method: {sequence: {metric: mean}}}`` of one arm's per-sequence table in
    ``docs/results/<folder>/report.md`` (the value before the ±; ``"mean"`` is a sequence)."""
    from egofusion.constants import METRIC_KEYS

    text = _report_md(root, folder)
    heading = next(
        (
            line[4:]
            for line in text.splitlines()
            if line.startswith("### ") and line[4:].split(" (n=")[0].split("=", 1)[-1] == arm
        ),
        None,
    )
    if heading is None:
        raise ValueError(f"{RESULTS / folder / 'report.md'}: no per-sequence table for {arm!r}")
    out: dict[str, dict[str, dict[str, float]]] = {}
    for line in _table_lines(_section(text, heading))[2:]:
        cells = _cells(line)
        values = [float(c.split("±")[0]) for c in cells[2:]]
        out.setdefault(cells[0], {})[cells[1]] = dict(zip(METRIC_KEYS, values, strict=True))
    return out


def _summary_csv(root: Path, folder: str) -> pd.DataFrame:
    return pd.read_csv(root / RESULTS / folder / "report.csv", dtype={"group": str})


def _arm_columns(frame: pd.DataFrame) -> list[str]:
    """The grouping columns of report.csv: those between ``group`` and ``model``."""
    cols = list(frame.columns)
    return cols[cols.index("group") + 1 : cols.index("model")]


def _arm_label(frame: pd.DataFrame, row: pd.Series) -> str:
    return ", ".join(str(row[c]) for c in _arm_columns(frame))


def _report_provenance(root: Path, folder: str) -> str | None:
    """``commit X on CPU`` from ``<folder>/provenance.json`` (the report writer's), else None."""
    path = root / RESULTS / folder / "provenance.json"
    if not path.is_file():
        return None
    record = json.loads(path.read_text(encoding="utf-8"))
    runs = [b for b in (record.get("runs") or {}).values() if isinstance(b, Mapping)]
    blocks = runs or [record.get("report") or {}]
    commits = sorted({_short(b) for b in blocks})
    cpus = sorted({_cpu_name(b.get("machine") or {}) for b in blocks})
    return f"runs at commit {', '.join(commits)} on {', '.join(cpus)}"


def _short(block: Mapping[str, Any]) -> str:
    commit = str(block.get("commit") or "unknown")[:7]
    return commit + (" (dirty)" if block.get("dirty") else "")


def _cpu_name(machine: Mapping[str, Any]) -> str:
    model = machine.get("cpu_model") or "unnamed CPU"
    cores = machine.get("cpu_cores") or machine.get("cpus")
    return f"{model}, {cores} cores" if cores else str(model)


#: The robustness study's Table 4.3 over seeds (``egofusion-report``'s report_robustness.csv).
ROBUSTNESS_CSV = RESULTS / ROBUSTNESS / "report_robustness.csv"


def robustness_means(root: Path) -> pd.DataFrame:
    """The robustness study's rows averaged over the test sequences, indexed by degradation
    (``clean`` first): ``n`` seeds, ``<column> mean`` and ``<column> std`` over seeds."""
    frame = pd.read_csv(root / ROBUSTNESS_CSV, dtype={"sequence": str})
    return frame[frame["sequence"] == "mean"].set_index("degradation")


def _pm(row: pd.Series, column: str, fmt: str, sign: str = "") -> str:
    """``M ± S`` of ``<column> mean`` / ``std`` (the mean alone below two seeds)."""
    mean, std = row[f"{column} mean"], row.get(f"{column} std")
    text = format(mean, sign + fmt)
    return text if int(row["n"]) < 2 or pd.isna(std) else f"{text} ± {std:{fmt}}"


def _main_jobs(root: Path) -> list[tuple[Path, dict[str, Any]]]:
    """Every main-job file, oldest run first: by the end of its run (provenance), then by name."""
    runs = [
        (p.relative_to(root), _read_json(root, p.relative_to(root)))
        for p in (root / BENCH).glob("main_job_*.json")
    ]
    if not runs:
        raise FileNotFoundError(f"no {BENCH}/main_job_*.json")
    return sorted(runs, key=lambda r: ((r[1].get("provenance") or {}).get("end", ""), r[0].name))


def _main_job(root: Path) -> tuple[Path, dict[str, Any]]:
    """The newest main-job file: by the end of its run (provenance), then by name."""
    return _main_jobs(root)[-1]


def _same_work(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two main-job runs did the same work: the same CPU model and core count, and
    bitwise the same test metrics of the trained model (same world, same training, same test)."""
    machine = [((r.get("provenance") or {}).get("machine") or {}) for r in (a, b)]
    cpu = [(m.get("cpu_model"), m.get("cpu_cores")) for m in machine]
    metrics = [(r.get("test_mean") or {}).get("fusion") for r in (a, b)]
    return cpu[0] == cpu[1] and metrics[0] is not None and metrics[0] == metrics[1]


def _main_job_repeats(root: Path) -> list[tuple[Path, dict[str, Any]]]:
    """The main-job runs that did the newest run's work (:func:`_same_work`), oldest first."""
    runs = _main_jobs(root)
    return [r for r in runs if _same_work(r[1], runs[-1][1])]


@dataclass
class _BenchFile:
    path: Path  # relative to the repository
    data: dict[str, Any]

    @property
    def provenance(self) -> Mapping[str, Any]:
        return self.data.get("provenance") or {}

    @property
    def cpu(self) -> str:
        """The CPU's name from the provenance block or the host block, else what is known."""
        machine = self.provenance.get("machine") or self.data.get("host") or {}
        if machine.get("cpu_model"):
            return _cpu_name(machine)
        host = self.data.get("host") or {}
        if host.get("cpu_capability"):
            cpus = f", {host['cpus']} CPUs" if host.get("cpus") else ""
            return (
                f"CPU not named in the file (torch `cpu_capability` {host['cpu_capability']}{cpus})"
            )
        return "CPU not recorded in the file"

    @property
    def commit(self) -> str:
        return _short(self.provenance) if self.provenance else "not recorded"

    @property
    def date(self) -> str:
        stamp = self.provenance.get("end") or self.data.get("created")
        if stamp:
            return str(stamp)[:10]
        m = re.search(r"\d{4}-\d{2}-\d{2}", self.path.name)
        return m.group(0) + " (file name)" if m else "not recorded"

    def source(self, page: Path) -> str:
        return f"{_link(page, self.path)} ({self.commit}, {self.date})"


def newest_bench_file(root: Path, name: str) -> _BenchFile | None:
    """The newest ``docs/results/bench/<name>_*.json`` (by the date that ends its name, then
    its name), or None where there is none."""
    files = sorted((root / BENCH).glob(f"{name}_*.json"), key=lambda p: (p.stem[-10:], p.name))
    if not files:
        return None
    rel = files[-1].relative_to(root)
    return _BenchFile(rel, _read_json(root, rel))


def _bench_files(root: Path) -> list[_BenchFile]:
    return [
        _BenchFile(p.relative_to(root), _read_json(root, p.relative_to(root)))
        for p in sorted((root / BENCH).glob("*.json"))
    ]
