"""Where a training step's time goes at the CPU preset: forward+backward vs the optimizer step,
for AdamW's default (foreach), fused and per-tensor implementations.

    python benchmarks/bench_optimizer_step.py

The default model (intermediate fusion, 2x resnet18, per-DoF heads), batch 12 at 27x144;
medians of 8 steps after 2 warm-up steps. This is the measurement behind `fused: true` in
conf/optimizer/*.yaml.
"""

from __future__ import annotations

import functools
import statistics
import time

import torch

from egofusion.models.encoders import build_encoder
from egofusion.models.fusion import IntermediateFusion
from egofusion.models.heads import PerDofHeads
from egofusion.models.loss import PoseLoss


def main() -> None:
    torch.manual_seed(0)
    B, H, W = 12, 27, 144
    model = IntermediateFusion(
        modalities=["rgb", "flow", "depth"],
        encoder=functools.partial(build_encoder, name="resnet18"),
        head=functools.partial(PerDofHeads),
    )
    batch = {
        "rgb": torch.randn(B, 3, H, W),
        "flow": torch.randn(B, 2, H, W),
        "depth": torch.randn(B, 1, H, W),
    }
    target, loss = torch.randn(B, 3), PoseLoss()
    for name, kwargs in (
        ("foreach (default)", {}),
        ("fused", {"fused": True}),
        ("per-tensor", {"foreach": False}),
    ):
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4, **kwargs)
        fb, st = [], []
        for i in range(10):
            t0 = time.perf_counter()
            value = loss(model(batch).pose, target)["loss"]
            opt.zero_grad()
            value.backward()
            t1 = time.perf_counter()
            opt.step()
            t2 = time.perf_counter()
            if i >= 2:
                fb.append(t1 - t0)
                st.append(t2 - t1)
        print(
            f"AdamW {name:<18} forward+backward {statistics.median(fb) * 1e3:6.0f} ms   "
            f"optimizer step {statistics.median(st) * 1e3:6.0f} ms"
        )


if __name__ == "__main__":
    main()
