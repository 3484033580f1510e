"""What the IMU branch costs a training step: every fusion stage with and without the imu.

    OMP_NUM_THREADS=1 python benchmarks/bench_imu.py [--reps 10] [--threads 1] [--out imu.json]

Each model is built from the real configs (``fusion=<stage>``, the default encoder resnet18
and per-DoF heads; ``data.modalities`` rgb, flow, depth, then the same plus imu with its
default ``cnn1d`` encoder and with ``+fusion.sequence_encoder=bilstm``) and trained on in-memory
batches of the CPU default preset's shapes (crop 27x144, batch 12; imu ``(12, 11, 6)``). The
figure is the median milliseconds of one step (forward, loss, backward, fused AdamW) over
``--reps`` steps after two warm-up steps, the arms of a stage interleaved step by step so that
load from other processes falls on all of them alike; the range is min-max over the steps.
Each imu arm's step over the stage's rgb+flow+depth step is taken step by step (paired).

Writes ``docs/results/bench/imu_<cpu>_<date>.json`` (atomically; ``--out`` elsewhere) with
the host block of ``egofusion-bench`` (1-minute load average at the start and the end), every
step's time and a provenance block.
"""

from __future__ import annotations

import argparse
import statistics
import time
from functools import partial
from pathlib import Path
from typing import Any

import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate

from egofusion.bench.report import publish
from egofusion.bench.stats import paired_ratios, spread
from egofusion.bench.suite import host_info
from egofusion.bench.timing import interleaved_ms
from egofusion.models.loss import PoseLoss

REPO = Path(__file__).resolve().parents[1]
CONF = str(REPO / "conf")
BENCH = REPO / "docs" / "results" / "bench"
BASE = "rgb+flow+depth"
H, W, B = 27, 144, 12
ARMS = {
    "rgb+flow+depth": ["data.modalities=[rgb,flow,depth]"],
    "+imu (cnn1d)": ["data.modalities=[rgb,flow,depth,imu]"],
    "+imu (bilstm)": ["data.modalities=[rgb,flow,depth,imu]", "+fusion.sequence_encoder=bilstm"],
}


def build(stage: str, overrides: list[str]) -> torch.nn.Module:
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("config", overrides=[f"fusion={stage}", *overrides])
    return instantiate(cfg.fusion, _convert_="all")


def batch_for(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    batch = {
        "rgb": torch.randn(B, 3, H, W),
        "flow": torch.randn(B, 2, H, W),
        "depth": torch.randn(B, 1, H, W),
        "target": torch.randn(B, 3),
    }
    if "imu" in model.modalities:
        batch["imu"] = torch.randn(B, 11, 6)
    return batch


def measure(stage: str, reps: int) -> dict[str, dict[str, Any]]:
    torch.manual_seed(0)
    loss = PoseLoss()
    models = {}

    def step(model, opt, batch):
        value = loss(model(batch).pose, batch["target"])["loss"]
        opt.zero_grad(set_to_none=True)
        value.backward()
        opt.step()

    steps = {}
    for name, overrides in ARMS.items():
        model = models[name] = build(stage, overrides)
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4, fused=True)
        steps[name] = partial(step, model, opt, batch_for(model))
    times = interleaved_ms(steps, reps, alternate=False)
    out = {}
    for name, ms in times.items():
        over = paired_ratios(ms, times[BASE])
        out[name] = {
            "parameters": sum(p.numel() for p in models[name].parameters()),
            "step_ms": statistics.median(ms),
            "min_ms": min(ms),
            "max_ms": max(ms),
            **spread("step_over_base", over),
            "step_ms_per_rep": ms,
            "step_over_base_per_rep": over,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--out", type=Path, help="the JSON (default: docs/results/bench/imu_<cpu>_<date>.json)"
    )
    parser.add_argument("--stages", nargs="+", default=["early", "intermediate", "late"])
    args = parser.parse_args()
    started = time.time()
    torch.set_num_threads(args.threads)
    host = host_info()  # after the thread count is set: the block records it
    results = {stage: measure(stage, args.reps) for stage in args.stages}
    result = {
        "benchmark": "bench_imu",
        "input_hw": [H, W],
        "batch_size": B,
        "imu_window": [11, 6],
        "threads": args.threads,
        "reps": args.reps,
        "arms": dict(ARMS),
        "base": BASE,
        "stages": results,
        "host": host,
    }
    print(f"CPU: {host['cpu_model']}, torch threads {args.threads}, {args.reps} steps an arm")
    print(f"{'stage':<14}{'arm':<16}{'parameters':>12}{'step ms':>9}{'range ms':>14}{'vs base':>9}")
    for stage, arms in results.items():
        for name, r in arms.items():
            span = f"{r['min_ms']:.0f}-{r['max_ms']:.0f}"
            print(
                f"{stage:<14}{name:<16}{r['parameters']:>12,}{r['step_ms']:>9.1f}{span:>14}"
                f"{r['step_over_base']:>8.2f}x"
            )
    publish(result, "imu", BENCH, out=args.out, started=started)


if __name__ == "__main__":
    main()
