"""Training throughput and parameter count of every fusion stage at the CPU default preset.

    python benchmarks/bench_fusion.py [--reps 8] [--json OUT.json]

Each model is built from the real configs (`fusion=<stage>`, default encoder resnet18 and
per-DoF heads) and trained on in-memory batches of the default preset's crop (27x144, batch
12; DeepVO: windows of 5 frame pairs, so one sample is one window). The figure is the median
samples/s over `--reps` steps after two warm-up steps (forward, loss, backward, fused AdamW).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate

from egofusion.models.loss import PoseLoss

CONF = str(Path(__file__).resolve().parents[1] / "conf")
H, W, B = 27, 144, 12


def build(stage: str) -> torch.nn.Module:
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("config", overrides=[f"fusion={stage}"])
    return instantiate(cfg.fusion, _convert_="all")


def batch_for(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    window = getattr(model, "window", 1)
    if window > 1:  # DeepVO: (B, T, 3, H, W) pairs
        shape = (B, window)
        return {
            "rgb": torch.randn(*shape, 3, H, W),
            "rgb_next": torch.randn(*shape, 3, H, W),
            "target": torch.randn(*shape, 3),
        }
    return {
        "rgb": torch.randn(B, 3, H, W),
        "flow": torch.randn(B, 2, H, W),
        "depth": torch.randn(B, 1, H, W),
        "target": torch.randn(B, 3),
    }


def measure(stage: str, reps: int) -> dict[str, float]:
    torch.manual_seed(0)
    model = build(stage)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, fused=True)
    loss = PoseLoss()
    batch = batch_for(model)
    times = []
    for i in range(reps + 2):
        t0 = time.perf_counter()
        out = model(batch)
        value = loss(out.pose, batch["target"])["loss"]
        opt.zero_grad(set_to_none=True)
        value.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    step = statistics.median(times)
    return {
        "parameters": sum(p.numel() for p in model.parameters()),
        "step_ms": step * 1000,
        "samples_per_s": B / step,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=8)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--stages", nargs="+", default=["early", "intermediate", "late", "deepvo"])
    args = parser.parse_args()
    results = {stage: measure(stage, args.reps) for stage in args.stages}
    print(f"{'stage':<14}{'parameters':>14}{'step ms':>10}{'samples/s':>11}")
    for stage, r in results.items():
        print(f"{stage:<14}{r['parameters']:>14,}{r['step_ms']:>10.0f}{r['samples_per_s']:>11.1f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
