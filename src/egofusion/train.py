"""`python train.py`: the main job, as a Hydra app.

The pipeline is a handful of named steps: seed -> data -> model -> trainer -> fit -> test and
evaluate -> log hparams. It returns ``optimized_metric`` (default: the best ``val/loss``) so
that Hydra sweepers (Optuna) can optimise it. A NaN/inf loss stops the run with a clear
message and returns +inf, which is worse than any real value.
"""

from __future__ import annotations

import logging
import math
import os
import sys
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("egofusion.train")

REPO_DIR = Path(__file__).resolve().parents[2]
CONFIG_DIR = str(REPO_DIR / "conf")
METRIC_KEYS = ("t_rel", "r_rel", "ate", "rpe_trans", "rpe_rot")


def model_name(cfg: DictConfig) -> str:
    """The method key of a trained model in metrics.json: ``deepvo`` or ``fusion``."""
    target = str(cfg.fusion.get("_target_", ""))
    return "deepvo" if "deepvo" in target.lower() else "fusion"


def build_datamodule(cfg: DictConfig):
    return hydra.utils.instantiate(cfg.data, _convert_="all")


def build_module(cfg: DictConfig):
    """The LightningModule from the config: fusion network, loss, optimizer, scheduler."""
    from egofusion.training.module import EgomotionModule

    network = hydra.utils.instantiate(cfg.fusion, _convert_="all")
    loss = hydra.utils.instantiate(cfg.loss)
    optimizer = hydra.utils.instantiate(cfg.optimizer)
    scheduler = hydra.utils.instantiate(cfg.scheduler) if cfg.get("scheduler") else None
    return EgomotionModule(
        model=network,
        loss=loss,
        optimizer=optimizer,
        scheduler=scheduler,
        monitor="val/loss",
        aux_loss_weight=float(cfg.get("aux_loss_weight", 0.0)),
        channels_last=bool(cfg.get("channels_last", False)),
        compile=bool(cfg.get("compile", False)),
        config=OmegaConf.to_container(cfg, resolve=True),
    )


def find_last_checkpoint(outputs: Path, exclude: Path | None = None) -> Path | None:
    """The newest ``checkpoints/last.ckpt`` under ``outputs`` (the ``resume=true`` shortcut)."""
    candidates = [
        p
        for p in Path(outputs).glob("**/checkpoints/last.ckpt")
        if exclude is None or exclude.resolve() not in p.resolve().parents
    ]
    return max(candidates, key=lambda p: p.stat().st_mtime) if candidates else None


def _resolve_ckpt(cfg: DictConfig, run_dir: Path) -> str | None:
    if cfg.get("ckpt_path"):
        path = Path(cfg.ckpt_path)
        if not path.is_file():
            raise FileNotFoundError(f"ckpt_path={path} does not exist")
        return str(path)
    if cfg.get("resume"):
        found = find_last_checkpoint(Path("outputs"), exclude=run_dir)
        if found is None:
            log.warning(
                "resume=true but no outputs/**/checkpoints/last.ckpt exists; starting fresh"
            )
            return None
        log.info("Resuming from %s", found)
        return str(found)
    return None


def _build_trainer(cfg: DictConfig, run_dir: Path, extra_callbacks: list | None = None):
    import lightning.pytorch as pl
    from lightning.pytorch.callbacks import ModelCheckpoint, RichProgressBar

    checkpoint = ModelCheckpoint(
        dirpath=run_dir / "checkpoints",
        filename="best",
        monitor="val/loss",
        mode="min",
        save_top_k=1,
        save_last=True,
        auto_insert_metric_name=False,
    )
    callbacks = [checkpoint, RichProgressBar()]
    callbacks += extra_callbacks or []
    logger = hydra.utils.instantiate(cfg.logger) if cfg.get("logger") else False
    trainer = hydra.utils.instantiate(
        cfg.trainer,
        callbacks=callbacks,
        logger=logger,
        default_root_dir=str(run_dir),
        enable_checkpointing=True,
        _convert_="all",
    )
    assert isinstance(trainer, pl.Trainer)
    return trainer, checkpoint


