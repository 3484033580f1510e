"""The figures the README and docs/ quote from ``docs/results/``, written from those files.

``python -m egofusion.report.docs_tables --write`` rewrites every generated block of the pages
in :data:`PAGES`; ``--check`` (what ``tests/test_docs_tables.py`` runs) writes nothing and
fails, naming the page, the block and the first differing line, where a page is out of date.
A block is the text between two HTML comments, invisible in the rendered page::

    <!-- generated: results-at-a-glance (python -m egofusion.report.docs_tables --write) -->
    ...
    <!-- end generated -->

Blocks may sit on one line, inside a sentence (the fresh-clone time in the README). Figures in
the prose around the blocks are listed in :data:`QUOTES`, each with the file and key it comes
from; ``--check`` fails where the page no longer holds the figure its file gives.

Studies are picked up from :data:`STUDIES`, a table of (folder -> label); a folder that does
not exist yet (a study not run, such as ``augmentation/``) is skipped, so that re-running the
studies only needs ``--write`` afterwards. Every generated table names the file(s) it came
from and, where the results carry a provenance block (``provenance.json`` of a report, the
``provenance`` of a bench JSON; :mod:`egofusion.provenance`), its commit and CPU.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import re
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = [
    "BLOCKS",
    "PAGES",
    "QUOTES",
    "STUDIES",
    "Mismatch",
    "Quote",
    "check",
    "main",
    "render_page",
    "write",
]

REPO = Path(__file__).resolve().parents[3]
RESULTS = Path("docs") / "results"
BENCH = RESULTS / "bench"
COMMAND = "python -m egofusion.report.docs_tables --write"
BLOCK_RE = re.compile(
    r"<!-- generated: (?P<name>[\w:.-]+)(?P<note>[^>]*?)-->(?P<body>.*?)<!-- end generated -->",
    re.DOTALL,
)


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
    Study("precision", "precision"),
    Study("fusion", "fusion stage"),
    Study("modality", "modalities"),
    Study("augmentation", "augmentation"),
    Study("imu", "IMU"),
    Study("temporal", "temporal"),
)
# The default configuration: which study folder holds it, as which arm.
DEFAULT_ARM = ("batch_size", "12")
ROBUSTNESS = "robustness"


# ---------------------------------------------------------------------------------- reading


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


# ----------------------------------------------------------------------------- formatting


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


# ------------------------------------------------------------------------- README blocks


def results_at_a_glance(root: Path, page: Path) -> str:
    """README's table: the default configuration, every study folder, the robustness study."""
    rows: list[list[str]] = []
    sources: list[str] = []
    provenance: list[tuple[str, str | None]] = []
    folder, arm = DEFAULT_ARM
    if (root / RESULTS / folder / "report.csv").is_file():
        frame = _summary_csv(root, folder)
        match = frame[frame.apply(lambda r: _arm_label(frame, r) == arm, axis=1)]
        if len(match):
            row = match.iloc[0]
            share = row["rpe_trans_mean"] / row["mean_motion_rpe_trans_mean"]
            rows.append(
                [
                    "default configuration",
                    f"{_arm_columns(frame)[0]}={arm}",
                    _mean_std(row, "rpe_trans", ".3f"),
                    _mean_std(row, "t_rel", ".1f"),
                    f"RPE at {share:.0%} of the mean-motion baseline "
                    f"({row['mean_motion_rpe_trans_mean']:.3f})".replace("%", " %"),
                    _link(page, RESULTS / folder / "report.md", folder),
                ]
            )
    for study in STUDIES:
        csv = RESULTS / study.folder / "report.csv"
        if not (root / csv).is_file():
            continue
        frame = _summary_csv(root, study.folder)
        text = _report_md(root, study.folder)
        verdicts = [
            line[2:]
            for line in _section(text, "Significance")
            if line.startswith("- ")
            and "not established" not in line
            and not line[2:].startswith("exploratory")  # no claim (egofusion.report.stats)
        ]
        seeds = "/".join(sorted({str(int(n)) for n in frame["n"]}))
        rows.append(
            [
                study.label,
                " / ".join(_arm_label(frame, r) for _, r in frame.iterrows()),
                " / ".join(_mean_std(r, "rpe_trans", ".3f") for _, r in frame.iterrows()),
                " / ".join(_mean_std(r, "t_rel", ".1f") for _, r in frame.iterrows()),
                "; ".join(verdicts) or f"no difference established ({seeds} seeds per arm)",
                _link(page, RESULTS / study.folder / "report.md", study.folder),
            ]
        )
        sources.append(csv.as_posix())
        provenance.append((study.folder, _report_provenance(root, study.folder)))
    robust = RESULTS / ROBUSTNESS / "robustness.csv"
    if (root / robust).is_file():
        frame = pd.read_csv(root / robust, dtype={"sequence": str})
        means = frame[frame["sequence"] == "mean"]
        clean = means[means["degradation"] == "clean"].iloc[0]
        worst = means[means["degradation"] != "clean"].sort_values("Δ RPE (m)").iloc[-1]
        rows.append(
            [
                "robustness",
                f"worst of {len(means) - 1}: {worst['degradation']}",
                f"{worst['Δ RPE (m)']:+.3f} (clean {clean['RPE (m)']:.3f})",
                f"{worst['Δ t_rel (%)']:+.1f} (clean {clean['t_rel (%)']:.1f})",
                "the largest change in test RPE among the degradations (one model)",
                _link(page, RESULTS / ROBUSTNESS / "robustness.md", ROBUSTNESS),
            ]
        )
        sources.append(robust.as_posix())
        prov = root / RESULTS / ROBUSTNESS / "robustness.json"
        provenance.append((ROBUSTNESS, _robustness_provenance(prov) if prov.is_file() else None))
    header = ["study", "arm", "test RPE (m)", "t_rel (%)", "verdict (Welch over seeds)", "report"]
    lines = _md_table(header, rows, "llrrll")
    lines += [
        "",
        f"*From {', '.join(f'`{s}`' for s in sources)} (`{COMMAND}`). "
        f"{_provenance_note(provenance)}.*",
    ]
    return "\n".join(lines)


