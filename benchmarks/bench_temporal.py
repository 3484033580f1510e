"""What temporal context costs per training step: temporal=none vs gru vs transformer.

    OMP_NUM_THREADS=1 python benchmarks/bench_temporal.py [--repeats 7] [--steps 3]
        [--out temporal.json]

One training step (zero_grad, forward, loss on every pair, backward, fused AdamW) of the
default model (intermediate fusion, two ResNet18s, per-DoF heads; ``egofusion.bench.models``)
at the CPU preset's crop (27x144), on random batches, one torch thread:

- ``none_b12``: the per-pair model on a batch of 12 pairs (its training step at data.batch_size=12);
- ``none_b60``: the per-pair model on 60 pairs, as many as a window batch holds;
- ``gru``, ``transformer``: ``TemporalFusion`` over the same stage (the values of
  conf/temporal/<kind>.yaml), 12 windows of 5 pairs.

Arms are interleaved repetition by repetition (load on the machine weighs on all alike);
reported: the median step ms with its range, ms per pair, each temporal arm's step over
``none_b60``'s (the same 60 pairs in one step) and its epoch over the per-pair model's at 12
pairs a step (one window step against T ``none_b12`` steps), both paired per repetition.
``temporal_layers_only`` times the wrapper's own layers (forward + backward on (12, 5, F)
features) apart, since on a loaded machine their few milliseconds drown in the encoders' spread.

Writes ``docs/results/bench/temporal_<cpu>_<date>.json`` (atomically; ``--out`` elsewhere) with
the host block of ``egofusion-bench`` (1-minute load average at the start and the end), every
repetition's step and ratio and a provenance block; docs/CONFIGURATION.md's temporal cost
block is generated from the newest such file (``python -m egofusion.report.docs_tables --write``).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from functools import partial
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf" / "temporal"
BENCH = REPO / "docs" / "results" / "bench"
HW = (27, 144)  # the CPU preset's crop (benchmarks/bench_train_step.py --size cpu)
BATCH, WINDOW = 12, 5
ARMS = ("none_b12", "none_b60", "gru", "transformer")


def temporal_arguments(kind: str) -> dict:
    """The TemporalFusion arguments of conf/temporal/<kind>.yaml (window set here)."""
    node = yaml.safe_load((CONF / f"{kind}.yaml").read_text())["fusion"]["temporal"]
    return {k: v for k, v in node.items() if not k.startswith("_") and k != "window"}


def window_batch(batch: int, window: int, hw: tuple[int, int], seed: int = 0) -> dict:
    """A window batch like the data module's: each tensor (B, T, ...)."""
    from egofusion.bench.models import random_batch

    flat = random_batch(batch * window, hw, seed=seed)
    return {k: v.reshape(batch, window, *v.shape[1:]) for k, v in flat.items()}


def build(arm: str, stage):
    from egofusion.bench.models import optimizer_factory, random_batch
    from egofusion.models.temporal import TemporalFusion

    stage = copy.deepcopy(stage)
    if arm.startswith("none"):
        model, batch = stage, random_batch(int(arm.split("_b")[1]), HW)
    else:
        model = TemporalFusion(stage, window=WINDOW, **temporal_arguments(arm))
        batch = window_batch(BATCH, WINDOW, HW)
    model.train()
    return model, optimizer_factory()(params=model.parameters()), batch


def layers_ms(kind: str, stage, repeats: int, steps: int = 20) -> list[float]:
    """Forward + backward of the temporal layers alone (LayerNorm, projections, GRU or
    Transformer) on a window batch's fused features (12, 5, F): what the wrapper adds to the
    per-pair model's step, without the encoders' noise."""
    import torch

    from egofusion.models.temporal import TemporalFusion

    model = TemporalFusion(copy.deepcopy(stage), window=WINDOW, **temporal_arguments(kind))
    model.train()
    feats = torch.randn(BATCH, WINDOW, stage.in_features, requires_grad=True)

    def once() -> None:
        ctx = model._context(model.in_proj(feats))
        (feats + model.out_proj(model.dropout(ctx))).square().mean().backward()

    for _ in range(3):
        once()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            once()
        out.append(1e3 * (time.perf_counter() - t0) / steps)
    return out


