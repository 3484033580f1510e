"""Objects from the composed config: data module, network, module, callbacks, logger, trainer."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from egofusion.constants import MODEL_FUSION
from egofusion.pipeline.runtime import is_multirun

log = logging.getLogger("egofusion")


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
    from egofusion.modalities import load_plugins

    # The network counts its inputs' channels from the modality declarations: plugins first
    # (eval.py builds the network before any data module imports them).
    load_plugins(cfg.data.get("modality_plugins") or [])
    if cfg.fusion.get("temporal") is not None:
        return build_temporal_network(cfg.fusion)
    return hydra.utils.instantiate(cfg.fusion, _convert_="all")


def build_temporal_network(fusion: DictConfig):
    """``temporal=gru|transformer`` (conf/temporal/): the frame stage of ``fusion`` without its
    ``temporal`` node, wrapped by that node (a partial of ``models.temporal.TemporalFusion``).

    The node sits inside ``fusion`` so that checkpoints, which carry the fusion node, rebuild
    the same network in eval.py; the wrapper refuses stages it can't wrap (late, DeepVO).
    """
    node = OmegaConf.to_container(fusion, resolve=True)
    temporal = node.pop("temporal")
    stage = hydra.utils.instantiate(node, _convert_="all")
    return hydra.utils.instantiate(temporal, _convert_="all")(stage=stage)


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


def build_callbacks(cfg: DictConfig, extra: Sequence[Any] = ()) -> list[Any]:
    """Every callback of the ``callbacks`` group, plus ``extra`` (the pruning callback).

    ``save_last``: ``auto`` keeps ``last.ckpt`` (full state, for resume) in single runs and
    drops it in multiruns and sweeps, whose jobs are rarely resumed and would fill a disk.
    """
    nodes = dict(cfg.get("callbacks") or {})
    save_last = cfg.get("save_last", "auto")
    keep_last = (not is_multirun()) if save_last == "auto" else bool(save_last)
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
    precision = resolve_precision(cfg)
    if precision is not None:
        kwargs["precision"] = precision
    return hydra.utils.instantiate(cfg.trainer, **kwargs, _convert_="all")


def resolve_precision(cfg: DictConfig) -> str | None:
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