def _tensorboard_writer(trainer) -> Any | None:
    from lightning.pytorch.loggers import TensorBoardLogger

    for lg in trainer.loggers:
        if isinstance(lg, TensorBoardLogger):
            return lg.experiment
    return None


def _baselines(cfg: DictConfig, datamodule) -> dict[str, dict[str, Any]]:
    """Trajectories of the baselines named in ``evaluation.baselines`` per test sequence."""
    from egofusion.evaluation import baselines as bl

    wanted = list(cfg.evaluation.get("baselines", []))
    out: dict[str, dict[str, Any]] = {}
    if "mean_motion" in wanted:
        mean = datamodule.train_target_mean
        out["mean_motion"] = {
            s: bl.mean_motion_trajectory(mean, len(datamodule.test_poses(s)))
            for s in datamodule.test_sequences
        }
    if "kiss_icp" in wanted:
        from egofusion.data.kitti import open_sequence

        out["kiss_icp"] = {}
        for seq in datamodule.test_sequences:
            sequence = open_sequence(datamodule.dataset_root, seq)
            if not sequence.has_velodyne:
                log.warning("kiss_icp: sequence %s has no velodyne scans; skipped", seq)
                continue
            out["kiss_icp"][seq] = bl.kiss_icp_trajectory_cached(sequence, Path(cfg.data.cache_dir))
    return out


def evaluate_and_write(cfg, trainer, module, datamodule, run_dir: Path, ckpt_path: str | None):
    """Test stage: predictions on the test sequences, then every output of the run folder."""
    from egofusion.evaluation.runner import write_evaluation

    trainer.test(module, datamodule=datamodule, ckpt_path=ckpt_path, verbose=False)
    predictions = module.test_predictions()
    gt = {s: datamodule.test_poses(s) for s in predictions}
    writer = _tensorboard_writer(trainer)
    metrics = write_evaluation(
        run_dir,
        gt,
        predictions,
        _baselines(cfg, datamodule),
        model_name=model_name(cfg),
        writer=writer,
        step=trainer.global_step,
    )
    name = model_name(cfg)
    if writer is not None:
        for seq, values in metrics[name].items():
            for key in METRIC_KEYS:
                value = values.get(key)
                if value is not None and math.isfinite(value):
                    writer.add_scalar(f"test/{seq}/{key}", value, trainer.global_step)
        writer.flush()
    return metrics


def _log_run_info(cfg: DictConfig, trainer, run_dir: Path) -> None:
    OmegaConf.save(cfg, run_dir / "config_resolved.yaml", resolve=True)
    writer = _tensorboard_writer(trainer)
    if writer is not None:
        text = OmegaConf.to_yaml(cfg, resolve=True)
        writer.add_text("config", "```yaml\n" + text + "\n```", 0)
        # Fig. 4.1: train and validation loss per epoch on one chart (CUSTOM SCALARS tab).
        writer.add_custom_scalars(
            {
                "loss": {
                    "train vs val per epoch": ["Multiline", ["loss_epoch/train", "loss_epoch/val"]]
                }
            }
        )


def _log_hparams(cfg: DictConfig, trainer, metrics: dict, best_val: float) -> None:
    from lightning.pytorch.loggers import TensorBoardLogger

    flat = {
        "fusion": str(cfg.fusion._target_).rsplit(".", 1)[-1],
        "encoder": str(cfg.encoder.get("name", "")),
        "modalities": ",".join(cfg.data.modalities),
        "optimizer": str(cfg.optimizer._target_).rsplit(".", 1)[-1],
        "lr": float(cfg.optimizer.lr),
        "weight_decay": float(cfg.optimizer.get("weight_decay", 0.0)),
        "batch_size": int(cfg.data.batch_size),
        "w_tr": float(cfg.loss.w_tr),
        "w_rt": float(cfg.loss.w_rt),
        "max_epochs": int(cfg.trainer.max_epochs),
        "seed": int(cfg.seed),
    }
    final = {"hp/val_loss_best": best_val}
    mean = metrics.get(model_name(cfg), {}).get("mean", {})
    for key in METRIC_KEYS:
        if mean.get(key) is not None and math.isfinite(mean[key]):
            final[f"hp/test_{key}"] = float(mean[key])
    for lg in trainer.loggers:
        if isinstance(lg, TensorBoardLogger):
            lg.log_hyperparams(flat, metrics=final)


