"""README.md's generated blocks: the results at a glance, the main job's table, the fresh clone."""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

from egofusion.report.docs_tables.formatting import _link, _md_table, _mean_std
from egofusion.report.docs_tables.results import (
    COMMAND,
    DEFAULT_ARM,
    RESULTS,
    ROBUSTNESS,
    ROBUSTNESS_CSV,
    STUDIES,
    _arm_columns,
    _arm_label,
    _main_job,
    _main_job_repeats,
    _pm,
    _report_md,
    _report_provenance,
    _section,
    _short,
    _summary_csv,
    per_sequence,
    robustness_means,
)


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
                    _mean_std(row, "r_rel", ".1f"),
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
                " / ".join(_mean_std(r, "r_rel", ".1f") for _, r in frame.iterrows()),
                "; ".join(verdicts) or f"no difference established ({seeds} seeds per arm)",
                _link(page, RESULTS / study.folder / "report.md", study.folder),
            ]
        )
        sources.append(csv.as_posix())
        provenance.append((study.folder, _report_provenance(root, study.folder)))
    if (root / ROBUSTNESS_CSV).is_file():
        means = robustness_means(root)
        clean = means.loc["clean"]
        worst = means.drop("clean").sort_values("Δ RPE (m) mean").iloc[-1]
        rows.append(
            [
                "robustness",
                f"worst of {len(means) - 1}: {worst.name}",
                f"{_pm(worst, 'Δ RPE (m)', '.3f', '+')} (clean {clean['RPE (m) mean']:.3f})",
                f"{_pm(worst, 'Δ t_rel (%)', '.1f', '+')} (clean {clean['t_rel (%) mean']:.1f})",
                f"{_pm(worst, 'Δ r_rel (deg/100 m)', '.1f', '+')} "
                f"(clean {clean['r_rel (deg/100 m) mean']:.1f})",
                f"the largest mean change in test RPE among the degradations "
                f"({int(worst['n'])} seeds of the default model)",
                _link(page, RESULTS / ROBUSTNESS / "report.md", ROBUSTNESS),
            ]
        )
        sources.append(ROBUSTNESS_CSV.as_posix())
        provenance.append((ROBUSTNESS, _report_provenance(root, ROBUSTNESS)))
    header = ["study", "arm", "test RPE (m)", "t_rel (%)", "r_rel (deg/100 m)"]
    lines = _md_table([*header, "verdict (Welch over seeds)", "report"], rows, "llrrrll")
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
    """One line: the fresh clone's main-job time and its stages, from the newest main-job JSON,
    with the range of the runs that did the same work on that CPU (the machine's speed varies)."""
    path, data = _main_job(root)
    stages = data["stages_s"]
    epochs = next(k for k in stages if k.startswith("training_"))
    machine = (data.get("provenance") or {}).get("machine") or {}
    cpu = f"{machine.get('cpu_cores', '?')}-core {machine.get('cpu_model', 'unnamed CPU')}"
    line = (
        f"On a {cpu} ({_link(page, path)}, commit {_short(data.get('provenance') or {})}) "
        f"a fresh clone took **{data['wall_s_total']:.0f} s** "
        f"(world generation {stages['world_generation']:.0f} s, "
        f"{epochs.split('_')[1]} epochs {stages[epochs]:.0f} s, "
        f"test and baselines {stages['test_and_baselines']:.0f} s)"
    )
    repeats = [r[1]["wall_s_total"] for r in _main_job_repeats(root)]
    if len(repeats) > 1:
        line += (
            f"; {len(repeats)} runs there whose model had bitwise the same test metrics took "
            f"{min(repeats):.0f}-{max(repeats):.0f} s, as the shared machine's speed moved "
            f"([PERFORMANCE](docs/PERFORMANCE.md#the-main-job))"
        )
    return line
