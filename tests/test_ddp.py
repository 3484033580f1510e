"""DDP: `trainer=ddp_cpu` (2 CPU processes over gloo, ddp_spawn) and the `trainer=ddp` config.

The slow test trains the tiny preset for 2 epochs with 2 processes, and once more in one
process with the same global batch (2 per process x 2 = 4), and compares their first-epoch
validation loss and val/score.
"""

from __future__ import annotations

import json
import re

import pytest
import torch

# First-epoch validation metrics of the 2-process run vs the 1-process run, relative. They are
# not equal: DistributedSampler shuffles the training pairs in another order than the single
# process' sampler, and BatchNorm statistics are per process on CPU (SyncBatchNorm is GPU-only).
# Measured here: val/loss 0.4767 vs 0.4702 (1.4 %), val/score 0.6992 vs 0.6944 (0.7 %).
REL_TOLERANCE = 0.05


def _overrides(tiny_overrides, cache_dir, run_dir, batch_size: int) -> list[str]:
    base = [o for o in tiny_overrides(cache_dir, run_dir) if not o.startswith("data.batch_size=")]
    return [*base, f"data.batch_size={batch_size}", "evaluation.baselines=[mean_motion]"]


def _val_history(run_dir):
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    return ckpt["egofusion"]["val_history"]


def test_ddp_configs_compose(compose, tmp_path):
    cfg = compose(["trainer=ddp", "trainer.devices=4", "trainer.num_nodes=2"], output_dir=tmp_path)
    assert cfg.trainer.strategy == "ddp" and cfg.trainer.sync_batchnorm is True
    assert cfg.trainer.precision == "bf16-mixed" and cfg.trainer.accelerator == "gpu"
    assert (cfg.trainer.devices, cfg.trainer.num_nodes) == (4, 2)
    cfg = compose(["trainer=ddp_cpu"], output_dir=tmp_path)
    assert cfg.trainer.strategy == "ddp_spawn" and cfg.trainer.devices == 2
    assert cfg.trainer.accelerator == "cpu"


def test_ddp_cpu_builds_a_two_process_spawn_trainer(compose, tmp_path):
    from lightning.pytorch.strategies import DDPStrategy

    from egofusion import pipeline

    cfg = compose(["trainer=ddp_cpu"], output_dir=tmp_path)
    trainer = pipeline.build_trainer(cfg, tmp_path, callbacks=[], logger=False)
    assert isinstance(trainer.strategy, DDPStrategy)
    assert trainer.strategy._start_method == "spawn"
    assert trainer.world_size == 2


@pytest.mark.slow
def test_ddp_cpu_two_epochs_one_run_folder(tiny_cache_dir, tmp_path, tiny_overrides, run_train):
    ddp_dir = tmp_path / "ddp"
    proc = run_train(
        [*_overrides(tiny_overrides, tiny_cache_dir, ddp_dir, 2), "trainer=ddp_cpu"], cwd=tmp_path
    )
    log = proc.stdout + proc.stderr
    assert "Starting with 2 processes" in log and "distributed_backend=gloo" in log

    # One run folder, holding everything; nothing beside it (no lightning_logs, no second run).
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ddp", "outputs"]
    assert sorted(p.name for p in (tmp_path / "outputs").iterdir()) == ["latest.txt"]
    assert not list(ddp_dir.rglob("lightning_logs")) and not list(ddp_dir.rglob("version_*"))
    # One TensorBoard log folder (the training events of rank 0, the test stage's of the main
    # process, as a single-process run also writes two event files).
    events = list(ddp_dir.rglob("events.out.tfevents.*"))
    assert events and len({e.parent for e in events}) == 1
    # Checkpoints once, from rank 0 (a second writer would leave best-v1.ckpt).
    assert sorted(p.name for p in (ddp_dir / "checkpoints").iterdir()) == ["best.ckpt", "last.ckpt"]
    metrics = json.loads((ddp_dir / "metrics.json").read_text())
    assert metrics["fusion"]["mean"]["rpe_trans"] > 0 and "mean_motion" in metrics
    # The test stage ran once, in the main process, on rank 0's best checkpoint.
    restored = re.findall(r"Restoring states from the checkpoint path at (\S+)", log)
    assert restored == [str(ddp_dir / "checkpoints" / "best.ckpt")]
    # The validation history came back from rank 0 (summary.json, the optimised metric).
    summary = json.loads((ddp_dir / "summary.json").read_text())
    assert summary["best_epoch"] in (0, 1) and summary["value"] == summary["val"]["score"]

    # Same global batch in one process: first-epoch validation loss and score are close.
    single_dir = tmp_path / "single"
    run_train(_overrides(tiny_overrides, tiny_cache_dir, single_dir, 4), cwd=tmp_path)
    ddp_first, single_first = _val_history(ddp_dir)[0], _val_history(single_dir)[0]
    print(f"first-epoch val: ddp_cpu {ddp_first} | single {single_first}")
    for key in ("loss", "score"):
        assert ddp_first[key] == pytest.approx(single_first[key], rel=REL_TOLERANCE), key