def _update_latest_link(run_dir: Path) -> None:
    """``outputs/latest`` points at the newest run, as in KISS-ICP's results folder."""
    try:
        link = Path("outputs") / "latest"
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(os.path.relpath(run_dir.resolve(), link.parent.resolve()))
    except OSError:
        pass


def quiet_lightning() -> None:
    """Route Lightning's messages through Hydra's log handlers only (no doubled lines)."""
    import warnings

    for name in ("lightning.pytorch", "lightning.fabric", "lightning_fabric", "pytorch_lightning"):
        logger = logging.getLogger(name)
        logger.handlers.clear()
        logger.propagate = True
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\).*")
    warnings.filterwarnings("ignore", message=r".*does not have many workers.*")


def train(cfg: DictConfig) -> float:
    """Run one training job from a composed config; returns ``optimized_metric``."""
    import lightning.pytorch as pl
    from hydra.core.hydra_config import HydraConfig

    from egofusion.training.module import NonFiniteLossError
    from egofusion.training.pruning import make_pruning_callback

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    quiet_lightning()
    pl.seed_everything(int(cfg.seed), workers=True)
    datamodule = build_datamodule(cfg)
    module = build_module(cfg)
    pruning = make_pruning_callback(monitor=str(cfg.optimized_metric))
    trainer, checkpoint = _build_trainer(cfg, run_dir, [pruning] if pruning else None)
    _log_run_info(cfg, trainer, run_dir)
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=_resolve_ckpt(cfg, run_dir))
    except NonFiniteLossError as err:
        log.error("Stopped: %s", err)
        return math.inf
    best = checkpoint.best_model_score
    best_val = float(best) if best is not None else math.inf
    test_ckpt = (
        "best"
        if cfg.evaluation.get("test_ckpt", "best") == "best" and checkpoint.best_model_path
        else None
    )
    metrics = evaluate_and_write(cfg, trainer, module, datamodule, run_dir, test_ckpt)
    if cfg.get("degrade"):
        from egofusion.evaluation import robustness

        robustness.run(
            cfg,
            trainer,
            module,
            datamodule,
            run_dir,
            list(cfg.degrade),
            metrics,
            model=model_name(cfg),
        )
    _log_hparams(cfg, trainer, metrics, best_val)
    _update_latest_link(run_dir)
    _print_summary(metrics, run_dir)
    return _optimized_value(cfg, trainer, metrics, best_val)


def _optimized_value(cfg: DictConfig, trainer, metrics: dict, best_val: float) -> float:
    key = str(cfg.optimized_metric)
    if key == "val/loss":
        value = best_val
    elif key.startswith("test/"):
        # e.g. test/mean/rpe_trans or test/09/t_rel
        _, seq, metric = key.split("/")
        value = metrics[model_name(cfg)].get(seq, {}).get(metric, math.nan)
    else:
        value = float(trainer.callback_metrics.get(key, math.nan))
    if value is None or not math.isfinite(value):
        return math.inf
    return float(value)


def _print_summary(metrics: dict, run_dir: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"Test metrics (3-DoF), mean over sequences - {run_dir}")
    table.add_column("method")
    for key, unit in zip(METRIC_KEYS, ("%", "deg/100m", "m", "m", "deg"), strict=True):
        table.add_column(f"{key} [{unit}]", justify="right")
    for method, per_seq in metrics.items():
        mean = per_seq.get("mean", {})
        table.add_row(
            method,
            *(
                "nan" if mean.get(k) is None or not math.isfinite(mean[k]) else f"{mean[k]:.4g}"
                for k in METRIC_KEYS
            ),
        )
    Console(file=sys.stderr).print(table)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def main(cfg: DictConfig) -> float:
    return train(cfg)


if __name__ == "__main__":
    main()