def _provenance_note(items: Sequence[tuple[str, str | None]]) -> str:
    """``optimizer: runs at commit X on CPU; no provenance block: a, b (made before it existed)``."""
    have = [f"{name}: {text}" for name, text in items if text]
    missing = [name for name, text in items if not text]
    if missing:
        have.append(f"no provenance block in {', '.join(missing)} (made before it existed)")
    return "Provenance: " + "; ".join(have)


def _robustness_provenance(path: Path) -> str:
    record = json.loads(path.read_text(encoding="utf-8"))
    block = record.get("provenance", record)
    return f"commit {_short(block)} on {_cpu_name(block.get('machine') or {})}"


@contextlib.contextmanager
def _plain_terminal() -> Iterator[None]:
    """An 80-column terminal without colours, whatever this process's environment says."""
    keys = ("COLUMNS", "LINES", "FORCE_COLOR", "NO_COLOR", "TERM", "TTY_COMPATIBLE")
    saved = {k: os.environ.get(k) for k in keys}
    for k in keys:
        os.environ.pop(k, None)
    os.environ["COLUMNS"] = "80"
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def main_job_table(root: Path, page: Path) -> str:
    """The table ``python train.py`` prints, with the default arm's means over seeds."""
    from egofusion.pipeline.console import print_summary

    folder, arm = DEFAULT_ARM
    metrics = {m: {"mean": seqs["mean"]} for m, seqs in per_sequence(root, folder, arm).items()}
    buffer = io.StringIO()
    with _plain_terminal(), contextlib.redirect_stderr(buffer):
        print_summary(metrics, Path("outputs/<date>/<time>.<microseconds>-<pid>"))
    body = "\n".join(line.rstrip() for line in buffer.getvalue().splitlines())
    source = (RESULTS / folder / "report.md").as_posix()
    column = _arm_columns(_summary_csv(root, folder))[0]
    return (
        f"```\n{body}\n```\n\n*The mean rows of the {column}={arm} arm in `{source}`, printed by "
        f"`egofusion.pipeline.console.print_summary`.*"
    )


