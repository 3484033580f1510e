"""GPU path: `trainer=gpu` (bf16-mixed) with channels_last. Skipped on machines without CUDA."""

from __future__ import annotations

import json

import pytest
import torch

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")


def test_tiny_run_on_gpu_bf16_channels_last(tiny_cache_dir, tmp_path, tiny_overrides, run_train):
    run_dir = tmp_path / "gpu"
    run_train(
        [
            *tiny_overrides(tiny_cache_dir, run_dir),
            "trainer=gpu",
            "channels_last=true",
            "evaluation.baselines=[mean_motion]",
        ],
        cwd=tmp_path,
    )
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["fusion"]["mean"]["rpe_trans"] > 0
