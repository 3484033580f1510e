"""Slow tier: every study in sweeps/study runs at the tiny preset and the report has one row
per configuration."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

# fusion_vs_deepvo and temporal are left out: their 5-pair windows don't fit the tiny preset's
# 10-frame sequences and a shorter window would be applied to every arm (the per-pair arm takes
# none); tests/test_configs.py composes them, tests/test_deepvo_e2e.py and
# tests/test_temporal.py run them end to end.
STUDIES = {
    "optimizer": 2,
    "batch_size": 3,
    "fusion": 3,
    "modality": 3,
    "precision": 2,
    "augmentation": 3,
    "imu": 3,
}


def study_overrides(cache_dir, sweep_dir, study, tiny_overrides):
    base = [o for o in tiny_overrides(cache_dir, sweep_dir) if not o.startswith("hydra.run.dir")]
    if study == "batch_size":  # a command-line value would win over the study's sweep
        base = [o for o in base if not o.startswith("data.batch_size")]
    return [
        *base,
        f"hydra.sweep.dir={sweep_dir}",
        "trainer.max_epochs=1",
        "encoder=test_tiny",
        "evaluation.baselines=[mean_motion]",
        "seed=1",  # one seed per configuration here; the studies default to 3
        # The test's many overrides would name job folders past the 255-character limit.
        "hydra.sweep.subdir=job${hydra:job.num}",
    ]


@pytest.mark.parametrize("study,configurations", sorted(STUDIES.items()))
def test_study_runs_and_reports_one_row_per_configuration(
    study, configurations, tiny_cache_dir, tmp_path, run_train, tiny_overrides
):
    sweep_dir = tmp_path / study
    overrides = study_overrides(tiny_cache_dir, sweep_dir, study, tiny_overrides)
    run_train([f"+study={study}", *overrides], cwd=tmp_path)
    jobs = [p for p in sweep_dir.iterdir() if (p / "metrics.json").is_file()]
    assert len(jobs) == configurations
    proc = subprocess.run(
        [sys.executable, "-m", "egofusion.report", str(sweep_dir)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(sweep_dir / "report.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == configurations
    assert (sweep_dir / "report.md").is_file()
    assert (sweep_dir / "report_plots" / "loss_curves.png").is_file()
    assert "cannot rank" in (sweep_dir / "report.md").read_text()


def test_robustness_study(tiny_cache_dir, tmp_path, tiny_overrides, run_train):
    run_dir = tmp_path / "robustness"
    run_train(
        [
            "+study=robustness",
            *tiny_overrides(tiny_cache_dir, run_dir),
            "trainer.max_epochs=1",
            "encoder=test_tiny",
            "evaluation.baselines=[mean_motion]",
        ],
        cwd=tmp_path,
    )
    table = (run_dir / "robustness.csv").read_text()
    for key in ("clean", "brightness_contrast", "noise", "blur", "depth_noise"):
        assert key in table