def fresh_clone(root: Path, page: Path) -> str:
    """One line: the fresh clone's main-job time and its stages, from the main-job JSON."""
    path, data = _main_job(root)
    stages = data["stages_s"]
    epochs = next(k for k in stages if k.startswith("training_"))
    machine = (data.get("provenance") or {}).get("machine") or {}
    cpu = f"{machine.get('cpu_cores', '?')}-core {machine.get('cpu_model', 'unnamed CPU')}"
    return (
        f"On a {cpu} ({_link(page, path)}, commit {_short(data.get('provenance') or {})}) "
        f"a fresh clone took **{data['wall_s_total']:.0f} s** "
        f"(world generation {stages['world_generation']:.0f} s, "
        f"{epochs.split('_')[1]} epochs {stages[epochs]:.0f} s, "
        f"test and baselines {stages['test_and_baselines']:.0f} s)"
    )


def _main_job(root: Path) -> tuple[Path, dict[str, Any]]:
    files = sorted((root / BENCH).glob("main_job_*.json"))
    if not files:
        raise FileNotFoundError(f"no {BENCH}/main_job_*.json")
    path = files[-1].relative_to(root)
    return path, _read_json(root, path)


# ------------------------------------------------------------------ STUDIES, EVALUATION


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


# ---------------------------------------------------------------------- PERFORMANCE.md

# egofusion-bench keys, one row each (the keys present in a file, median [min .. max]); a row
# is left out where the file has none of them. The second item says what the keys measure.
BENCH_ROWS: tuple[tuple[tuple[str, ...], str], ...] = (
    (
        ("gemm_peak_gflops", "gemm_peak_gflops_bf16", "gemm_peak_gops_int8"),
        "GEMM peaks, n = 2048",
    ),
    (
        ("train_step_fraction_of_peak", "train_step_fraction_of_peak_cpu_preset"),
        "219x1152 / 27x144",
    ),
    (
        ("flops_fraction_of_gemm_peak", "flops_fraction_of_gemm_peak_channels_last"),
        "219x1152, NCHW / channels_last",
    ),
    (("train_samples_per_s_cpu_preset_fp32", "train_samples_per_s_full_fp32"), "samples/s"),
    (("bf16_over_fp32_cpu_preset", "bf16_over_fp32_full"), "training samples/s"),
    (("lightning_over_plain",), ""),
    (("loader_over_model", "loader_over_model_paper"), ""),
    (("prep_over_flow_only",), ""),
    (("latency_ms_full", "latency_ms_cpu_preset"), "torch fp32, ms"),
    (("latency_ms_full_engine",), "ms"),
    (("engine_over_torch_fp32",), ""),
    (("engine_model_fraction_of_peak",), ""),
    (("fps_full_engine", "fps_full_engine_over_stage_bound"), ""),
    (("parallel_jobs_speedup",), ""),
    (("peak_rss_gib",), ""),
    (("cache_bytes_per_frame_full",), "B, 219x1152"),
    (("total_seconds",), "the whole bench run, s"),
)


def _ranged(data: Mapping[str, Any], key: str) -> str:
    value = data[key]
    if f"{key}_min" in data and f"{key}_max" in data:
        return f"{_num(value)} [{_num(data[key + '_min'])} .. {_num(data[key + '_max'])}]"
    return _num(value)


def _target(data: Mapping[str, Any], key: str) -> str:
    target = (data.get("targets") or {}).get(key)
    return "-" if target is None else f"{target['op']} {target['value']:g}"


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


def _bench_files(root: Path) -> list[_BenchFile]:
    return [
        _BenchFile(p.relative_to(root), _read_json(root, p.relative_to(root)))
        for p in sorted((root / BENCH).glob("*.json"))
    ]


