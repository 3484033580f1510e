"""The stages both entry points run: build, fit, test and evaluate, baselines, summaries.

``train.py`` (``egofusion.train``) and ``eval.py`` (``egofusion.eval``) are a few named calls
into this module. It is the entry points' shared half: it turns the composed Hydra config into
objects (``hydra.utils.instantiate``) and runs the stages; everything below it (data, models,
training, evaluation, metrics) takes typed arguments and knows nothing of Hydra.

Only rank 0 of a multi-process run tests, runs baselines and writes outputs; the test stage runs
on one device, so every test frame is predicted exactly once.
"""

from __future__ import annotations

import logging
import math
import os
import re
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from egofusion.constants import (
    BASELINES,
    METRIC_KEYS,
    METRIC_UNITS,
    MODEL_FUSION,
    MONITOR,
)
from egofusion.evaluation.runner import write_evaluation, write_json_atomic

log = logging.getLogger("egofusion")

__all__ = [
    "BASELINE_RUNNERS",
    "RunResult",
    "build_callbacks",
    "build_datamodule",
    "build_logger",
    "build_module",
    "build_trainer",
    "configure_runtime",
    "method_name",
    "run_baselines",
    "test_and_evaluate",
    "validate_config",
    "write_summary",
]


# --------------------------------------------------------------------------- runtime


def quiet_lightning() -> None:
    """One line per message: Lightning's records go through the root (Hydra's) handlers only.

    Lightning attaches its own stream handler to ``lightning.pytorch`` and
    ``lightning.fabric``; with propagation on as well, every line appeared twice. Its tips
    (litlogger) and the warnings that don't concern a user of this project are dropped, and
    Python warnings become one-line log records.
    """
    for name in (
        "lightning",
        "lightning.pytorch",
        "lightning.fabric",
        "lightning_fabric",
        "pytorch_lightning",
    ):
        logger = logging.getLogger(name)
        for handler in list(logger.handlers):
            logger.removeHandler(handler)
        logger.propagate = True
    for name in (
        "lightning.pytorch.utilities.rank_zero",
        "lightning.fabric.utilities.rank_zero",
    ):
        logging.getLogger(name).addFilter(_drop_tips)
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\).*")
    warnings.filterwarnings("ignore", message=r".*does not have many workers.*")
    warnings.filterwarnings("ignore", message=r".*litlogger.*")
    warnings.showwarning = _warning_as_log_line


# Lightning's lines that say nothing to a user of this project: its advertising tips
# (litlogger) and the accelerators a CPU or GPU machine lacks ("TPU available: False, ...").
_NOISE = re.compile(r"litlogger|💡|^Tip:|^(TPU|HPU|IPU|MPS) available: False")


def _drop_tips(record: logging.LogRecord) -> bool:
    """A ``logging`` filter: False for the lines of ``_NOISE``."""
    return _NOISE.search(record.getMessage()) is None


