"""The default network, loss, optimiser and batches that every training measurement uses.

The model is conf/'s default (intermediate fusion, rgb | flow+depth, 2 encoders, PerDofHeads),
the loss and optimiser those of conf/config.yaml and conf/optimizer/adamw.yaml (fused AdamW).
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Mapping
from typing import Any

__all__ = [
    "build_model",
    "pose_loss",
    "optimizer_factory",
    "random_batch",
    "to_channels_last",
    "train_step",
    "precision_context",
    "crop_hw",
    "batch_loader",
]


def build_model(encoder: str = "resnet18"):
    """The default network of conf/: intermediate fusion, rgb | flow+depth, PerDofHeads."""
    from egofusion.models.encoders import build_encoder
    from egofusion.models.fusion import IntermediateFusion
    from egofusion.models.heads import PerDofHeads

    return IntermediateFusion(
        modalities=("rgb", "flow", "depth"),
        encoder=functools.partial(build_encoder, name=encoder, pretrained=False),
        head=functools.partial(PerDofHeads, hidden=(2048, 512), dropout=0.3),
        grouping="paper",
    )


def pose_loss():
    from egofusion.models.loss import PoseLoss

    return PoseLoss(w_tr=1.0, w_rt=10.0)  # conf/config.yaml


def optimizer_factory():
    import torch

    # conf/optimizer/adamw.yaml, fused as there (one kernel for the whole update).
    return functools.partial(torch.optim.AdamW, lr=1e-4, weight_decay=1e-2, fused=True)


def random_batch(batch: int, hw: tuple[int, int], seed: int = 0) -> dict[str, Any]:
    """A training batch like the data module's: rgb (B,3,H,W), flow (B,2,H,W), depth, target."""
    import torch

    g = torch.Generator().manual_seed(seed)
    h, w = hw
    return {
        "rgb": torch.randn(batch, 3, h, w, generator=g),
        "flow": torch.randn(batch, 2, h, w, generator=g),
        "depth": torch.randn(batch, 1, h, w, generator=g),
        "target": torch.randn(batch, 3, generator=g) * torch.tensor([0.05, 1.0, 0.01]),
    }


def to_channels_last(batch: Mapping[str, Any]) -> dict[str, Any]:
    import torch

    return {
        k: v.contiguous(memory_format=torch.channels_last)
        if isinstance(v, torch.Tensor) and v.dim() == 4
        else v
        for k, v in batch.items()
    }


def precision_context(precision: str):
    """``"fp32"``: nothing; ``"bf16"``: CPU autocast to bfloat16 (Lightning's bf16-mixed)."""
    import torch

    if precision == "fp32":
        return contextlib.nullcontext()
    if precision == "bf16":
        return torch.autocast("cpu", dtype=torch.bfloat16)
    raise ValueError(f"precision must be 'fp32' or 'bf16', got {precision!r}")


def train_step(model, loss_fn, optimizer, batch, precision: str = "fp32") -> None:
    """zero_grad, forward (and loss) under ``precision``, backward, optimiser step."""
    optimizer.zero_grad(set_to_none=True)
    with precision_context(precision):
        out = model(batch)
    loss = loss_fn(out.pose.float(), batch["target"])["loss"]
    loss.backward()
    optimizer.step()


def crop_hw(size: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(h, w)`` of the Eigen crop of a ``size`` ``(W, H)`` frame at ``scale``."""
    from egofusion.data.crop import eigen_crop_box

    _, _, h, w = eigen_crop_box(size, scale)
    return h, w


class _ListDataset:
    """Pre-materialised batches as a map-style dataset (used with ``batch_size=None``)."""

    def __init__(self, batches: list[dict[str, Any]]) -> None:
        self.batches = batches

    def __len__(self) -> int:
        return len(self.batches)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.batches[i]


def batch_loader(batches: list[dict[str, Any]]):
    """A DataLoader yielding ``batches`` in order; each item already is a batch."""
    from torch.utils.data import DataLoader

    return DataLoader(_ListDataset(batches), batch_size=None, shuffle=False, num_workers=0)