def _bench_rows(f: _BenchFile, page: Path) -> list[list[str]]:
    d, rows = f.data, []
    if d.get("benchmark") == "egofusion-bench" or "gemm_peak_gflops" in d:
        for keys, note in BENCH_ROWS:
            present = [k for k in keys if k in d and d[k] is not None]
            if not present:
                continue
            if "gemm_peak_gflops_bf16" in present and (d.get("emulated") or {}).get("bf16"):
                note += "; bf16 emulated, probed at n = 256 on one thread (`notes.bf16_note`)"
            label = " / ".join(f"`{k}`" for k in present) + (f" ({note})" if note else "")
            value = " / ".join(_ranged(d, k) for k in present)
            if "latency_ms_full_engine" in present:
                value += _engine_stages(d)
            target = " / ".join(_target(d, k) for k in present)
            rows.append([label, value, target, f.source(page)])
        host = d.get("host") or {}
        if host.get("loadavg_1min") is not None:
            end = host.get("loadavg_1min_end")
            load = _num(host["loadavg_1min"]) + (f" / {_num(end)}" if end is not None else "")
            threads = host.get("torch_threads")
            label = f"load average (1 min) at the start / end, {threads} torch threads"
            rows.append([label, load, "-", f.source(page)])
    elif "stages_s" in d:  # the main-job timing
        stages = ", ".join(f"{k} {v:.1f}" for k, v in d["stages_s"].items())
        rows.append(
            [
                f"{d.get('what', 'main job')}: `{d.get('command', '')}` (s)",
                f"{d['wall_s_total']:.0f}: {stages}",
                "-",
                f.source(page),
            ]
        )
    elif "prep_over_flow_only_after" in d:  # benchmarks/bench_prep_pipeline.py
        for side in ("after", "before"):
            key = f"prep_over_flow_only_{side}"
            rows.append(
                [
                    f"`{key}` (bench_prep_pipeline.py, {d['frames']} frames)",
                    f"{_ranged(d, key)}, {_num(d[f'prep_ms_per_frame_{side}'])} ms per frame, "
                    f"flow {_num(d['flow_ms_per_pair'])} ms per pair",
                    ">= 0.8" if side == "after" else "-",
                    f.source(page),
                ]
            )
    return rows


def _engine_stages(d: Mapping[str, Any]) -> str:
    """``; onnxruntime fp32, stages: model 200, flow 43 ms`` from the engine step's details."""
    engine = (d.get("details") or {}).get("engine") or {}
    stages = engine.get("fps_full_engine_stages_ms") or engine.get("latency_full_engine_stages_ms")
    if not stages:
        return ""
    what = " ".join(str(engine[k]) for k in ("engine", "engine_precision") if engine.get(k))
    parts = ", ".join(f"{k.removesuffix('_ms')} {_num(v)}" for k, v in stages.items())
    return f"; {what + ', ' if what else ''}stages: {parts} ms"


def bench_by_cpu(root: Path, page: Path) -> str:
    """PERFORMANCE.md's figures: every committed bench JSON's keys, one table per CPU."""
    by_cpu: dict[str, list[list[str]]] = {}
    for f in _bench_files(root):
        rows = _bench_rows(f, page)
        if rows:
            by_cpu.setdefault(f.cpu, []).extend(rows)
    lines: list[str] = []
    for cpu, rows in by_cpu.items():
        lines += [f"**{cpu}**", ""]
        lines += _md_table(
            ["figure", "median [min .. max]", "target", "source (commit, date)"], rows, "lrrl"
        )
        lines.append("")
    lines.append(f"*From `{BENCH.as_posix()}/*.json` (`{COMMAND}`).*")
    return "\n".join(lines)


def train_step_options(root: Path, page: Path) -> str:
    """PERFORMANCE.md's table of training-step options (benchmarks/bench_train_step.py)."""
    rows = []
    for f in _bench_files(root):
        d = f.data
        if d.get("benchmark") != "bench_train_step":
            continue
        h, w = d["input_hw"]
        eager = d["options"].get("eager", {})
        for name, o in d["options"].items():
            if name == "eager":
                continue
            compile_s = (d.get("compile_s") or {}).get(name)
            extra = f", plus {compile_s:.1f} s to compile" if compile_s else ""
            rows.append(
                [
                    f"{h}x{w}, batch {d['batch_size']} (eager step {_num(eager.get('step_ms'))} ms)",
                    f"`{name}`",
                    f"{_ranged(o, 'speedup_over_eager')}{extra}",
                    o.get("faster_in", "-"),
                    f.source(page),
                ]
            )
    header = ["input", "option", "speed-up over eager", "faster in", "source (commit, date)"]
    lines = _md_table(header, rows, "llrrl")
    lines += ["", f"*From `{BENCH.as_posix()}/train_step_*.json` (`{COMMAND}`).*"]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the tables

