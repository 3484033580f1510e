"""EgomotionModule's loss terms: epoch means logged once at each epoch's end, not per step."""

from __future__ import annotations

import math

import lightning.pytorch as pl
import pytest
import torch

from egofusion.bench.models import (
    batch_loader,
    build_model,
    optimizer_factory,
    pose_loss,
    random_batch,
)
from egofusion.training.module import EgomotionModule, _EpochTerms

TERMS = ("trans", "rot", "x", "z", "yaw")


def _fit(train, val, epochs=2):
    torch.manual_seed(0)
    module = EgomotionModule(model=build_model("test_tiny"), loss=pose_loss(),
                             optimizer=optimizer_factory())  # fmt: skip
    seen = {"train": [], "val": []}  # (batch size, parts) of every step of the last epoch
    calls = []  # self.log names during training steps
    losses, log = module._losses, module.log

    def recording_losses(out, target):
        parts = losses(out, target)
        stage = "train" if module.training else "val"
        if module.current_epoch == epochs - 1 and not module.trainer.sanity_checking:
            seen[stage].append((target.shape[0], {k: float(v.detach()) for k, v in parts.items()}))
        return parts

    def counting_log(name, *args, **kwargs):
        if module.training and module.trainer.training:
            calls.append(name)
        return log(name, *args, **kwargs)

    module._losses, module.log = recording_losses, counting_log
    trainer = pl.Trainer(accelerator="cpu", devices=1, max_epochs=epochs, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, num_sanity_val_steps=1)  # fmt: skip
    trainer.fit(module, batch_loader(train), batch_loader(val))
    return trainer, seen, calls


def _weighted_mean(steps, term):
    return sum(b * parts[term] for b, parts in steps) / sum(b for b, _ in steps)


def test_loss_terms_are_the_batch_weighted_epoch_means_and_logged_once_an_epoch():
    train = [random_batch(b, (27, 144), seed=i) for i, b in enumerate((4, 2, 3))]
    val = [random_batch(b, (27, 144), seed=10 + i) for i, b in enumerate((5, 1))]
    trainer, seen, calls = _fit(train, val)
    assert len(seen["train"]) == 3 and len(seen["val"]) == 2  # the last epoch's steps
    metrics = trainer.callback_metrics
    for stage in ("train", "val"):
        for term in TERMS:
            got = float(metrics[f"{stage}/loss_{term}"])
            assert got == pytest.approx(_weighted_mean(seen[stage], term), rel=1e-5), (stage, term)
    # One self.log a training step (the loss itself, for the step and the progress bar), and
    # one per term an epoch.
    assert calls.count("train/loss") == 3 * 2
    assert all(calls.count(f"train/loss_{term}") == 2 for term in TERMS)
    assert math.isfinite(float(metrics["train/loss_epoch"]))


def test_epoch_terms_refuse_terms_that_change_within_an_epoch():
    terms = _EpochTerms()
    assert terms.means(lambda t: t) == {}
    terms.update({"loss": torch.tensor(1.0), "x": torch.tensor(2.0)}, 3)
    terms.update({"loss": torch.tensor(1.0), "x": torch.tensor(4.0)}, 1)
    assert terms.means(lambda t: t) == {"x": pytest.approx(2.5)}
    # Summed over two "ranks" before dividing: the mean of all their samples.
    assert terms.means(lambda t: t * 2) == {"x": pytest.approx(2.5)}
    with pytest.raises(RuntimeError, match="loss terms changed"):
        terms.update({"loss": torch.tensor(1.0), "y": torch.tensor(1.0)}, 1)
    terms.reset()
    assert terms.means(lambda t: t) == {}
