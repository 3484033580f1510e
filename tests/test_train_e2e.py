"""Config tier: tiny end-to-end runs of `python train.py` (train, validate, test, outputs),
resume from a checkpoint, and bit-identical metrics in deterministic mode."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.e2e


def test_tiny_run_writes_every_output(tiny_run):
    run = tiny_run
    assert (run / "checkpoints" / "last.ckpt").is_file()
    assert (run / "checkpoints" / "best.ckpt").is_file()
    events = list(run.glob("events.out.tfevents.*"))  # one TensorBoard run per run folder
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
    block = ckpt["egofusion"]
    assert block["config"]["data"]["preset"] == "tiny"
    assert block["config"]["optimizer"]["lr"] == pytest.approx(1e-4)
    assert block["val_history"] and "score" in block["val_history"][-1]


def test_summary_json_names_the_optimized_metric_and_best_epoch(tiny_run):
    summary = json.loads((tiny_run / "summary.json").read_text())
    assert summary["optimized_metric"] == "val/score"
    assert summary["best_epoch"] in (0, 1)
    val = summary["val"]
    assert val["score"] == pytest.approx(val["rpe_trans"] + val["rpe_rot"])
    assert summary["value"] == pytest.approx(val["score"])


def test_run_records_its_provenance(tiny_run, tiny_world):
    """Commit, command, config hash, the data's content digest, machine, versions, times
    (issue 26 item 1), in provenance.json and summary.json, with no machine's folders."""
    from egofusion.provenance import content_digest

    block = json.loads((tiny_run / "provenance.json").read_text())
    assert json.loads((tiny_run / "summary.json").read_text())["provenance"] == block
    assert block["command"].startswith("python train.py") and block["overrides"]
    assert len(block["config_hash"]) == 16 and block["wall_s"] > 0
    assert block["machine"]["cpu_model"] and block["versions"]["torch"]
    digest = block["data_digest"]
    seqs = digest["sequences"]
    assert {"09", "10"} <= set(seqs) and digest["files"] > 0
    # The digest is the content of the world's files: the same world, hashed again, agrees.
    world = next(p for p in tiny_world.rglob("sequences") if p.is_dir()).parent
    assert content_digest(world, seqs)["sha256"] == digest["sha256"]
    tested = json.loads((tiny_run / "summary.json").read_text())["tested_checkpoint"]
    assert tested == "checkpoints/best.ckpt"  # inside the run folder, not the machine's path


def test_summary_json_with_test_ckpt_last_describes_the_last_epoch(
    tiny_cache_dir, tmp_path, tiny_overrides, compose, monkeypatch
):
    """With evaluation.test_ckpt=last the test uses the last epoch's weights: summary.json
    names that epoch and holds its validation figures (as last.ckpt's history records them)."""
    import torch

    from egofusion.train import train

    monkeypatch.chdir(tmp_path)  # outputs/latest.txt
    run_dir = tmp_path
    cfg = compose(
        [o for o in tiny_overrides(tiny_cache_dir, run_dir) if "hydra." not in o]
        + ["evaluation.test_ckpt=last", "encoder=test_tiny", "evaluation.baselines=[mean_motion]"],
        output_dir=run_dir,
    )
    train(cfg)
    summary = json.loads((run_dir / "summary.json").read_text())
    last = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    final = last["egofusion"]["val_history"][-1]
    assert summary["tested_epoch"] == final["epoch"] == 1
    assert summary["tested_checkpoint"] is None  # the weights fit ended with
    assert summary["val"] == {k: pytest.approx(final[k]) for k in ("rpe_trans", "rpe_rot", "score")}


def test_best_checkpoint_is_weights_only_and_last_is_full(tiny_run):
    import torch

    best = torch.load(
        tiny_run / "checkpoints" / "best.ckpt", map_location="cpu", weights_only=False
    )
    last = torch.load(
        tiny_run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False
    )
    assert "optimizer_states" not in best and "optimizer_states" in last
    assert best["egofusion"]["config"]["data"]["preset"] == "tiny"