def main(argv: list[str] | None = None) -> int:
    import torch

    from egofusion.bench.models import build_model, pose_loss, train_step
    from egofusion.bench.report import publish
    from egofusion.bench.stats import paired_ratios, spread
    from egofusion.bench.suite import host_info
    from egofusion.bench.timing import interleaved_ms

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--steps", type=int, default=3, help="timed steps per repetition")
    p.add_argument(
        "--out", type=Path, help="the JSON (default: docs/results/bench/temporal_<cpu>_<date>.json)"
    )
    a = p.parse_args(argv)
    started = time.time()
    torch.set_num_threads(1)
    host = host_info()  # after the thread count is set: the block records it
    print(json.dumps({"host": host}), file=sys.stderr)
    torch.manual_seed(0)
    stage = build_model("resnet18")
    loss_fn = pose_loss()
    runs = {}
    for arm in ARMS:
        model, opt, batch = build(arm, stage)
        runs[arm] = {"model": model, "opt": opt, "batch": batch}
    times = interleaved_ms(
        {
            arm: partial(train_step, v["model"], loss_fn, v["opt"], v["batch"])
            for arm, v in runs.items()
        },
        a.repeats,
        steps=a.steps,
        progress=lambda r: print(f"repeat {r}/{a.repeats} done", file=sys.stderr),
    )
    for arm, ms in times.items():
        runs[arm]["ms"] = ms
    result = {
        "benchmark": "bench_temporal",
        "model": "intermediate fusion, rgb | flow+depth, 2x resnet18, per-DoF heads",
        "input_hw": list(HW),
        "batch_size": BATCH,
        "window": WINDOW,
        "features": stage.in_features,
        "threads": torch.get_num_threads(),
        "steps_per_repeat": a.steps,
        "repeats": a.repeats,
        "temporal": {k: temporal_arguments(k) for k in ("gru", "transformer")},
        "arms": {},
    }
    base, per_pair = runs["none_b60"]["ms"], runs["none_b12"]["ms"]
    per_pair_epoch = [WINDOW * x for x in per_pair]  # T steps of 12 pairs: one window step's
    for arm in ARMS:
        ms = runs[arm]["ms"]
        pairs = runs[arm]["batch"]["target"].shape[:-1].numel()
        over_b60 = paired_ratios(ms, base)
        entry = {
            "pairs_per_step": pairs,
            "parameters": sum(p.numel() for p in runs[arm]["model"].parameters()),
            **spread("step_ms", ms),
            "ms_per_pair": spread("step_ms", ms)["step_ms"] / pairs,
            **spread("step_over_none_b60", over_b60),
            "step_ms_per_repeat": ms,
            "step_over_none_b60_per_repeat": over_b60,
        }
        if arm in ("gru", "transformer"):
            over_epoch = paired_ratios(ms, per_pair_epoch)
            entry |= {
                **spread("epoch_over_none_b12", over_epoch),
                "epoch_over_none_b12_per_repeat": over_epoch,
            }
        result["arms"][arm] = entry
    result["temporal_layers_only"] = {}
    for kind in ("gru", "transformer"):
        ms = layers_ms(kind, stage, a.repeats)
        result["temporal_layers_only"][kind] = {
            **spread("fwd_bwd_ms", ms),
            "fwd_bwd_ms_per_repeat": ms,
        }
    result["host"] = host

    print(f"CPU: {host['cpu_model']}, 1 thread, {a.repeats} repeats x {a.steps} steps")
    for arm, v in result["arms"].items():
        epoch = (
            f"  epoch x{v['epoch_over_none_b12']:.3f} of none_b12"
            if "epoch_over_none_b12" in v
            else ""
        )
        print(
            f"{arm:12s} {v['step_ms']:8.1f} ms [{v['step_ms_min']:.1f} .. {v['step_ms_max']:.1f}]"
            f"  {v['ms_per_pair']:6.2f} ms/pair  x{v['step_over_none_b60']:.3f} of none_b60"
            f"{epoch}  {v['parameters'] / 1e6:.2f} M params"
        )
    for kind, v in result["temporal_layers_only"].items():
        print(
            f"{kind:12s} temporal layers alone: {v['fwd_bwd_ms']:.2f} ms "
            f"[{v['fwd_bwd_ms_min']:.2f} .. {v['fwd_bwd_ms_max']:.2f}] forward + backward"
        )
    publish(result, "temporal", BENCH, out=a.out, started=started)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