README, STUDIES_MD = Path("README.md"), Path("docs/STUDIES.md")
EVALUATION, PERFORMANCE = Path("docs/EVALUATION.md"), Path("docs/PERFORMANCE.md")
REAL_KITTI = Path("docs/REAL_KITTI.md")

# (page, block name) -> generator(root, page) -> the block's text.
BLOCKS: dict[tuple[Path, str], Callable[[Path, Path], str]] = {
    (README, "main-job-table"): main_job_table,
    (README, "fresh-clone"): fresh_clone,
    (README, "results-at-a-glance"): results_at_a_glance,
    **{(STUDIES_MD, f"study:{s}"): _study_block(s) for s in (x.folder for x in STUDIES)},
    (EVALUATION, "robustness"): robustness_table,
    (PERFORMANCE, "bench-by-cpu"): bench_by_cpu,
    (PERFORMANCE, "train-step-options"): train_step_options,
}
PAGES: tuple[Path, ...] = tuple(dict.fromkeys(p for p, _ in BLOCKS))


AMD_QUICK = "quick_amd-epyc-avx2_2026-12-17.json"
AVX512_QUICK = "quick_2026-12-16.json"


def _bench(name: str) -> Callable[[Path], dict[str, Any]]:
    return lambda root: _read_json(root, BENCH / name)


def _ahead(root: Path) -> str:
    """How far fusion is ahead of DeepVO in t_rel and r_rel, per sequence and on the mean."""
    deepvo = per_sequence(root, "fusion_vs_deepvo", "deepvo")["deepvo"]
    fusion = per_sequence(root, "fusion_vs_deepvo", "intermediate")["fusion"]

    def pct(seq: str, key: str) -> str:
        return f"{1 - fusion[seq][key] / deepvo[seq][key]:.0%}".replace("%", " %")

    return (
        f"fusion is ahead by {pct('09', 't_rel')} (09) / {pct('10', 't_rel')} (10) in t_rel and "
        f"{pct('09', 'r_rel')} (09) / {pct('10', 'r_rel')} (10) in r_rel "
        f"({pct('mean', 't_rel')} and {pct('mean', 'r_rel')} on the mean of both sequences)"
    )


def _csv_row(folder: str, arm: str) -> Callable[[Path], pd.Series]:
    def row(root: Path) -> pd.Series:
        frame = _summary_csv(root, folder)
        return frame[frame.apply(lambda r: _arm_label(frame, r) == arm, axis=1)].iloc[0]

    return row


def _arm_figures(folder: str, arm: str) -> Callable[[Path], str]:
    """``val/score M ± S, test RPE M ± S m`` as report.md prints them (4 significant digits)."""

    def value(root: Path) -> str:
        r = _csv_row(folder, arm)(root)
        return (
            f"val/score {r['val_score_mean']:.4g} ± {r['val_score_std']:.4g}, test RPE "
            f"{r['rpe_trans_mean']:.4g} ± {r['rpe_trans_std']:.4g} m"
        )

    return value


def _robust_mean(root: Path) -> pd.DataFrame:
    frame = pd.read_csv(root / RESULTS / ROBUSTNESS / "robustness.csv", dtype={"sequence": str})
    return frame[frame["sequence"] == "mean"].set_index("degradation")


def _robust_worst(root: Path) -> str:
    worst = _robust_mean(root).drop("clean").sort_values("Δ RPE (m)").iloc[-1]
    return f"{worst['Δ RPE (m)']:+.3f} m and {worst['Δ RPE (deg)']:+.2f} deg"