def test_resume_continues_epochs_optimizer_and_scheduler(
    tiny_run, tiny_cache_dir, tmp_path, tiny_overrides, compose, monkeypatch
):
    import torch

    from egofusion.train import train

    first = torch.load(
        tiny_run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False
    )
    monkeypatch.chdir(tmp_path)  # outputs/latest.txt
    run_dir = tmp_path / "resumed"
    run_dir.mkdir()
    overrides = tiny_overrides(tiny_cache_dir, run_dir)
    overrides = [o for o in overrides if not o.startswith(("trainer.max_epochs", "hydra."))]
    ckpt_path = tiny_run / "checkpoints" / "last.ckpt"
    train(
        compose([*overrides, "trainer.max_epochs=3", f"ckpt_path={ckpt_path}"], output_dir=run_dir)
    )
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


@pytest.mark.slow  # among the longest of the default tier (--durations)
def test_same_seed_deterministic_mode_gives_identical_metrics(
    tiny_cache_dir, tmp_path, tiny_overrides, run_train
):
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


def test_a_non_finite_loss_stops_with_a_clear_message_and_returns_inf(
    tiny_cache_dir, tmp_path, tiny_overrides, compose, caplog, monkeypatch
):
    """In process (the app's own code path, without a second interpreter's imports): the run
    stops at the first NaN loss, says so, returns +inf for sweepers and writes no metrics."""
    from egofusion.train import train

    monkeypatch.chdir(tmp_path)
    cfg = compose(
        [o for o in tiny_overrides(tiny_cache_dir, tmp_path) if "hydra." not in o]
        + ["loss.w_tr=nan", "encoder=test_tiny"],
        output_dir=tmp_path,
    )
    with caplog.at_level("ERROR", logger="egofusion.train"):
        assert train(cfg) == float("inf")
    assert "Stopped: train loss became nan" in caplog.text
    assert not (tmp_path / "metrics.json").exists()


@pytest.mark.slow  # among the longest of the default tier (--durations)
def test_fast_dev_run_completes_and_evaluates_what_was_predicted(
    tiny_cache_dir, tmp_path, tiny_overrides, run_train
):
    run_dir = tmp_path / "fdr"
    proc = run_train(
        [
            *tiny_overrides(tiny_cache_dir, run_dir),
            "++trainer.fast_dev_run=true",
            "encoder=test_tiny",
            "evaluation.baselines=[mean_motion,kiss_icp]",
        ],
        cwd=tmp_path,
    )
    assert "truncated test batches" in proc.stderr + (run_dir / "train.log").read_text()


@pytest.mark.slow  # among the longest of the default tier (--durations)
def test_max_frames_per_sequence_caps_the_baselines_too(
    tiny_cache_dir, tmp_path, tiny_overrides, run_train
):
    run_dir = tmp_path / "capped"
    run_train(
        [
            *tiny_overrides(tiny_cache_dir, run_dir),
            "data.max_frames_per_sequence=6",
            "encoder=test_tiny",
            "trainer.max_epochs=1",
        ],
        cwd=tmp_path,
    )
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert {"fusion", "mean_motion", "kiss_icp"} <= set(metrics)
    rows = (run_dir / "predictions" / "09.txt").read_text().splitlines()
    assert len(rows) == 6
    # KISS-ICP registered 6 scans, not the whole sequence truncated afterwards: its cache entry
    # for sequence 09 (written by the registration itself) records how many frames it was given.
    runs = [
        json.loads(p.read_text())
        for p in (tiny_cache_dir / "baselines" / "kiss_icp").glob("09-*.json")
    ]
    assert 6 in [r["frames"] for r in runs], runs
    capped = next(
        p
        for p in (tiny_cache_dir / "baselines" / "kiss_icp").glob("09-*.json")
        if json.loads(p.read_text())["frames"] == 6
    )
    assert len(capped.with_suffix(".txt").read_text().splitlines()) == 6


