"""`egofusion-report DIR`: tables, statistics and figures over a multirun (or ``outputs/``).

The last stage of the flow: after ``train.py -m ...`` (or ``eval.py``) has filled run folders,
this collects every run under ``DIR``, groups them into configurations (the overrides without
the seed) and writes, into ``DIR`` or ``--out``:

- ``report.csv``: one row per configuration, with its number of seeds in ``n`` and the mean,
  std and 95 % confidence interval over seeds of ``val/score`` and each test metric;
- ``report.md``: run counts, the varied parameters, the summary and interval tables, Welch's
  t-tests between configurations with plain verdict lines, the incomplete runs, Table 4.2 and
  Table 4.3 per configuration aggregated over seeds, the figures;
- ``report_robustness.csv``, where the runs have robustness passes: Table 4.3 per
  configuration, degradation and test sequence, mean and std over seeds of each metric and of
  its change from the clean pass;
- ``report_plots/``: loss curves (Fig. 4.1 style) and bars of the compared metrics with their
  confidence intervals.

One module per stage: :mod:`.runs` (reading run folders), :mod:`.grouping`, :mod:`.stats`,
:mod:`.tables`, :mod:`.plots`, :mod:`.markdown`, :mod:`.writer` (the pipeline) and
:mod:`.cli`. Only files are read; nothing here imports Hydra, Lightning or torch.
"""

from egofusion.report.cli import main
from egofusion.report.grouping import group_label, group_runs, varied_keys
from egofusion.report.plots import plot_loss_curves, plot_test_metrics
from egofusion.report.runs import (
    INCOMPLETE_REASON,
    NoRunsError,
    Run,
    collect_runs,
    find_run_dirs,
    load_run,
    read_scalars,
)
from egofusion.report.stats import ALPHA, CONFIDENCE, Comparison, compare, describe
from egofusion.report.tables import (
    SUMMARY_COLUMNS,
    robustness_summary,
    sequence_table,
    significance,
    summary_table,
)
from egofusion.report.writer import Report, write_report

__all__ = [
    "ALPHA",
    "CONFIDENCE",
    "INCOMPLETE_REASON",
    "SUMMARY_COLUMNS",
    "Comparison",
    "NoRunsError",
    "Report",
    "Run",
    "collect_runs",
    "compare",
    "describe",
    "find_run_dirs",
    "group_label",
    "group_runs",
    "load_run",
    "main",
    "plot_loss_curves",
    "plot_test_metrics",
    "read_scalars",
    "robustness_summary",
    "sequence_table",
    "significance",
    "summary_table",
    "varied_keys",
    "write_report",
]