def _robust_others(root: Path) -> str:
    frame = _robust_mean(root).drop("clean").sort_values("Δ RPE (m)").iloc[:-1]
    return (
        f"at most {frame['Δ RPE (m)'].abs().max():.3f} m and "
        f"{frame['Δ RPE (deg)'].abs().max():.3f} deg"
    )


@dataclass(frozen=True)
class Quote:
    """A figure in a page's prose and where it comes from (whitespace is compared loosely, so
    that re-wrapping a paragraph does not break it)."""

    page: Path
    figure: str  # as the page writes it
    source: str  # the file and key, for the message
    value: Callable[[Path], str]  # the figure as the file gives it


QUOTES: tuple[Quote, ...] = (
    Quote(
        PERFORMANCE,
        "63x slower",
        f"{BENCH}/{AMD_QUICK} notes.bf16_note",
        lambda root: re.search(r"\d+x slower", _bench(AMD_QUICK)(root)["notes"]["bf16_note"]).group(
            0
        ),
    ),
    Quote(
        PERFORMANCE,
        "327 against 177 GOP/s",
        f"{BENCH}/{AMD_QUICK} gemm_peak_gops_int8, gemm_peak_gflops",
        lambda root: "{:.0f} against {:.0f} GOP/s".format(
            _bench(AMD_QUICK)(root)["gemm_peak_gops_int8"],
            _bench(AMD_QUICK)(root)["gemm_peak_gflops"],
        ),
    ),
    Quote(
        PERFORMANCE,
        "(442 s)",
        f"{BENCH}/{AVX512_QUICK} total_seconds",
        lambda root: f"({_bench(AVX512_QUICK)(root)['total_seconds']:.0f} s)",
    ),
    Quote(
        PERFORMANCE,
        "from 0.67 to 0.84",
        f"{BENCH}/{AVX512_QUICK} flops_fraction_of_gemm_peak, _channels_last",
        lambda root: "from {:.2f} to {:.2f}".format(
            _bench(AVX512_QUICK)(root)["flops_fraction_of_gemm_peak"],
            _bench(AVX512_QUICK)(root)["flops_fraction_of_gemm_peak_channels_last"],
        ),
    ),
    Quote(
        PERFORMANCE,
        "about 200 ms",
        f"{BENCH}/{AVX512_QUICK} details.engine.latency_full_engine_stages_ms.model_ms",
        lambda root: "about {:.0f} ms".format(
            _bench(AVX512_QUICK)(root)["details"]["engine"]["latency_full_engine_stages_ms"][
                "model_ms"
            ]
        ),
    ),
    Quote(
        STUDIES_MD,
        "t_rel 24.54 ± 23.48 % on 10 against 9.303 ± 0.3992 % on 09",
        f"{RESULTS}/optimizer/report.md, per-sequence table of optimizer=adamw",
        lambda root: "t_rel {} % on 10 against {} % on 09".format(
            *(
                next(
                    _cells(line)[2]
                    for line in _table_lines(
                        _section(_report_md(root, "optimizer"), "optimizer=adamw (n=3)")
                    )
                    if _cells(line)[:2] == ["fusion", seq]
                )
                for seq in ("10", "09")
            )
        ),
    ),
    Quote(
        STUDIES_MD,
        "fusion is ahead by 66 % (09) / 64 % (10) in t_rel and 75 % (09) / 47 % (10) in r_rel "
        "(65 % and 62 % on the mean of both sequences)",
        f"{RESULTS}/fusion_vs_deepvo/report.md, per-sequence tables",
        _ahead,
    ),
    Quote(
        STUDIES_MD,
        "(0.3451 against 0.2634 m)",
        f"{RESULTS}/fusion_vs_deepvo/report.csv rpe_trans_mean, mean_motion_rpe_trans_mean",
        lambda root: "({:.4g} against {:.4g} m)".format(
            _csv_row("fusion_vs_deepvo", "deepvo")(root)["rpe_trans_mean"],
            _csv_row("fusion_vs_deepvo", "deepvo")(root)["mean_motion_rpe_trans_mean"],
        ),
    ),
    Quote(
        STUDIES_MD,
        "val/score 0.2798 ± 0.04106, test RPE 0.1552 ± 0.008138 m",
        f"{RESULTS}/batch_size/report.csv, data.batch_size=12",
        _arm_figures("batch_size", "12"),
    ),
    Quote(
        STUDIES_MD,
        "val/score 0.287 ± 0.04573, test RPE 0.1365 ± 0.01075 m",
        f"{RESULTS}/optimizer/report.csv, optimizer=adamw",
        _arm_figures("optimizer", "adamw"),
    ),
    Quote(
        EVALUATION,
        "KISS-ICP reaches 0.09562 % t_rel and 0.01813 m RPE",
        f"{RESULTS}/batch_size/report.md, kiss_icp mean row of data.batch_size=12",
        lambda root: "KISS-ICP reaches {:.4g} % t_rel and {:.4g} m RPE".format(
            per_sequence(root, "batch_size", "12")["kiss_icp"]["mean"]["t_rel"],
            per_sequence(root, "batch_size", "12")["kiss_icp"]["mean"]["rpe_trans"],
        ),
    ),
    Quote(
        REAL_KITTI,
        "| 2,249,856.5 B |",
        f"{BENCH}/{AVX512_QUICK} cache_bytes_per_frame_full",
        lambda root: f"| {_bench(AVX512_QUICK)(root)['cache_bytes_per_frame_full']:,} B |",
    ),
    Quote(
        REAL_KITTI,
        "| 72 ms per frame",
        f"{BENCH}/prep_pipeline_2026-12-16.json prep_ms_per_frame_after",
        lambda root: "| {:.0f} ms per frame".format(
            _bench("prep_pipeline_2026-12-16.json")(root)["prep_ms_per_frame_after"]
        ),
    ),
    Quote(
        REAL_KITTI,
        "| 0.91 samples/s (fp32, batch 4)",
        f"{BENCH}/{AVX512_QUICK} train_samples_per_s_full_fp32, settings.paper_batch",
        lambda root: "| {:.2f} samples/s (fp32, batch {})".format(
            _bench(AVX512_QUICK)(root)["train_samples_per_s_full_fp32"],
            _bench(AVX512_QUICK)(root)["settings"]["paper_batch"],
        ),
    ),
    Quote(
        REAL_KITTI,
        "| 3.99 GiB (CPU) |",
        f"{BENCH}/{AVX512_QUICK} peak_rss_gib",
        lambda root: f"| {_bench(AVX512_QUICK)(root)['peak_rss_gib']:.2f} GiB (CPU) |",
    ),
    Quote(
        EVALUATION,
        "+0.096 m and +0.65 deg",
        f"{RESULTS}/{ROBUSTNESS}/robustness.csv, the mean row with the largest Δ RPE (m)",
        _robust_worst,
    ),
    Quote(
        EVALUATION,
        "at most 0.005 m and 0.035 deg",
        f"{RESULTS}/{ROBUSTNESS}/robustness.csv, the other degradations' mean rows",
        _robust_others,
    ),
)