def test_a_model_trained_briefly_beats_mean_motion_on_its_training_frames(tiny_cache_dir, tmp_path):
    """Fails if the model does not learn: a short fit on the tiny world's sequence 00 must
    predict those training pairs clearly better than the mean motion does."""
    import lightning.pytorch as pl
    import numpy as np
    import torch

    from egofusion.data.datamodule import EgoMotionDataModule
    from egofusion.models.encoders import build_encoder
    from egofusion.models.fusion import IntermediateFusion
    from egofusion.models.heads import PerDofHeads
    from egofusion.models.loss import PoseLoss
    from egofusion.training.module import EgomotionModule, pose_errors

    pl.seed_everything(0, workers=True, verbose=False)
    dm = EgoMotionDataModule(
        source="synthetic",
        preset="tiny",
        cache_dir=str(tiny_cache_dir),
        train_sequences=["00", "01"],
        test_sequences=["09"],
        batch_size=4,
        progress=False,
        color_jitter={},
    )
    dm.setup("fit")
    network = IntermediateFusion(
        modalities=["rgb", "flow", "depth"],
        encoder=lambda in_channels: build_encoder("small_cnn", in_channels=in_channels),
        head=lambda in_features: PerDofHeads(in_features, hidden=(64,), dropout=0.0),
    )
    module = EgomotionModule(
        model=network,
        loss=PoseLoss(w_tr=1.0, w_rt=10.0),
        optimizer=lambda params: torch.optim.AdamW(params, lr=3e-3),
    )
    trainer = pl.Trainer(
        # 40 epochs (160 steps): the tiny world's corner braking (issue 23) made its 14
        # training pairs more varied; 20 epochs reached 0.55 of the mean-motion error there,
        # 40 reach 0.36 (0.27 on the world before), so the 0.5 bar tests learning, not luck.
        max_epochs=40,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
    )
    trainer.fit(module, train_dataloaders=dm.train_dataloader())
    module.eval()
    errors, baseline = [], []
    mean = torch.as_tensor(dm.train_target_mean, dtype=torch.float32)
    with torch.no_grad():
        for batch in dm._loader(dm.train_dataset, shuffle=False):
            pred = module(batch).pose
            errors.append(pose_errors(pred, batch["target"])[0])
            baseline.append(pose_errors(mean.expand_as(batch["target"]), batch["target"])[0])
    model_err = float(torch.cat(errors).mean())
    mean_err = float(torch.cat(baseline).mean())
    assert np.isfinite(model_err) and model_err < 0.5 * mean_err, (model_err, mean_err)


def test_bf16_mixed_trains_on_cpu(tiny_cache_dir, tmp_path, tiny_overrides, compose, monkeypatch):
    from egofusion.train import train

    monkeypatch.chdir(tmp_path)  # outputs/latest.txt
    cfg = compose(
        [o for o in tiny_overrides(tiny_cache_dir, tmp_path) if "hydra." not in o]
        + [
            "trainer.precision=bf16-mixed",
            "encoder=test_tiny",
            "trainer.max_epochs=1",
            "evaluation.baselines=[mean_motion]",
        ],
        output_dir=tmp_path,
    )
    value = train(cfg)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert 0 < summary["value"] == value < float("inf")


def test_precision_auto_picks_bf16_only_with_native_support(monkeypatch):
    from omegaconf import OmegaConf

    from egofusion.pipeline.builders import resolve_precision
    from egofusion.training import precision

    cfg = OmegaConf.create({"trainer": {"precision": "auto"}})
    monkeypatch.setattr(precision, "cpu_supports_bf16", lambda: True)
    assert resolve_precision(cfg) == "bf16-mixed"
    monkeypatch.setattr(precision, "cpu_supports_bf16", lambda: False)
    assert resolve_precision(cfg) == "32-true"
    assert resolve_precision(OmegaConf.create({"trainer": {"precision": "32-true"}})) is None
