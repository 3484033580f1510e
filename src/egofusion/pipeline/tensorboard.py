"""TensorBoard beyond Lightning's scalars: the HPARAMS row, CUSTOM SCALARS layout, TEXT tabs."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from egofusion.constants import METRIC_KEYS, METRIC_UNITS, MONITOR
from egofusion.pipeline.runtime import is_multirun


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
        "temporal": choices.get("temporal")
        or ("none" if "temporal" not in cfg.fusion else "custom"),
        "augment": choices.get("augment") or str((cfg.get("augment") or {}).get("name", "")),
        "world": str(cfg.data.get("world") or "default"),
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
    if is_multirun():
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
