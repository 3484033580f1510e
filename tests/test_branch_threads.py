"""Branch threads (models/parallel.py): the encoders side by side give the sequential model's
outputs, gradients and BatchNorm statistics; the pipeline turns them on only where they apply."""

from __future__ import annotations

import copy
import functools

import pytest
import torch
from omegaconf import OmegaConf

from egofusion.models.encoders import build_encoder
from egofusion.models.fusion import IntermediateFusion, LateFusion
from egofusion.models.heads import PerDofHeads
from egofusion.models.loss import PoseLoss
from egofusion.pipeline.runtime import configure_branch_threads, resolve_branch_threads


def _network(encoder: str = "resnet18_tiny", modalities=("rgb", "flow", "depth")):
    torch.manual_seed(0)
    return IntermediateFusion(
        modalities=modalities,
        encoder=functools.partial(build_encoder, name=encoder, pretrained=False),
        head=functools.partial(PerDofHeads, hidden=(32,), dropout=0.0),
    )


def _batch(n: int = 4, hw=(27, 48)):
    g = torch.Generator().manual_seed(1)
    return {
        "rgb": torch.randn(n, 3, *hw, generator=g),
        "flow": torch.randn(n, 2, *hw, generator=g),
        "depth": torch.randn(n, 1, *hw, generator=g),
        "target": torch.randn(n, 3, generator=g),
    }


def test_branch_threads_give_the_sequential_gradients_and_statistics():
    sequential = _network().train()
    threaded = copy.deepcopy(sequential)
    threaded.branch_threads = True
    batch, loss = _batch(), PoseLoss()
    for net in (sequential, threaded):
        loss(net(batch).pose, batch["target"])["loss"].backward()
    for (name, a), b in zip(sequential.named_parameters(), threaded.parameters(), strict=True):
        assert b.grad is not None, name
        torch.testing.assert_close(b.grad, a.grad, rtol=1e-5, atol=1e-7, msg=name)
    for (name, a), b in zip(sequential.named_buffers(), threaded.buffers(), strict=True):
        torch.testing.assert_close(b, a, msg=name)  # BatchNorm running mean and variance


@pytest.mark.parametrize("mode", ["no_grad", "inference_mode"])
def test_branch_threads_keep_the_callers_grad_mode(mode):
    sequential = _network().eval()
    threaded = copy.deepcopy(sequential)
    threaded.branch_threads = True
    context = torch.no_grad if mode == "no_grad" else torch.inference_mode
    batch = _batch()
    with context():
        expected, got = sequential(batch).pose, threaded(batch).pose
    assert not got.requires_grad
    assert got.is_inference() == (mode == "inference_mode")
    torch.testing.assert_close(got, expected)


def _cfg(**overrides):
    trainer = {"accelerator": "cpu", "devices": 1, "precision": "32-true", "deterministic": False}
    trainer.update(overrides.pop("trainer", {}))
    return OmegaConf.create({"branch_threads": "auto", "trainer": trainer, **overrides})


def test_auto_turns_branch_threads_on_only_where_they_apply():
    net = _network()
    assert resolve_branch_threads(_cfg(), net, threads=2) == (2, "")
    off = {
        "one thread": (_cfg(), net, 1),
        "false": (_cfg(branch_threads=False), net, 2),
        "bf16": (_cfg(trainer={"precision": "bf16-mixed"}), net, 2),
        "precision auto (bf16 where native)": (_cfg(trainer={"precision": "auto"}), net, 2),
        "compile": (_cfg(compile=True), net, 2),
        "ddp": (_cfg(trainer={"devices": 2}), net, 2),
        "gpu": (_cfg(trainer={"accelerator": "gpu"}), net, 2),
        "deterministic": (_cfg(trainer={"deterministic": True}), net, 2),
        "one encoder": (_cfg(), _network(modalities=("rgb",)), 2),
    }
    for label, (cfg, network, threads) in off.items():
        assert resolve_branch_threads(cfg, network, threads)[0] == 0, label
    late = LateFusion(
        modalities=("rgb", "flow", "depth"),
        encoder=functools.partial(build_encoder, name="test_tiny", pretrained=False),
        head=functools.partial(PerDofHeads, hidden=(8,), dropout=0.0),
    )
    assert resolve_branch_threads(_cfg(), late, 2)[0] == 0  # its branches are not features
    with pytest.raises(ValueError, match="branch_threads='sometimes'"):
        resolve_branch_threads(_cfg(branch_threads="sometimes"), net, 2)


def test_true_says_why_branch_threads_stay_off(caplog):
    with caplog.at_level("WARNING", logger="egofusion"):
        assert resolve_branch_threads(_cfg(branch_threads=True), _network(), 1)[0] == 0
    assert "branch_threads=true, but off: 1 thread(s) for 2 branches" in caplog.text


def test_configure_splits_the_threads_between_the_branches():
    import cv2

    before = torch.get_num_threads(), cv2.getNumThreads()
    try:
        torch.set_num_threads(2)
        cv2.setNumThreads(2)
        net = _network()
        configure_branch_threads(_cfg(), net)
        assert net.branch_threads and torch.get_num_threads() == cv2.getNumThreads() == 1
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])
