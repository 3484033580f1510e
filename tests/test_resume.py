"""A resumed run equals the uninterrupted one (config tier, seconds).

At the tiny preset, the same seed trains 2 epochs straight through, and 1 epoch then a resume
to 2 from its ``last.ckpt`` in the same folder (as ``egofusion-reproduce`` continues a killed
run). Both runs go through the fit half of ``train.py`` (the pipeline calls up to
``trainer.fit``), in this process.
"""

from __future__ import annotations

import logging
import random

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from conftest import TINY_OVERRIDES, compose_config

pytestmark = pytest.mark.e2e


class _Streams(pl.Callback):
    """Records the random streams at the start of each training epoch, before its first batch
    is drawn."""

    def __init__(self):
        self.at_epoch: dict[int, tuple] = {}

    def on_train_epoch_start(self, trainer, pl_module):
        self.at_epoch[trainer.current_epoch] = (
            torch.get_rng_state(),
            np.random.get_state()[1].copy(),
            random.getstate(),
        )


def _fit(cache_dir, run_dir, epochs: int, ckpt_path=None, streams: _Streams | None = None):
    """``train.py``'s fit stage of a tiny run (no logger, no progress bar); the module and trainer."""
    from egofusion import pipeline

    overrides = [o for o in TINY_OVERRIDES if not o.startswith("trainer.max_epochs")]
    overrides += [
        f"trainer.max_epochs={epochs}",
        f"data.cache_dir={cache_dir}",
        "+data.progress=false",
        "encoder=test_tiny",
        "~callbacks.progress_bar",
        "~logger",
        "seed=5",
        *([f"ckpt_path={ckpt_path}"] if ckpt_path else []),
    ]
    cfg = compose_config(overrides, output_dir=run_dir)
    pipeline.validate_config(cfg)
    pipeline.configure_runtime(cfg)
    datamodule = pipeline.build_datamodule(cfg)
    module = pipeline.build_module(cfg)
    ckpt = pipeline.resolve_checkpoint(cfg, run_dir)
    callbacks = pipeline.build_callbacks(cfg, extra=[streams] if streams else [])
    trainer = pipeline.build_trainer(
        cfg, run_dir, callbacks, pipeline.build_logger(cfg), enable_model_summary=False
    )
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt)
    return module, trainer


@pytest.fixture(scope="module")
def runs(tiny_cache_dir, tmp_path_factory):
    """``{"straight": (module, trainer, streams), "resumed": ...}``: 2 epochs, and 1 + 1."""
    work = tmp_path_factory.mktemp("resume")
    out = {}
    straight = _Streams()
    out["straight"] = (*_fit(tiny_cache_dir, work / "straight", 2, streams=straight), straight)
    resumed = _Streams()
    _fit(tiny_cache_dir, work / "resumed", 1)
    last = work / "resumed" / "checkpoints" / "last.ckpt"
    out["resumed"] = (*_fit(tiny_cache_dir, work / "resumed", 2, last, resumed), resumed)
    out["dir"] = work / "resumed"
    return out


def test_resume_continues_the_random_streams(runs):
    """The torch, numpy and Python streams at the start of the resumed epoch are those of the
    uninterrupted run's second epoch (augmentation and dropout draw from them)."""
    straight, resumed = runs["straight"][2].at_epoch[1], runs["resumed"][2].at_epoch[1]
    assert torch.equal(straight[0], resumed[0])
    assert np.array_equal(straight[1], resumed[1])
    assert straight[2] == resumed[2]
    # and they are not the streams a fresh process starts with
    assert not torch.equal(runs["straight"][2].at_epoch[0][0], resumed[0])


def test_a_resumed_run_equals_the_uninterrupted_one(runs):
    straight, resumed = runs["straight"][0], runs["resumed"][0]
    a, b = straight.state_dict(), resumed.state_dict()
    assert a.keys() == b.keys()
    different = [k for k in a if not torch.equal(a[k], b[k])]
    assert not different, f"weights differ after the resume: {different[:5]}"
    assert straight.val_history == resumed.val_history  # bitwise: the same floats


def test_a_resume_in_place_keeps_one_best_checkpoint_the_best_of_both_parts(runs):
    """Resumed in its own folder, Lightning restores the tracker from last.ckpt: best.ckpt is
    overwritten only by a better epoch, and no best-v1.ckpt appears."""
    module, trainer, _ = runs["resumed"]
    folder = runs["dir"] / "checkpoints"
    assert sorted(p.name for p in folder.iterdir()) == ["best.ckpt", "last.ckpt"]
    best = min(module.val_history, key=lambda h: h["score"])
    assert len(module.val_history) == 2
    saved = torch.load(folder / "best.ckpt", map_location="cpu", weights_only=False)
    assert saved["epoch"] == best["epoch"]
    tracker = next(c for c in trainer.checkpoint_callbacks if c.monitor is not None)
    assert float(tracker.best_model_score) == pytest.approx(best["score"])


@pytest.fixture(scope="module")
def old_style(tiny_cache_dir, tmp_path_factory):
    """1 epoch, its last.ckpt made an old one (no random state) whose tracked best score no
    epoch beats, then resumed to 2 in place; the logged lines, the folder, the trainer."""
    run_dir = tmp_path_factory.mktemp("old") / "run"
    _fit(tiny_cache_dir, run_dir, 1)
    last = run_dir / "checkpoints" / "last.ckpt"
    ckpt = torch.load(last, map_location="cpu", weights_only=False)
    del ckpt["egofusion"]["random_state"]
    for state in ckpt["callbacks"].values():
        if state.get("monitor") is not None:
            state["best_model_score"] = torch.tensor(-1.0)
            state["best_k_models"] = {k: torch.tensor(-1.0) for k in state["best_k_models"]}
            state["kth_value"] = torch.tensor(-1.0)
    torch.save(ckpt, last)
    records: list[str] = []

    class Lines(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())

    handler = Lines(logging.WARNING)
    logging.getLogger("egofusion").addHandler(handler)
    try:
        _, trainer = _fit(tiny_cache_dir, run_dir, 2, last)
    finally:
        logging.getLogger("egofusion").removeHandler(handler)
    return records, run_dir, trainer


def test_an_old_checkpoint_resumes_with_a_warning(old_style):
    records, run_dir, trainer = old_style
    assert trainer.current_epoch == 2  # trained its second epoch
    lines = [r for r in records if "holds no random state" in r]
    assert len(lines) == 1 and "seed=5" in lines[0]


def test_a_resume_in_place_keeps_a_best_from_before_the_kill(old_style):
    """The tracked best (score -1, epoch 0) beats epoch 1: best.ckpt stays epoch 0's."""
    _, run_dir, trainer = old_style
    folder = run_dir / "checkpoints"
    assert sorted(p.name for p in folder.iterdir()) == ["best.ckpt", "last.ckpt"]
    assert torch.load(folder / "best.ckpt", map_location="cpu", weights_only=False)["epoch"] == 0
    tracker = next(c for c in trainer.checkpoint_callbacks if c.monitor is not None)
    assert float(tracker.best_model_score) == -1.0
