"""``egofusion-report DIR``: the command line of the report (argument parsing and the console
summary); the work is :func:`egofusion.report.writer.write_report`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from egofusion.report.markdown import pm
from egofusion.report.runs import NoRunsError
from egofusion.report.stats import ranking_status
from egofusion.report.writer import Report, write_report

__all__ = ["main"]


def _print_summary(report: Report) -> None:
    from rich.console import Console
    from rich.table import Table

    n_done = len(report.runs) - len(report.incomplete)
    table = Table(
        title=f"{len(report.runs)} runs: {n_done} complete, {len(report.incomplete)} incomplete"
        f" - {report.root}"
    )
    columns = ("configuration", "n", "val/score", "t_rel (%)", "RPE (m)", "mean_motion RPE (m)")
    for name in columns:
        if name == "configuration":
            widest = max((len(str(g)) for g in report.summary["group"]), default=5)
            table.add_column(name, overflow="fold", min_width=min(widest, 40))
        else:
            table.add_column(name, justify="right")
    for _, r in report.summary.iterrows():
        table.add_row(
            str(r["group"]),
            str(r["n"]),
            pm(r["val_score_mean"], r["val_score_std"]),
            pm(r["t_rel_mean"], r["t_rel_std"]),
            pm(r["rpe_trans_mean"], r["rpe_trans_std"]),
            pm(r["mean_motion_rpe_trans_mean"], r["mean_motion_rpe_trans_std"]),
        )
    console = Console()
    console.print(table)
    if len(report.summary) > 1:
        status = ranking_status(
            dict(zip(report.summary["group"], report.summary["n"], strict=True))
        )
        if status:
            console.print(f"[yellow]{status}[/yellow]")
        for line in (c.verdict for c in report.tests.get("rpe_trans", [])):
            console.print(line)
    for run in report.incomplete:
        console.print(f"[yellow]incomplete[/yellow] {run.name}: {run.problem}, {run.epochs} epochs")
    console.print(f"wrote {report.markdown} and {report.csv}")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="egofusion-report",
        description="Tables, confidence intervals, significance tests and figures over a "
        "multirun or outputs folder (report.md, report.csv, report_plots/).",
    )
    p.add_argument("folder", type=Path, help="a multirun folder, a run folder or outputs/")
    p.add_argument("--out", type=Path, default=None, help="where to write (default: the folder)")
    p.add_argument(
        "--group-by",
        nargs="+",
        default=None,
        metavar="KEY",
        help="group by these keys instead of the varied overrides (e.g. optimizer data.batch_size)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit code (2: no runs or a bad ``--group-by``)."""
    args = _parser().parse_args(argv)
    try:
        report = write_report(args.folder, args.out, args.group_by)
    except (NoRunsError, ValueError) as err:
        print(f"egofusion-report: error: {err}", file=sys.stderr)
        return 2
    _print_summary(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