# ------------------------------------------------------------------------ write and check


@dataclass(frozen=True)
class Mismatch:
    """A page that differs from what its files give."""

    page: Path
    block: str
    line: int  # 1 = the block's first line (0: the block is missing, or a quote)
    expected: str
    found: str

    def __str__(self) -> str:
        if self.line == 0:
            return f"{self.page}: {self.block}: {self.expected}"
        return (
            f"{self.page}: block {self.block!r}, line {self.line} differs:\n"
            f"  page:  {self.found!r}\n  files: {self.expected!r}\n"
            f"Run `{COMMAND}` to rewrite it."
        )


def _render_block(root: Path, page: Path, name: str, body: str) -> str:
    """The block's new body; inline blocks (no newline in the page) stay on one line."""
    text = BLOCKS[(page, name)](root, page)
    return f" {text} " if "\n" not in body else f"\n{text}\n"


def render_page(root: Path, page: Path) -> tuple[str, str, list[str]]:
    """``(old text, new text, block names found)`` of one page."""
    old = (root / page).read_text(encoding="utf-8")
    found: list[str] = []

    def replace(m: re.Match[str]) -> str:
        name = m.group("name")
        if (page, name) not in BLOCKS:
            raise KeyError(f"{page}: block {name!r} has no generator in docs_tables.BLOCKS")
        found.append(name)
        body = _render_block(root, page, name, m.group("body"))
        return f"<!-- generated: {name}{m.group('note')}-->{body}<!-- end generated -->"

    return old, BLOCK_RE.sub(replace, old), found


