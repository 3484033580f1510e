"""`python train.py`: the main job, as a Hydra app.

Ten named steps (see ``train``), each a call into ``egofusion.pipeline`` (one module per stage). It returns
``optimized_metric`` (default ``val/score``, see ``egofusion.constants``) so that Hydra
sweepers (Optuna) can optimise it. A NaN/inf loss stops the run with a clear message and
returns +inf, which is worse than any real value.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import hydra
from lightning.fabric.utilities.rank_zero import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from egofusion import pipeline
from egofusion.config_path import CONFIG_DIR

log = logging.getLogger("egofusion.train")

__all__ = ["main", "train"]


def train(cfg: DictConfig) -> float:
    """Run one training job from a composed config; returns ``optimized_metric``."""
    from egofusion.training.module import NonFiniteLossError
    from egofusion.training.pruning import check_pruned, make_pruning_callback

    started = time.time()
    run_dir = _run_dir()
    pipeline.validate_config(cfg)
    pipeline.configure_runtime(cfg)
    if rank_zero_only.rank == 0:  # every rank of a SLURM/torchrun DDP job runs this script
        OmegaConf.save(cfg, run_dir / "config_resolved.yaml", resolve=True)
    datamodule = pipeline.build_datamodule(cfg)
    module = pipeline.build_module(cfg)
    pipeline.configure_branch_threads(cfg, module.model)
    ckpt_path = pipeline.resolve_checkpoint(cfg, run_dir)
    pruning = make_pruning_callback(monitor=str(cfg.optimized_metric))
    # The carrier brings the validation history back from a spawned rank 0 (ddp_spawn).
    extra = [pipeline.ValidationHistoryCarrier(), *([pruning] if pruning else [])]
    callbacks = pipeline.build_callbacks(cfg, extra=extra)
    trainer = pipeline.build_trainer(cfg, run_dir, callbacks, pipeline.build_logger(cfg))
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    except NonFiniteLossError as err:
        log.error("Stopped: %s", err)
        return math.inf
    check_pruned(pruning)  # under DDP the callback only stops fit; this raises TrialPruned
    if not trainer.is_global_zero:
        return math.inf  # rank 0 tests and writes the outputs
    metrics, tested = _test(cfg, trainer, module, datamodule, run_dir)
    value = pipeline.optimized_value(str(cfg.optimized_metric), module, metrics)
    provenance = pipeline.run_provenance(cfg, datamodule, started)
    pipeline.write_summary(run_dir, str(cfg.optimized_metric), value, module, tested, provenance)
    pipeline.log_hparams(cfg, trainer, module, metrics)
    pipeline.record_latest(run_dir)
    pipeline.print_summary(metrics, run_dir)
    return value


def _run_dir() -> Path:
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def _test(cfg: DictConfig, trainer, module, datamodule, run_dir: Path) -> tuple[dict, dict]:
    """Test stage on the best (or last) weights, then the robustness study if asked.

    Returns the metrics and which checkpoint was tested (``pipeline.tested_checkpoint``).
    """
    checkpoint = pipeline.best_checkpoint(trainer)
    use_best = cfg.evaluation.get("test_ckpt", "best") == "best"
    has_best = checkpoint is not None and bool(checkpoint.best_model_path)
    ckpt = checkpoint.best_model_path if use_best and has_best else None
    tester = pipeline.test_trainer(cfg, trainer, run_dir)
    metrics = pipeline.test_and_evaluate(
        tester,
        module,
        datamodule,
        run_dir,
        baselines=list(cfg.evaluation.get("baselines", [])),
        cache_dir=Path(cfg.data.cache_dir),
        ckpt_path=ckpt,
        rotation_angle=str(cfg.evaluation.get("rotation_angle", "atan2")),
    )
    if cfg.get("degrade") and metrics:
        pipeline.robustness(cfg, tester, module, datamodule, run_dir, metrics)
    return metrics, pipeline.tested_checkpoint(trainer, module, ckpt)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def main(cfg: DictConfig) -> float:
    return train(cfg)


if __name__ == "__main__":
    main()