def _warning_as_log_line(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning``: one log line (first line of the message, category, file:line),
    once per message and place. Python's own once-per-place registry is reset whenever a
    library enters ``warnings.catch_warnings`` (Lightning, matplotlib), so it repeated them."""
    where = f"{Path(filename).parent.name}/{Path(filename).name}:{lineno}"
    text = str(message).strip().splitlines()[0] if str(message).strip() else category.__name__
    key = (text, category.__name__, where)
    if key in _WARNED:
        return
    _WARNED.add(key)
    logging.getLogger("egofusion.warnings").warning("%s (%s, %s)", text, category.__name__, where)


_WARNED: set[tuple[str, str, str]] = set()


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def parallel_jobs(cfg: DictConfig) -> int:
    """How many jobs of this sweep run at once on this machine (launcher n_jobs, else 1)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        launcher = HydraConfig.get().launcher
        return max(1, int(launcher.get("n_jobs", 1) or 1))
    except Exception:  # noqa: BLE001 - no Hydra context, or a launcher without n_jobs
        return 1


def launcher_cpus_per_task() -> int | None:
    """``hydra.launcher.cpus_per_task`` of a submitit launcher, when set."""
    try:
        from hydra.core.hydra_config import HydraConfig

        value = HydraConfig.get().launcher.get("cpus_per_task")
        return int(value) if value else None
    except Exception:  # noqa: BLE001 - no Hydra context, or another launcher
        return None


def resolve_threads(cfg: DictConfig) -> int:
    """``threads``: an int, or ``auto``: OMP_NUM_THREADS if set, else the submitit launcher's
    ``cpus_per_task``, else the cores this process may use divided by the jobs that run at
    once (the joblib launcher's ``n_jobs``), so parallel jobs don't oversubscribe the CPU."""
    value = cfg.get("threads", "auto")
    if value not in (None, "auto"):
        return max(1, int(value))
    if os.environ.get("OMP_NUM_THREADS"):
        return max(1, int(os.environ["OMP_NUM_THREADS"]))
    cpus = launcher_cpus_per_task()
    if cpus is not None:
        return max(1, min(cpus, available_cores()))
    return max(1, available_cores() // parallel_jobs(cfg))


def configure_runtime(cfg: DictConfig) -> None:
    """Quiet logs, threads per job (torch, OpenCV) and seeds, before anything is built."""
    import cv2
    import lightning.pytorch as pl
    import torch

    quiet_lightning()
    threads = resolve_threads(cfg)
    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    log.info("Threads: %d (torch, OpenCV; `threads=N` to change)", threads)
    pl.seed_everything(int(cfg.seed), workers=True, verbose=False)


def validate_config(cfg: DictConfig) -> None:
    """Check the values that would otherwise fail deep inside Lightning; one line each."""
    try:
        int(cfg.seed)
    except (TypeError, ValueError):
        raise ValueError(f"seed={cfg.seed!r}: expected an integer") from None
    lr = cfg.optimizer.get("lr")
    if lr is not None:
        try:
            lr_value = float(lr)
        except (TypeError, ValueError):
            raise ValueError(f"optimizer.lr={lr!r}: expected a positive number") from None
        if not math.isfinite(lr_value) or lr_value <= 0:
            raise ValueError(f"optimizer.lr={lr}: expected a positive, finite number")
    epochs = cfg.trainer.get("max_epochs")
    if epochs is not None and int(epochs) == 0:
        log.warning(
            "trainer.max_epochs=0: nothing is trained; the test stage evaluates the "
            "untrained network"
        )
    val_fraction = cfg.data.get("val_fraction")
    if val_fraction is not None and not 0.0 < float(val_fraction) < 1.0:
        raise ValueError(f"data.val_fraction={val_fraction}: expected a fraction in (0, 1)")


# --------------------------------------------------------------------------- building


def method_name(network: Any) -> str:
    """The key of a trained network in metrics.json (a class attribute of the network)."""
    return str(getattr(network, "method_name", MODEL_FUSION))


def build_datamodule(cfg: DictConfig, **overrides: Any):
    """The data module of ``cfg.data``; ``overrides`` are typed constructor arguments.

    Built through a partial so that typed objects (a ``Degradation``, normalisation arrays)
    reach the constructor as they are; Hydra would turn them into config nodes.
    """
    factory = hydra.utils.instantiate(cfg.data, _convert_="all", _partial_=True)
    return factory(**overrides)


def build_network(cfg: DictConfig):
    return hydra.utils.instantiate(cfg.fusion, _convert_="all")


def build_module(cfg: DictConfig, network: Any | None = None):
    """The LightningModule: fusion network, loss, optimizer, scheduler."""
    from egofusion.training.module import EgomotionModule

    return EgomotionModule(
        model=network if network is not None else build_network(cfg),
        loss=hydra.utils.instantiate(cfg.loss),
        optimizer=hydra.utils.instantiate(cfg.optimizer),
        scheduler=hydra.utils.instantiate(cfg.scheduler) if cfg.get("scheduler") else None,
        aux_loss_weight=float(cfg.get("aux_loss_weight", 0.0)),
        channels_last=bool(cfg.get("channels_last", False)),
        compile=bool(cfg.get("compile", False)),
        config=OmegaConf.to_container(cfg, resolve=True),
    )


def _is_multirun() -> bool:
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except Exception:  # noqa: BLE001 - outside Hydra
        return False


def build_callbacks(cfg: DictConfig, extra: Sequence[Any] = ()) -> list[Any]:
    """Every callback of the ``callbacks`` group, plus ``extra`` (the pruning callback).

    ``save_last``: ``auto`` keeps ``last.ckpt`` (full state, for resume) in single runs and
    drops it in multiruns and sweeps, whose jobs are rarely resumed and would fill a disk.
    """
    nodes = dict(cfg.get("callbacks") or {})
    save_last = cfg.get("save_last", "auto")
    keep_last = (not _is_multirun()) if save_last == "auto" else bool(save_last)
    if not keep_last:
        nodes.pop("last_checkpoint", None)
    callbacks = [
        hydra.utils.instantiate(node, _convert_="all")
        for name, node in nodes.items()
        if node is not None and node.get("_target_")
    ]
    return callbacks + list(extra)


def build_logger(cfg: DictConfig):
    return hydra.utils.instantiate(cfg.logger) if cfg.get("logger") else False


def build_trainer(cfg: DictConfig, run_dir: Path, callbacks: list[Any], logger: Any, **overrides):
    """``cfg.trainer`` with the run's callbacks, logger and atomic checkpoint writes."""
    from egofusion.training.checkpoint import AtomicCheckpointIO

    kwargs: dict[str, Any] = dict(
        callbacks=callbacks,
        logger=logger,
        default_root_dir=str(run_dir),
        enable_checkpointing=any(_is_checkpoint(c) for c in callbacks),
        plugins=[AtomicCheckpointIO()],
    )
    kwargs.update(overrides)
    precision = _resolve_precision(cfg)
    if precision is not None:
        kwargs["precision"] = precision
    return hydra.utils.instantiate(cfg.trainer, **kwargs, _convert_="all")


def _resolve_precision(cfg: DictConfig) -> str | None:
    """``trainer.precision=auto``: bf16-mixed on CPUs with native bf16 (AMX/AVX-512 BF16)."""
    if str(cfg.trainer.get("precision", "")) != "auto":
        return None
    from egofusion.training.precision import cpu_supports_bf16

    choice = "bf16-mixed" if cpu_supports_bf16() else "32-true"
    log.info("trainer.precision=auto -> %s", choice)
    return choice


def _is_checkpoint(callback: Any) -> bool:
    from lightning.pytorch.callbacks import ModelCheckpoint

    return isinstance(callback, ModelCheckpoint)


def best_checkpoint(trainer) -> Any | None:
    """The callback that tracks the monitored metric (``callbacks.model_checkpoint``)."""
    for cb in trainer.callbacks:
        if _is_checkpoint(cb) and cb.monitor is not None:
            return cb
    return None


def test_trainer(cfg: DictConfig, trainer, run_dir: Path):
    """A one-device trainer for the test stage of a multi-process fit (same logger).

    After ``ddp_spawn``/``ddp_fork`` this runs in the launching process, which gets rank 0's
    weights and ``trainer.checkpoint_callback.best_model_path`` back from Lightning but not the
    module's Python state: the validation history (summary.json, the optimised metric) is read
    back from rank 0's newest checkpoint in the run's checkpoint folder.
    """
    if trainer.world_size == 1:
        return trainer
    import lightning.pytorch as pl

    from egofusion.training.checkpoint import AtomicCheckpointIO, CheckpointError, load_checkpoint
    from egofusion.training.module import CHECKPOINT_KEY

    module = trainer.lightning_module
    if module is not None and not getattr(module, "val_history", None):
        files = {
            path
            for cb in trainer.checkpoint_callbacks
            if cb.dirpath and Path(cb.dirpath).is_dir()
            for path in Path(cb.dirpath).glob("*.ckpt")
        }
        for path in sorted(files, key=lambda p: p.stat().st_mtime, reverse=True):
            try:
                block = load_checkpoint(path, mmap=True).get(CHECKPOINT_KEY) or {}
            except CheckpointError as err:
                log.warning("validation history: %s", err)
                continue
            module.val_history = list(block.get("val_history", []))
            break
    return pl.Trainer(
        accelerator=cfg.trainer.accelerator,
        devices=1,
        num_nodes=1,
        precision=trainer.precision,
        logger=trainer.loggers or False,
        enable_checkpointing=False,
        default_root_dir=str(run_dir),
        enable_progress_bar=True,
        # Reads egofusion's checkpoints (their egofusion block holds numpy scalars).
        plugins=[AtomicCheckpointIO()],
    )


# --------------------------------------------------------------------------- checkpoints


def find_last_checkpoint(
    outputs: Path, exclude: Path | None = None, config: Mapping[str, Any] | None = None
) -> Path | None:
    """The newest compatible ``checkpoints/last.ckpt`` under ``outputs`` (``resume=true``).

    With ``config``, checkpoints of another model (encoder, fusion, modalities) are skipped,
    each with a line that says why.
    """
    from egofusion.training.checkpoint import (
        CheckpointError,
        checkpoint_config,
        incompatibilities,
        load_checkpoint,
    )

    candidates = sorted(
        (
            p
            for p in Path(outputs).glob("**/checkpoints/last.ckpt")
            if exclude is None or exclude.resolve() not in p.resolve().parents
        ),
        key=lambda p: p.stat().st_mtime,
        reverse=True,
    )
    for path in candidates:
        if config is None:
            return path
        try:
            saved = checkpoint_config(load_checkpoint(path, mmap=True)) or {}
        except CheckpointError as err:
            log.warning("resume: skipped %s", err)
            continue
        reasons = incompatibilities(saved, config)
        if not reasons:
            return path
        log.warning("resume: skipped %s (another model: %s)", path, "; ".join(reasons))
    return None


def resolve_checkpoint(cfg: DictConfig, run_dir: Path) -> str | None:
    """The checkpoint ``fit`` continues from: ``ckpt_path``, or the newest for ``resume``."""
    from egofusion.training.checkpoint import (
        CheckpointError,
        checkpoint_config,
        incompatibilities,
        load_checkpoint,
    )

    current = OmegaConf.to_container(cfg, resolve=True)
    if cfg.get("ckpt_path"):
        path = Path(cfg.ckpt_path)
        reasons = incompatibilities(checkpoint_config(load_checkpoint(path, mmap=True)), current)
        if reasons:
            raise CheckpointError(
                f"ckpt_path={path} holds another model: " + "; ".join(reasons)
            )
        return str(path)
    if cfg.get("resume"):
        found = find_last_checkpoint(Path("outputs"), exclude=run_dir, config=current)
        if found is None:
            log.warning(
                "resume=true but no compatible outputs/**/checkpoints/last.ckpt exists; "
                "starting fresh"
            )
            return None
        log.info("Resuming from %s", found)
        return str(found)
    return None


# --------------------------------------------------------------------------- baselines


def _mean_motion(datamodule, cache_dir: Path) -> dict[str, np.ndarray]:
    from egofusion.evaluation.baselines import mean_motion_trajectory

    mean = datamodule.train_target_mean
    return {s: mean_motion_trajectory(mean, _frames(datamodule, s)) for s in datamodule.test_sequences}


def _kiss_icp(datamodule, cache_dir: Path) -> dict[str, np.ndarray]:
    from egofusion.data.kitti import open_sequence
    from egofusion.evaluation.baselines import kiss_icp_trajectory_cached

    out = {}
    for seq in datamodule.test_sequences:
        sequence = open_sequence(datamodule.dataset_root, seq, require_poses=False)
        if not sequence.has_velodyne:
            log.warning("kiss_icp: sequence %s has no velodyne scans; skipped", seq)
            continue
        # Capped like the ground truth (data.max_frames_per_sequence).
        out[seq] = kiss_icp_trajectory_cached(sequence, Path(cache_dir))[: _frames(datamodule, seq)]
    return out


def _frames(datamodule, seq: str) -> int:
    """Frames of a test sequence that the run uses (capped by max_frames_per_sequence)."""
    if hasattr(datamodule, "frames_used"):
        return int(datamodule.frames_used(seq))
    return len(datamodule.test_poses(seq))


# name -> runner(datamodule, cache_dir) -> {sequence: (N, 4, 4) trajectory}
BASELINE_RUNNERS: dict[str, Callable[[Any, Path], dict[str, np.ndarray]]] = {
    "mean_motion": _mean_motion,
    "kiss_icp": _kiss_icp,
}
assert set(BASELINE_RUNNERS) == set(BASELINES)


def run_baselines(names: Sequence[str], datamodule, cache_dir: Path) -> dict[str, dict]:
    """Trajectories of the named baselines on every test sequence."""
    unknown = [n for n in names if n not in BASELINE_RUNNERS]
    if unknown:
        raise ValueError(
            f"evaluation.baselines: unknown {unknown}; choose from {sorted(BASELINE_RUNNERS)}"
        )
    return {name: BASELINE_RUNNERS[name](datamodule, cache_dir) for name in names}


# --------------------------------------------------------------------------- test stage


def tensorboard_writer(trainer) -> Any | None:
    """The ``SummaryWriter`` of the trainer's TensorBoard logger, or None without one."""
    logger = _tensorboard_logger(trainer)
    return None if logger is None else logger.experiment


def _tensorboard_logger(trainer) -> Any | None:
    from lightning.pytorch.loggers import TensorBoardLogger

    for lg in trainer.loggers:
        if isinstance(lg, TensorBoardLogger):
            return lg
    return None


def test_and_evaluate(
    trainer,
    module,
    datamodule,
    run_dir: Path,
    baselines: Sequence[str],
    cache_dir: Path,
    ckpt_path: str | None = None,
) -> dict[str, Any]:
    """Predict the test sequences, run the baselines, write every output of the run folder."""
    name = method_name(module.model)
    trainer.test(module, datamodule=datamodule, ckpt_path=ckpt_path, verbose=False)
    predictions = module.test_predictions()
    if not predictions:
        log.warning("The test stage predicted no frame (limit_test_batches=0?); no metrics")
        return {}
    gt = {s: _ground_truth(datamodule, s) for s in predictions}
    writer = tensorboard_writer(trainer)
    metrics = write_evaluation(
        run_dir,
        gt,
        predictions,
        run_baselines(list(baselines), datamodule, cache_dir),
        model_name=name,
        writer=writer,
        step=trainer.global_step,
    )
    write_submission(run_dir, predictions, gt)
    if writer is not None and metrics:
        for seq, values in metrics[name].items():
            for key in METRIC_KEYS:
                value = values.get(key)
                if value is not None and math.isfinite(value):
                    writer.add_scalar(f"test/{seq}/{key}", value, trainer.global_step)
        writer.flush()
    return metrics


def _ground_truth(datamodule, seq: str) -> np.ndarray | None:
    if hasattr(datamodule, "has_ground_truth") and not datamodule.has_ground_truth(seq):
        return None
    return datamodule.test_poses(seq)


def write_submission(run_dir: Path, predictions: Mapping[str, np.ndarray], gt: Mapping) -> None:
    """``submission/NN.txt`` for sequences without ground truth: the KITTI benchmark's layout
    (one KITTI pose file per sequence at the archive's root; ``cd submission && zip -r ../s.zip .``)."""
    from egofusion.data.kitti import write_poses
    from egofusion.geometry import integrate_targets

    blind = [s for s in predictions if gt.get(s) is None]
    for seq in blind:
        write_poses(Path(run_dir) / "submission" / f"{seq}.txt", integrate_targets(predictions[seq]))
    if blind:
        log.info("KITTI benchmark files: %s/submission/ (%s)", run_dir, ", ".join(blind))


def robustness(
    cfg: DictConfig, trainer, module, datamodule, run_dir: Path, metrics: Mapping[str, Any]
) -> dict[str, Any]:
    """The robustness study (``degrade=[...]``) on the test sequences."""
    from egofusion.evaluation import robustness as rb
    from egofusion.evaluation.degrade import parse_degradations

    degradations = parse_degradations(
        list(cfg.degrade),
        dict(cfg.get("degrade_strength") or {}),
        seed=int(cfg.get("degrade_seed", 0)),
    )
    return rb.run(
        trainer,
        module,
        lambda degradation: build_datamodule(cfg, test_degradation=degradation),
        reference=datamodule,
        run_dir=run_dir,
        degradations=degradations,
        clean_metrics=metrics,
        model=method_name(module.model),
    )


# --------------------------------------------------------------------------- summaries


def _short(target: Any) -> str:
    return str(target or "").rsplit(".", 1)[-1]


def _group_choices() -> dict[str, str]:
    try:
        from hydra.core.hydra_config import HydraConfig

        return {k: str(v) for k, v in HydraConfig.get().runtime.choices.items() if v is not None}
    except Exception:  # noqa: BLE001 - outside Hydra
        return {}


def run_hparams(cfg: DictConfig) -> dict[str, Any]:
    """The run's hyperparameters, flat, as the HPARAMS tab shows them.

    Config groups appear by their option names (``adamw``, ``late``), as typed in overrides.
    """
    choices = _group_choices()
    return {
        "fusion": choices.get("fusion") or _short(cfg.fusion.get("_target_")),
        "encoder": choices.get("encoder") or str(cfg.encoder.get("name", "")),
        "modalities": ",".join(cfg.data.modalities),
        "optimizer": choices.get("optimizer") or _short(cfg.optimizer.get("_target_")),
        "lr": float(cfg.optimizer.lr),
        "weight_decay": float(cfg.optimizer.get("weight_decay", 0.0) or 0.0),
        "batch_size": int(cfg.data.batch_size),
        "w_tr": float(cfg.loss.w_tr),
        "w_rt": float(cfg.loss.w_rt),
        "max_epochs": int(cfg.trainer.max_epochs),
        "precision": str(cfg.trainer.precision),
        "seed": int(cfg.seed),
    }


# The series the HPARAMS tab shows first, as Lightning names them (the TensorBoard logger
# renames them: loss/train, loss/val, metrics/val/*). Each is a real series, logged every epoch;
# test/mean/* is logged once at the end. No lone hp/* scalars are written.
HPARAM_METRICS = (
    "train/loss_epoch",
    "val/loss",
    MONITOR,
    "val/rpe_trans",
    "val/rpe_rot",
    *(f"test/mean/{k}" for k in METRIC_KEYS),
)


def log_hparams(cfg: DictConfig, trainer, module, metrics: Mapping[str, Any]) -> None:
    """TEXT (test metrics, config), CUSTOM SCALARS layout and the HPARAMS row of this run.

    Only the session start and end of the HPARAMS plugin are written, not the experiment
    summary that ``torch.utils.tensorboard``'s ``add_hparams`` adds. TensorBoard reads an
    experiment summary from one arbitrary run and takes its columns as they are, unmarked, so
    the first five by name were shown (batch_size, encoder, fusion, ...) and the swept ones were
    hidden. Without one it builds the columns from every run's values: the domains of the
    string hyperparameters, the ranges of the numbers, and which hyperparameters differ between
    runs (the swept ones), which it shows first. The metric columns are the runs' scalar series;
    the first five by name are loss/train, loss/val and metrics/val/{rpe_rot,rpe_trans,score}.
    The row is named by ``_run_label`` (the overrides of a multirun job), not by its path.
    """
    from tensorboard.plugins.hparams.plugin_data_pb2 import HParamsPluginData
    from torch.utils.tensorboard.summary import hparams

    writer = tensorboard_writer(trainer)
    if writer is None:
        return
    text = OmegaConf.to_yaml(cfg, resolve=True)
    writer.add_text("config", "```yaml\n" + text + "\n```", 0)
    table = _metrics_markdown(metrics)
    if table:  # "comparison" sorts before "config" in TEXT, as in comparison.md
        writer.add_text("comparison", table, 0)
    writer.add_custom_scalars(_custom_scalars_layout(_tensorboard_logger(trainer)))
    _, start, end = hparams(run_hparams(cfg), {})
    value = start.value[0]
    data = HParamsPluginData.FromString(value.metadata.plugin_data.content)
    data.session_start_info.group_name = _run_label()
    value.metadata.plugin_data.content = data.SerializeToString()
    for summary in (start, end):
        writer.file_writer.add_summary(summary)
    writer.flush()


def _run_label() -> str:
    """The run's short name in HPARAMS: a multirun job's overrides and its sweep's start time
    (``optimizer=sgd (21-30-05)``), else the run folder's name."""
    try:
        from hydra.core.hydra_config import HydraConfig

        run_dir = Path(HydraConfig.get().runtime.output_dir)
    except Exception:  # noqa: BLE001 - outside Hydra
        return ""
    if _is_multirun():
        return f"{run_dir.name} ({run_dir.parent.name[:8]})"
    return run_dir.name


def _custom_scalars_layout(logger: Any | None) -> dict[str, dict[str, list[Any]]]:
    """CUSTOM SCALARS: per-epoch charts (x = epochs completed), one colour per run.

    The first chart overlays train and val: a marker per tag, named in the Matches list under
    the chart. The single-tag charts stay readable with many runs (one line per run).
    """
    import re

    tag = getattr(logger, "tag", lambda name: name)

    def only(*names: str) -> list[str]:
        return ["^(" + "|".join(re.escape(tag(n)) for n in names) + ")$"]

    train, val = "train/loss_epoch", "val/loss"
    return {
        "loss per epoch: train vs val": {
            f"{tag(train)} and {tag(val)}": ["Multiline", only(train, val)],
            f"{tag(train)}": ["Multiline", only(train)],
            f"{tag(val)}": ["Multiline", only(val)],
        },
        "validation metrics per epoch": {
            f"{tag(MONITOR)} [-]": ["Multiline", only(MONITOR)],
            f"{tag('val/rpe_trans')} [m]": ["Multiline", only("val/rpe_trans")],
            f"{tag('val/rpe_rot')} [deg]": ["Multiline", only("val/rpe_rot")],
        },
        "loss terms per epoch: train vs val": {
            f"loss_{part}": ["Multiline", only(f"train/loss_{part}", f"val/loss_{part}")]
            for part in ("trans", "rot")
        },
    }


def _metrics_markdown(metrics: Mapping[str, Any]) -> str:
    """The test metrics (mean over the test sequences) as a markdown table for TEXT."""
    if not metrics:
        return ""
    title = "Test metrics (3-DoF), mean over the test sequences\n\n"
    head = "| method | " + " | ".join(f"{k} [{METRIC_UNITS[k]}]" for k in METRIC_KEYS) + " |"
    rows = [head, "|---" * (len(METRIC_KEYS) + 1) + "|"]
    for method, per_seq in metrics.items():
        mean = per_seq.get("mean", {})
        cells = (
            "nan" if mean.get(k) is None or not math.isfinite(mean[k]) else f"{mean[k]:.4g}"
            for k in METRIC_KEYS
        )
        rows.append(f"| {method} | " + " | ".join(cells) + " |")
    return title + "\n".join(rows)


def optimized_value(key: str, module, metrics: Mapping[str, Any]) -> float:
    """The value main() returns for ``optimized_metric`` (+inf when it is missing)."""
    value: float | None
    if key.startswith("val/"):
        field = key.split("/", 1)[1]
        best = module.best_validation("score" if key == MONITOR else field)
        value = None if best is None else best.get(field)
    elif key.startswith("test/"):
        # e.g. test/mean/rpe_trans or test/09/t_rel
        _, seq, metric = key.split("/")
        value = metrics.get(method_name(module.model), {}).get(seq, {}).get(metric)
    else:
        raise ValueError(f"optimized_metric={key}: expected val/<metric> or test/<seq>/<metric>")
    if value is None or not math.isfinite(float(value)):
        return math.inf
    return float(value)


def write_summary(run_dir: Path, optimized_metric: str, value: float, module) -> dict[str, Any]:
    """``<run>/summary.json``: the optimised metric and the validation metrics of the best epoch."""
    best = module.best_validation("score")
    summary = {
        "optimized_metric": optimized_metric,
        "value": value,
        "best_epoch": None if best is None else int(best["epoch"]),
        "val": {
            k: (None if best is None else best[k]) for k in ("rpe_trans", "rpe_rot", "score")
        },
    }
    write_json_atomic(summary, Path(run_dir) / "summary.json")
    return summary


def print_summary(metrics: Mapping[str, Any], run_dir: Path) -> None:
    """The test metrics table on stderr, units on a second header line so that it fits 80
    columns (a log file or a narrow terminal) without cutting them; then the run folder."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title="Test metrics (3-DoF), mean over the test sequences")
    table.add_column("method")
    for key in METRIC_KEYS:
        table.add_column(escape(f"{key}\n[{METRIC_UNITS[key]}]"), justify="right", no_wrap=True)
    for method, per_seq in metrics.items():
        mean = per_seq.get("mean", {})
        table.add_row(
            method,
            *(
                "nan" if mean.get(k) is None or not math.isfinite(mean[k]) else f"{mean[k]:.4g}"
                for k in METRIC_KEYS
            ),
        )
    console = Console(file=sys.stderr)
    console.print(table)
    # One unbroken line, so that the path can be copied from a narrow terminal.
    console.print(f"Run folder: {escape(str(run_dir))}", soft_wrap=True, highlight=False)


def record_latest(run_dir: Path) -> None:
    """``outputs/latest.txt`` names the newest run folder.

    A text file, not a ``latest`` symlink: TensorBoard follows links while walking ``--logdir
    outputs``, so a link made the newest run appear twice in every tab.
    """
    from egofusion.atomic import atomic_write_text

    outputs = Path("outputs")
    try:
        if (outputs / "latest").is_symlink():
            (outputs / "latest").unlink()  # left by earlier egofusion versions
        atomic_write_text(outputs / "latest.txt", str(Path(run_dir).resolve()) + "\n")
    except OSError:
        pass


class RunResult(dict):
    """What a run produced: ``metrics``, ``summary`` and ``run_dir`` (a plain dict)."""
