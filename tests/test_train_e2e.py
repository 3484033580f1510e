"""Config tier: tiny end-to-end runs of `python train.py` (train, validate, test, outputs),
resume from a checkpoint, and bit-identical metrics in deterministic mode."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def tiny_overrides(cache_dir: Path, run_dir: Path) -> list[str]:
    return [
        "data.preset=tiny",
        f"data.cache_dir={cache_dir}",
        "data.batch_size=4",
        "data.num_workers=0",
        "data.persistent_workers=false",
        "trainer.max_epochs=2",
        "trainer.limit_train_batches=2",
        "trainer.limit_val_batches=1",
        "trainer.log_every_n_steps=1",
        f"hydra.run.dir={run_dir}",
    ]


def run_train(overrides: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.run(
        [sys.executable, str(REPO / "train.py"), *overrides],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    return proc


@pytest.fixture(scope="module")
def tiny_run(tiny_cache_dir, tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("e2e")
    run_dir = work / "run"
    run_train(tiny_overrides(tiny_cache_dir, run_dir), cwd=work)
    return run_dir


def test_tiny_run_writes_every_output(tiny_run):
    run = tiny_run
    assert (run / "checkpoints" / "last.ckpt").is_file()
    assert (run / "checkpoints" / "best.ckpt").is_file()
    events = list((run / "tensorboard").glob("events.out.tfevents.*"))
    assert events, "no TensorBoard events"
    metrics = json.loads((run / "metrics.json").read_text())
    assert {"fusion", "mean_motion", "kiss_icp"} <= set(metrics)
    for method in ("fusion", "mean_motion"):
        assert {"09", "10", "mean"} <= set(metrics[method])
        assert {"t_rel", "r_rel", "ate", "rpe_trans", "rpe_rot"} <= set(metrics[method]["09"])
        assert metrics[method]["09"]["rpe_trans"] > 0
    for seq in ("09", "10"):
        rows = (run / "predictions" / f"{seq}.txt").read_text().splitlines()
        assert len(rows) == 10 and all(len(r.split()) == 12 for r in rows)
        assert (run / "plots" / f"trajectory_{seq}.png").is_file()
        assert (run / "plots" / f"rpe_{seq}.png").is_file()
    assert (run / "plots" / "boxplots.png").is_file()
    assert (run / "comparison.md").is_file() and (run / "comparison.csv").is_file()
    assert (run / "config_resolved.yaml").is_file()


def test_checkpoint_carries_the_resolved_config(tiny_run):
    import torch

    ckpt = torch.load(
        tiny_run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False
    )
    assert ckpt["egofusion_config"]["data"]["preset"] == "tiny"
    assert ckpt["egofusion_config"]["optimizer"]["lr"] == pytest.approx(1e-4)


def test_resume_continues_epochs_optimizer_and_scheduler(tiny_run, tiny_cache_dir, tmp_path):
    import torch

    first = torch.load(
        tiny_run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False
    )
    run_dir = tmp_path / "resumed"
    overrides = tiny_overrides(tiny_cache_dir, run_dir)
    overrides = [o for o in overrides if not o.startswith("trainer.max_epochs")]
    ckpt_path = tiny_run / "checkpoints" / "last.ckpt"
    run_train([*overrides, "trainer.max_epochs=3", f"ckpt_path={ckpt_path}"], cwd=tmp_path)
    resumed = torch.load(
        run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False
    )
    assert first["epoch"] == 1 and resumed["epoch"] == 2
    assert resumed["global_step"] == first["global_step"] + 2
    step_first = first["optimizer_states"][0]["state"][0]["step"]
    step_resumed = resumed["optimizer_states"][0]["state"][0]["step"]
    assert float(step_resumed) == float(step_first) + 2  # AdamW moments carried on
    sched = resumed["egofusion_scheduler"]
    assert (
        sched["patience"] == 5
        and sched["last_epoch"] == first["egofusion_scheduler"]["last_epoch"] + 1
    )


def test_same_seed_deterministic_mode_gives_identical_metrics(tiny_cache_dir, tmp_path):
    results = []
    for name in ("a", "b"):
        run_dir = tmp_path / name
        run_train(
            [
                *tiny_overrides(tiny_cache_dir, run_dir),
                "trainer.deterministic=true",
                "seed=7",
                "evaluation.baselines=[mean_motion]",
                "data.num_workers=1",
            ],
            cwd=tmp_path,
        )
        results.append((run_dir / "metrics.json").read_text())
    assert results[0] == results[1]


def test_nan_loss_stops_with_a_clear_message(tiny_cache_dir, tmp_path):
    run_dir = tmp_path / "nan"
    proc = run_train([*tiny_overrides(tiny_cache_dir, run_dir), "loss.w_tr=nan"], cwd=tmp_path)
    log = (run_dir / "train.log").read_text() + proc.stderr
    assert "Stopped: train loss became nan" in log
    assert not (run_dir / "metrics.json").exists()


def test_main_returns_inf_for_a_non_finite_loss(tiny_cache_dir, tmp_path):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from egofusion.train import CONFIG_DIR, train

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[o for o in tiny_overrides(tiny_cache_dir, tmp_path) if "hydra." not in o]
            + ["loss.w_tr=nan", "encoder=test_tiny"],
            return_hydra_config=True,
        )
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(tmp_path)
    HydraConfig.instance().set_config(cfg)
    assert train(cfg) == float("inf")
