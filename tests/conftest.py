"""Shared fixtures. Tests build their own small data on disk; nothing is downloaded."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Keep torch to the cores CI has and make runs reproducible.
os.environ.setdefault("OMP_NUM_THREADS", "2")


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory) -> Path:
    """The tiny synthetic KITTI world (sequences 00, 01, 03, 09, 10), generated once per session."""
    from egofusion.data.synth import generate_world

    return generate_world(
        tmp_path_factory.mktemp("tiny_world"), preset="tiny", seed=0, progress=False
    )


@pytest.fixture(scope="session")
def tiny_cache_dir(tmp_path_factory, tiny_world) -> Path:
    """A cache folder whose ``synthetic/tiny-seed0`` is the tiny world (so nothing regenerates)."""
    cache = tmp_path_factory.mktemp("egofusion_cache")
    (cache / "synthetic").mkdir()
    (cache / "synthetic" / "tiny-seed0").symlink_to(tiny_world, target_is_directory=True)
    return cache


# --------------------------------------------------------------------------- runs of the apps
# The overrides that shrink a run to seconds: the values of `+debug=tiny` (conf/debug/tiny.yaml),
# kept as a list so that a test can drop or replace one (test_configs checks they agree).
TINY_OVERRIDES = (
    "data.preset=tiny",
    "data.batch_size=4",
    "data.num_workers=0",
    "data.persistent_workers=false",
    "trainer.max_epochs=2",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "trainer.log_every_n_steps=1",
)


def _tiny_overrides(cache_dir: Path, run_dir: Path) -> list[str]:
    return [*TINY_OVERRIDES, f"data.cache_dir={cache_dir}", f"hydra.run.dir={run_dir}"]


def _run_app(
    overrides: list[str], cwd: Path, script: str = "train.py", expect_rc: int | None = 0
) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.run(
        [sys.executable, str(REPO / script), *overrides],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    if expect_rc is not None:
        assert proc.returncode == expect_rc, proc.stdout[-3000:] + proc.stderr[-6000:]
    return proc


@pytest.fixture(scope="session")
def tiny_overrides():
    """``tiny_overrides(cache_dir, run_dir)``: command-line overrides of a seconds-long run."""
    return _tiny_overrides


@pytest.fixture(scope="session")
def run_train():
    """``run_train(overrides, cwd, script="train.py", expect_rc=0)``: run an app of the repo."""
    return _run_app


@pytest.fixture(scope="session")
def tiny_run_process(tiny_cache_dir, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """One tiny training run (2 epochs) for the whole session, and its console: the run folder
    and the finished process. Tests read the folder and never write into it."""
    work = tmp_path_factory.mktemp("e2e")
    run_dir = work / "run"
    return run_dir, _run_app(_tiny_overrides(tiny_cache_dir, run_dir), cwd=work)


@pytest.fixture(scope="session")
def tiny_run(tiny_run_process) -> Path:
    """The folder of the session's tiny training run (read only)."""
    return tiny_run_process[0]


def compose_config(
    overrides: list[str], config_name: str = "config", output_dir: Path | None = None
):
    """The composed app config (as train.py sees it), with Hydra's runtime config set."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from egofusion.config_path import CONFIG_DIR

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name, overrides=overrides, return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(output_dir or Path.cwd())
    HydraConfig.instance().set_config(cfg)
    return cfg


@pytest.fixture
def compose():
    """``compose(overrides, config_name="config", output_dir=None)`` -> the composed config."""
    return compose_config


def tiny_data_overrides(cache_dir: Path) -> list[str]:
    """The data overrides of a seconds-long run on the tiny world in ``cache_dir``."""
    return [
        "data.preset=tiny",
        f"data.cache_dir={cache_dir}",
        "data.batch_size=4",
        "data.num_workers=0",
        "data.persistent_workers=false",
        "+data.progress=false",
        "encoder=test_tiny",
    ]


def fit_two_batches(module, datamodule):
    """Train ``module`` for two batches (one epoch) and one validation batch; the trainer."""
    import warnings

    import lightning.pytorch as pl

    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        max_steps=2,
        # Two batches make the epoch, so it ends and validation (one batch) runs too.
        limit_train_batches=2,
        limit_val_batches=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
    )
    with warnings.catch_warnings():
        # Lightning's hints about dataloader workers and the tiny number of batches.
        warnings.simplefilter("ignore", UserWarning)
        trainer.fit(module, datamodule=datamodule)
    return trainer
