"""Tests of the eq. 3.1 pose loss and the late-fusion auxiliary loss."""

from __future__ import annotations

import functools
import math

import pytest
import torch

from egofusion.models import (
    LateFusion,
    PerDofHeads,
    PoseLoss,
    PoseOutput,
    build_encoder,
    late_fusion_loss,
    wrap_angle,
)


def deg(a):
    return math.radians(a)


def test_wrap_shortest_angle_359_vs_1_is_2_deg():
    loss = PoseLoss(w_tr=0.0, w_rt=1.0)
    pred = torch.tensor([[0.0, 0.0, deg(359.0)]])
    target = torch.tensor([[0.0, 0.0, deg(1.0)]])
    out = loss(pred, target)
    assert out["yaw"].item() == pytest.approx(deg(2.0), abs=1e-6)
    assert out["loss"].item() == pytest.approx(deg(2.0), abs=1e-6)
    assert loss(target, pred)["rot"].item() == pytest.approx(deg(2.0), abs=1e-6)


def test_wrap_angle_range():
    a = torch.linspace(-10, 10, 101)
    w = wrap_angle(a)
    assert (w >= -math.pi).all() and (w < math.pi).all()
    assert torch.allclose(torch.cos(w), torch.cos(a), atol=1e-5)
    assert wrap_angle(torch.tensor(math.pi)).item() == pytest.approx(-math.pi)


def test_parts_and_weights():
    pred = torch.tensor([[1.0, 2.0, 0.1], [0.0, 0.0, -0.3]])
    target = torch.zeros(2, 3)
    out = PoseLoss(w_tr=1.0, w_rt=1.0)(pred, target)
    assert out["x"].item() == pytest.approx(0.5)
    assert out["z"].item() == pytest.approx(2.0)
    assert out["trans"].item() == pytest.approx(2.5)  # mean_i ||p_xz - t_xz||^2 = (5 + 0) / 2
    assert out["rot"].item() == pytest.approx(0.2)
    assert out["yaw"].item() == pytest.approx(0.2)
    assert set(out) == {"loss", "trans", "rot", "x", "z", "yaw"}
    weighted = PoseLoss(w_tr=3.0, w_rt=10.0)(pred, target)
    assert weighted["loss"].item() == pytest.approx(3.0 * 2.5 + 10.0 * 0.2)
    assert weighted["trans"].item() == pytest.approx(2.5)  # parts stay unweighted
    assert PoseLoss()(pred, target)["loss"].item() == pytest.approx(2.5 + 10 * 0.2)


def test_any_leading_shape_and_shape_errors():
    loss = PoseLoss()
    pred = torch.randn(2, 5, 3)
    target = torch.randn(2, 5, 3)
    flat = loss(pred.reshape(-1, 3), target.reshape(-1, 3))
    nested = loss(pred, target)
    assert torch.allclose(flat["loss"], nested["loss"])
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        loss(torch.randn(4, 3), torch.randn(4, 2))


def test_gradients_reach_every_head():
    head = PerDofHeads(in_features=8, hidden=(16, 8))
    features = torch.randn(4, 8)
    target = torch.randn(4, 3)
    PoseLoss()(head(features), target)["loss"].backward()
    for name, mlp in head.heads.items():
        grad = mlp[0].weight.grad
        assert grad is not None and grad.abs().sum() > 0, name


def test_late_fusion_loss_adds_mean_branch_loss():
    loss = PoseLoss()
    target = torch.zeros(2, 3)
    branch = {"rgb": torch.ones(2, 3), "flow_depth": torch.zeros(2, 3)}
    out = PoseOutput(pose=torch.full((2, 3), 0.5), branch_poses=branch)
    parts = late_fusion_loss(out, target, loss, aux_weight=0.5)
    main = loss(out.pose, target)["loss"]
    aux = (loss(branch["rgb"], target)["loss"] + 0.0) / 2
    assert parts["aux"].item() == pytest.approx(aux.item())
    assert parts["loss"].item() == pytest.approx(main.item() + 0.5 * aux.item())
    assert parts["aux_flow_depth"].item() == 0.0
    plain = late_fusion_loss(PoseOutput(pose=out.pose), target, loss, aux_weight=0.5)
    assert plain["loss"].item() == pytest.approx(main.item()) and plain["aux"].item() == 0.0


def test_late_fusion_loss_trains_every_branch():
    mods = ["rgb", "flow", "depth"]
    model = LateFusion(
        mods,
        encoder=functools.partial(build_encoder, name="test_tiny"),
        head=functools.partial(PerDofHeads, hidden=(8,)),
    )
    batch = {"rgb": torch.randn(2, 3, 16, 32), "flow": torch.randn(2, 2, 16, 32)}
    batch["depth"] = torch.randn(2, 1, 16, 32)
    target = torch.randn(2, 3)
    late_fusion_loss(model(batch), target, PoseLoss(), aux_weight=0.3)["loss"].backward()
    for name, head in model.heads.items():
        assert head.heads["yaw"][0].weight.grad.abs().sum() > 0, name
