"""What a user reads in the terminal: `--help`, one line per log message, no Lightning tips,
warnings as one-line log records, a summary table that fits 80 columns."""

from __future__ import annotations

import logging
import re
import subprocess
import sys
import warnings
from collections import Counter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# A log line in Hydra's format: "[2026-01-01 12:00:00,123][logger][LEVEL] - message".
LOG_LINE = re.compile(r"^\[[\d\- :,]+\]\[(?P<logger>[^\]]+)\]\[(?P<level>\w+)\] - (?P<msg>.*)$")
# What Python prints for a warning without egofusion's hook: "path.py:12: UserWarning: ..."
RAW_WARNING = re.compile(r"\.py:\d+: \w*Warning: ")


def test_help_is_a_short_project_header():
    proc = subprocess.run(
        [sys.executable, str(REPO / "train.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = proc.stdout
    lines = text.splitlines()
    assert lines[0].startswith("egofusion train: 3-DoF egomotion"), lines[:2]
    assert "Config groups" in text
    for group in ("fusion: deepvo, early, intermediate, late", "optimizer: adamw, sgd", "logger:"):
        assert group in text, group
    examples = [line for line in lines if line.strip().startswith("python train.py")]
    assert len(examples) == 3, examples
    # Short: no config dump (Hydra's stock template printed ~135 lines of it).
    assert len(lines) < 45, len(lines)
    assert "_target_" not in text and "== Config ==" not in text
    assert "Powered by Hydra" not in text


def test_summary_table_keeps_units_at_80_columns(capsys, monkeypatch):
    from egofusion.constants import METRIC_KEYS, METRIC_UNITS
    from egofusion.pipeline import print_summary

    monkeypatch.setenv("COLUMNS", "80")
    mean = {k: 0.123456 for k in METRIC_KEYS}
    run_dir = "/a/rather/long/outputs/multirun/2026-12-15/21-30-00.123456-4567/optimizer=sgd"
    print_summary({"fusion": {"mean": mean}, "mean_motion": {"mean": mean}}, run_dir)
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert max(len(line) for line in lines[:-1]) <= 80, err
    for key in METRIC_KEYS:
        assert key in err and f"[{METRIC_UNITS[key]}]" in err, key
    assert lines[-1] == f"Run folder: {run_dir}"  # one line, copyable


def test_warnings_become_one_line_log_records_once_per_place(caplog):
    from egofusion.pipeline import _warning_as_log_line

    with caplog.at_level(logging.WARNING, logger="egofusion.warnings"):
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = _warning_as_log_line
            for _ in range(3):
                warnings.warn("test_console: too short\nsecond line", RuntimeWarning, stacklevel=1)
    records = [r for r in caplog.records if r.name == "egofusion.warnings"]
    assert len(records) == 1, [r.getMessage() for r in records]
    message = records[0].getMessage()
    assert "\n" not in message
    assert message.startswith("test_console: too short (RuntimeWarning, tests/test_console.py:")


def test_numexprs_thread_count_line_is_dropped():
    """pandas imports numexpr, which logs "NumExpr defaulting to N threads" at INFO: in a run
    whose tables import pandas after Hydra's logging is set up, that line reached the console."""
    from egofusion.pipeline.runtime import quiet_lightning

    root, logger = logging.getLogger(), logging.getLogger("numexpr.utils")
    saved = root.level, logger.level
    try:
        root.setLevel(logging.INFO)
        logger.setLevel(logging.NOTSET)
        quiet_lightning()
        assert not logger.isEnabledFor(logging.INFO)
        assert logger.isEnabledFor(logging.WARNING)
    finally:
        root.setLevel(saved[0])
        logger.setLevel(saved[1])


@pytest.mark.parametrize(
    "message, kept",
    [
        ("💡 Tip: For seamless cloud logging, try installing [litlogger](https://...)", False),
        ("TPU available: False, using: 0 TPU cores", False),
        ("GPU available: False, used: False", True),
        ("`Trainer.fit` stopped: `max_epochs=2` reached.", True),
    ],
)
def test_lightning_noise_filter(message, kept):
    from egofusion.pipeline import _drop_tips

    record = logging.LogRecord(
        "lightning.pytorch.utilities.rank_zero", logging.INFO, "", 0, message, None, None
    )
    assert _drop_tips(record) is kept


# --------------------------------------------------------------------------- a tiny run (e2e)


@pytest.fixture(scope="module")
def tiny_console(tiny_run_process):
    proc = tiny_run_process[1]
    return proc.stdout, proc.stderr


@pytest.mark.e2e
def test_tiny_run_prints_each_message_once_without_tips_or_raw_warnings(tiny_console):
    stdout, stderr = tiny_console
    both = (stdout + "\n" + stderr).splitlines()
    messages = [m.group("msg") for line in both if (m := LOG_LINE.match(line))]
    assert messages, "no log lines in the console"
    # Lightning's own handler printed "INFO: <message>" next to Hydra's line.
    assert not [line for line in both if re.match(r"^(INFO|WARNING|DEBUG): ", line)]
    repeated = {m: n for m, n in Counter(messages).items() if n > 1}
    assert not repeated, repeated
    assert not [line for line in both if "litlogger" in line or "💡" in line]
    assert not [line for line in both if RAW_WARNING.search(line)]
    assert not [line for line in both if "available: False" in line and "GPU" not in line]
    assert "Total FLOPs: 0" not in stdout
    # The summary table: units kept, the run folder on one line.
    assert "[deg/100m]" in stderr and "Run folder: " in stderr
