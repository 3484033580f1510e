"""`python eval.py ckpt_path=...`: evaluate a saved checkpoint on any dataset in the KITTI layout.

The network (fusion topology, encoders, heads, modalities) comes from the configuration stored
in the checkpoint; the data comes from this command's config, so
``python eval.py ckpt_path=<run>/checkpoints/best.ckpt data=kitti data.root=/data/kitti
data.test_sequences=[09,10]`` evaluates a synthetic-trained model on real KITTI (any split: set
``data.test_sequences``). The run folder gets the same outputs as a training run's test stage.

``degrade=[brightness_contrast,noise,blur,depth_noise]`` adds the robustness study (the
Table 4.3 analogue): every degradation is applied to the raw test images or scans, optical flow
and depth are recomputed from the degraded data, and ``robustness.md``/``.csv`` plus trajectory
overlays (Fig. 4.9) are written next to the clean results.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf, open_dict

from egofusion.train import (
    CONFIG_DIR,
    build_datamodule,
    build_module,
    evaluate_and_write,
    model_name,
    quiet_lightning,
)

log = logging.getLogger("egofusion.eval")


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"ckpt_path={path} does not exist (expected <run>/checkpoints/best.ckpt)"
        )
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if "egofusion_config" not in ckpt:
        raise ValueError(f"{path} is not an egofusion checkpoint (no stored config)")
    return ckpt


def merge_model_config(cfg: DictConfig, saved: dict[str, Any]) -> DictConfig:
    """This command's config with the network, loss and input modalities of the checkpoint."""
    saved_cfg = OmegaConf.create(saved)
    with open_dict(cfg):
        for key in ("fusion", "encoder", "loss"):
            cfg[key] = saved_cfg[key]
        cfg.encoder.pretrained = False  # the weights come from the checkpoint
        for key in ("modalities", "window", "pair_rgb"):
            cfg.data[key] = saved_cfg.data[key]
    return cfg


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    import lightning.pytorch as pl
    from hydra.core.hydra_config import HydraConfig

    from egofusion.evaluation import robustness

    if not cfg.get("ckpt_path"):
        raise ValueError("eval.py needs ckpt_path=<run>/checkpoints/best.ckpt")
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    quiet_lightning()
    ckpt = load_checkpoint(cfg.ckpt_path)
    cfg = merge_model_config(cfg, ckpt["egofusion_config"])
    pl.seed_everything(int(cfg.seed), workers=True)
    OmegaConf.save(cfg, run_dir / "config_resolved.yaml", resolve=True)

    module = build_module(cfg)
    module.load_state_dict(ckpt["state_dict"])
    datamodule = build_datamodule(cfg)
    logger = hydra.utils.instantiate(cfg.logger) if cfg.get("logger") else False
    trainer = pl.Trainer(
        accelerator=cfg.trainer.accelerator,
        devices=1,
        precision=cfg.trainer.precision,
        logger=logger,
        enable_checkpointing=False,
        default_root_dir=str(run_dir),
    )
    metrics = evaluate_and_write(cfg, trainer, module, datamodule, run_dir, ckpt_path=None)
    degradations = list(cfg.get("degrade") or [])
    if degradations:
        robustness.run(
            cfg, trainer, module, datamodule, run_dir, degradations, metrics, model=model_name(cfg)
        )
    return metrics


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="eval")
def main(cfg: DictConfig) -> None:
    evaluate(cfg)


if __name__ == "__main__":
    main()