def _expected_blocks(root: Path, page: Path) -> list[str]:
    """The blocks of ``page`` that must be present: all but studies not published yet."""
    out = []
    for p, name in BLOCKS:
        if p != page:
            continue
        if name.startswith("study:") and not (root / RESULTS / name[6:]).is_dir():
            continue
        out.append(name)
    return out


def _first_difference(page: Path, old: str, new: str) -> Mismatch:
    blocks = {m.start(): m.group("name") for m in BLOCK_RE.finditer(old)}
    old_lines, new_lines = old.splitlines(), new.splitlines()
    for i, (a, b) in enumerate(zip(old_lines, new_lines, strict=False)):
        if a != b:
            offset = sum(len(line) + 1 for line in old_lines[:i])
            starts = [s for s in blocks if s <= offset]
            name = blocks[max(starts)] if starts else "?"
            begin = old[: max(starts)].count("\n") if starts else 0
            return Mismatch(page, name, max(1, i - begin), b, a)
    n = min(len(old_lines), len(new_lines))
    return Mismatch(
        page, "?", n + 1, "\n".join(new_lines[n : n + 1]), "\n".join(old_lines[n : n + 1])
    )


def check(root: Path = REPO) -> list[Mismatch]:
    """Every page's blocks and quoted figures against the files; empty when all match."""
    problems: list[Mismatch] = []
    for page in PAGES:
        old, new, found = render_page(root, page)
        for name in _expected_blocks(root, page):
            if name not in found:
                why = f"no `<!-- generated: {name} -->` block in the page"
                if name.startswith("study:"):
                    why = (
                        f"{RESULTS / name[6:]}/ is published but the page has no "
                        f"`<!-- generated: {name} -->` block: add one (and `<!-- end generated "
                        f"-->`) to its section, then run `{COMMAND}`"
                    )
                problems.append(Mismatch(page, name, 0, why, ""))
        if old != new:
            problems.append(_first_difference(page, old, new))
    for q in QUOTES:
        text = " ".join((root / q.page).read_text(encoding="utf-8").split())
        figure = " ".join(q.figure.split())
        try:
            expected = q.value(root)
        except (OSError, KeyError, ValueError, StopIteration, AttributeError) as err:
            expected = f"(unreadable: {type(err).__name__}: {err})"
        if figure not in text:
            why = f"{q.figure!r} ({q.source}) is no longer in the page; update docs_tables.QUOTES"
            problems.append(Mismatch(q.page, "quote", 0, why, ""))
        elif expected != figure:
            why = f"the page says {q.figure!r}, {q.source} gives {expected!r}"
            problems.append(Mismatch(q.page, "quote", 0, why, ""))
    return problems


def write(root: Path = REPO) -> list[Path]:
    """Rewrite every page's blocks from the files; returns the pages that changed."""
    changed = []
    for page in PAGES:
        old, new, _ = render_page(root, page)
        if new != old:
            (root / page).write_text(new, encoding="utf-8")
            changed.append(page)
    return changed


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m egofusion.report.docs_tables", description=__doc__.splitlines()[0]
    )
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="rewrite the generated blocks")
    mode.add_argument("--check", action="store_true", help="fail where a page is out of date")
    parser.add_argument(
        "--root", type=Path, default=REPO, help="the repository (default: this one)"
    )
    args = parser.parse_args(argv)
    if args.write:
        for page in write(args.root):
            print(f"rewrote {page}")
        problems = [p for p in check(args.root) if p.block == "quote" or p.line == 0]
    else:
        problems = check(args.root)
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
