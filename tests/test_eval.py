"""`python eval.py`: a saved checkpoint evaluated on a dataset, and the robustness study."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[1]


def test_eval_checkpoint_with_degradations(tiny_cache_dir, tmp_path, tiny_overrides, run_train):
    train_dir = tmp_path / "train"
    run_train(
        [
            *tiny_overrides(tiny_cache_dir, train_dir),
            "trainer.max_epochs=1",
            "evaluation.baselines=[mean_motion]",
        ],
        cwd=tmp_path,
    )
    eval_dir = tmp_path / "eval"
    overrides = [
        o for o in tiny_overrides(tiny_cache_dir, eval_dir) if not o.startswith("trainer.")
    ]
    import subprocess
    import sys

    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "eval.py"),
            *overrides,
            f"ckpt_path={train_dir / 'checkpoints' / 'last.ckpt'}",
            "degrade=[blur,depth_noise]",
            "evaluation.baselines=[mean_motion]",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-5000:]
    metrics = json.loads((eval_dir / "metrics.json").read_text())
    assert {"fusion", "mean_motion"} <= set(metrics)
    # The clean evaluation of the same checkpoint on the same data reproduces training's test.
    trained = json.loads((train_dir / "metrics.json").read_text())
    assert metrics["fusion"]["09"]["rpe_trans"] == trained["fusion"]["09"]["rpe_trans"]
    table = (eval_dir / "robustness.csv").read_text()
    assert "clean" in table and "blur-1.5-s0" in table and "depth_noise-0.1-s0" in table
    for key in ("blur-1.5-s0", "depth_noise-0.1-s0"):
        assert (eval_dir / "robustness" / key / "metrics.json").is_file()
    assert (eval_dir / "plots" / "robustness_09.png").is_file()
    blurred = json.loads((eval_dir / "robustness" / "blur-1.5-s0" / "metrics.json").read_text())
    # Flow was recomputed from blurred images, so the predictions differ from the clean ones.
    assert blurred["fusion"]["09"]["rpe_trans"] != metrics["fusion"]["09"]["rpe_trans"]
