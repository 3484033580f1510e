"""Config tier: every option of every config group composes, and the models build from them."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import open_dict

CONF = Path(__file__).resolve().parents[1] / "conf"
GROUPS = [
    "data",
    "encoder",
    "fusion",
    "temporal",
    "augment",
    "head",
    "loss",
    "callbacks",
    "optimizer",
    "scheduler",
    "trainer",
    "logger",
    "experiment",
    "hparams_search",
]


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def compose_cfg(overrides: list[str], tmp_path: Path | None = None):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
    if tmp_path is not None:
        with open_dict(cfg):
            cfg.hydra.runtime.output_dir = str(tmp_path)
        HydraConfig.instance().set_config(cfg)
    return cfg


def test_top_level_groups_and_fixed_keys():
    cfg = compose_cfg([])
    for group in GROUPS:
        assert (CONF / group).is_dir(), group
    for key in (
        "data.batch_size",
        "data.root",
        "data.modalities",
        "optimizer.lr",
        "trainer.max_epochs",
        "seed",
        "optimized_metric",
    ):
        node, *rest = key.split(".")
        value = cfg[node]
        for part in rest:
            assert part in value, key
            value = value[part]
    assert cfg.optimizer.lr == pytest.approx(1e-4)
    assert cfg.data.source == "synthetic" and cfg.data.preset == "default"


@pytest.mark.parametrize(
    "group,option",
    [(g, o) for g in GROUPS if g not in ("experiment", "hparams_search") for o in options(g)],
)
def test_every_option_composes(group, option, tmp_path):
    """Each option composes, resolves, and builds what it configures."""
    import hydra
    import torch
    from omegaconf import OmegaConf

    from egofusion import pipeline

    overrides = [f"{group}={option}"] if group != "head" else [f"head@fusion.head={option}"]
    if group == "data" and option == "kitti":
        from egofusion.testing.kitti_fixture import write_kitti_sequence

        write_kitti_sequence(tmp_path, seq_id="00", n_frames=3)
        overrides.append(f"data.root={tmp_path}")
    if group in ("fusion", "head"):
        overrides.append("encoder=test_tiny")
    cfg = compose_cfg(overrides, tmp_path)
    OmegaConf.to_container(cfg, resolve=True)  # every interpolation resolves
    if group == "data":
        dm = pipeline.build_datamodule(cfg)
        assert isinstance(dm, hydra.utils.get_class(cfg.data._target_))
        assert (dm.source, dm.modalities, dm.batch_size) == (
            cfg.data.source,
            list(cfg.data.modalities),
            cfg.data.batch_size,
        )
    elif group == "encoder":
        assert hydra.utils.instantiate(cfg.encoder)(in_channels=3).out_features > 0
    elif group in ("fusion", "head"):
        assert isinstance(pipeline.build_network(cfg), torch.nn.Module)
    elif group == "loss":
        loss = hydra.utils.instantiate(cfg.loss)
        target = torch.tensor([[0.1, 1.0, 0.02], [0.0, 0.9, -0.01]])
        assert float(loss(target, target)["loss"]) == 0.0
        off = loss(target + torch.tensor([0.0, 0.1, 0.0]), target)
        assert float(off["loss"]) == pytest.approx(cfg.loss.w_tr * 0.01, rel=1e-5)
    elif group == "callbacks":
        callbacks = pipeline.build_callbacks(cfg)
        nodes = [n for n in (cfg.get("callbacks") or {}).values() if n and n.get("_target_")]
        if option == "default":  # a single run keeps last.ckpt (save_last=auto)
            assert len(callbacks) == len(nodes) > 0
        assert [type(c) for c in callbacks] == [
            hydra.utils.get_class(n._target_) for n in nodes[: len(callbacks)]
        ]
    elif group == "optimizer":
        assert isinstance(
            hydra.utils.instantiate(cfg.optimizer)(params=[torch.nn.Parameter(torch.zeros(1))]),
            torch.optim.Optimizer,
        )
    elif group == "scheduler" and cfg.get("scheduler"):
        opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=0.1)
        scheduler = hydra.utils.instantiate(cfg.scheduler)(optimizer=opt)
        assert isinstance(scheduler, hydra.utils.get_class(cfg.scheduler._target_))
    elif group == "trainer":
        if cfg.trainer.accelerator == "gpu" and not torch.cuda.is_available():
            pytest.skip("needs a CUDA GPU to build")
        import lightning.pytorch as pl

        trainer = pipeline.build_trainer(cfg, tmp_path, callbacks=[], logger=False)
        assert isinstance(trainer, pl.Trainer)
        assert trainer.max_epochs == cfg.trainer.max_epochs
    elif group == "logger":
        logger = pipeline.build_logger(cfg)
        assert isinstance(logger, hydra.utils.get_class(cfg.logger._target_))
        assert Path(logger.save_dir) == tmp_path  # the run folder


@pytest.mark.parametrize("option", options("experiment"))
def test_experiments_compose(option, tmp_path):
    cfg = compose_cfg([f"experiment={option}"], tmp_path)
    if option == "paper":
        assert cfg.data.batch_size == 12
        assert cfg.trainer.max_epochs == 30
        assert cfg.encoder.pretrained is True
        assert cfg.optimizer._target_ == "torch.optim.AdamW"
        assert cfg.scheduler.patience == 5 and cfg.scheduler.factor == pytest.approx(0.1)


@pytest.mark.parametrize("option", options("hparams_search"))
def test_hparams_search_composes(option, tmp_path):
    cfg = compose_cfg([f"hparams_search={option}"], tmp_path)
    assert cfg.hydra.sweeper.params


def test_optimizer_override_changes_only_the_optimizer():
    base = compose_cfg([])
    sgd = compose_cfg(["optimizer=sgd"])
    assert sgd.optimizer._target_ == "torch.optim.SGD"
    for key in ("data", "encoder", "fusion", "scheduler", "trainer", "loss"):
        assert base[key] == sgd[key], key


@pytest.mark.parametrize("fusion", ["early", "intermediate", "late"])
def test_fusion_models_build_from_config(fusion, tmp_path):
    import hydra
    import torch

    cfg = compose_cfg([f"fusion={fusion}", "encoder=test_tiny"], tmp_path)
    net = hydra.utils.instantiate(cfg.fusion, _convert_="all")
    batch = {
        "rgb": torch.randn(2, 3, 32, 64),
        "flow": torch.randn(2, 2, 32, 64),
        "depth": torch.randn(2, 1, 32, 64),
    }
    net.eval()
    assert net(batch).pose.shape == (2, 3)


def test_module_builds_with_optimizer_and_scheduler(tmp_path):
    from egofusion.pipeline import build_module

    cfg = compose_cfg(["encoder=test_tiny", "optimizer=sgd"], tmp_path)
    module = build_module(cfg)
    import torch

    optimizer = module.configure_optimizers()
    assert isinstance(optimizer, torch.optim.SGD)
    # The module steps the plateau scheduler itself at the end of validation (exact resume).
    assert isinstance(module._scheduler, torch.optim.lr_scheduler.ReduceLROnPlateau)
    assert module._scheduler.patience == 5


@pytest.mark.parametrize(
    "study", sorted(p.stem for p in (CONF.parent / "sweeps" / "study").glob("*.yaml"))
)
def test_studies_compose(study, tmp_path):
    cfg = compose_cfg([f"+study={study}"], tmp_path)
    if study == "robustness":
        assert list(cfg.degrade) == ["brightness_contrast", "noise", "blur", "depth_noise"]
    else:
        assert cfg.hydra.mode.name == "MULTIRUN" and cfg.hydra.sweeper.params


def _without_hydra(cfg):
    from omegaconf import OmegaConf

    return {k: v for k, v in OmegaConf.to_container(cfg).items() if k != "hydra"}


def test_debug_tiny_is_the_tests_tiny_run(tiny_overrides, tmp_path):
    """`+debug=tiny` (conf/debug/tiny.yaml) composes to the same config as the overrides the
    e2e tests shrink their runs with (conftest.py TINY_OVERRIDES)."""
    # Less the two that name folders of the test (data.cache_dir, hydra.run.dir).
    listed = [
        o
        for o in tiny_overrides(tmp_path, tmp_path)
        if not o.startswith(("data.cache_dir", "hydra."))
    ]
    assert len(listed) == 8
    assert _without_hydra(compose_cfg(["+debug=tiny"])) == _without_hydra(compose_cfg(listed))
    fdr = compose_cfg(["+debug=fdr"])
    assert fdr.trainer.fast_dev_run is True and fdr.data.preset == "tiny"
    # A command-line value still wins over the preset's.
    assert compose_cfg(["+debug=tiny", "trainer.max_epochs=3"]).trainer.max_epochs == 3


@pytest.mark.parametrize("config_name", ["config", "eval"])
def test_no_key_that_nothing_reads(config_name):
    """task_name was set in config.yaml and eval.yaml and read by no code (the job's name,
    train or eval, comes from Hydra: train.log, eval.log)."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name, overrides=["ckpt_path=x"] if config_name == "eval" else [])
    assert "task_name" not in cfg
