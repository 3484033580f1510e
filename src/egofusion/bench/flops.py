"""FLOP efficiency and bf16 speed of one training step, at the CPU preset and at 219x1152.

FLOPs of one step are counted by ``FlopCounterMode`` over forward + backward (the same count
for every precision: it follows the shapes) and divided by the measured time of the whole step
(zero_grad, forward, loss, backward, fused AdamW). Four variants run interleaved, step by step:
``contiguous`` and ``channels_last`` in float32, ``bf16`` and ``bf16_channels_last`` under
``torch.autocast("cpu", dtype=torch.bfloat16)``. In every repetition the fp32 and bf16 GEMM
peaks are measured again between the steps, and each variant's FLOP/s is taken against the
peak of its own precision from the same repetition: load from other processes on a shared
machine then weighs on both sides of the fraction alike. ``train_step_fraction_of_peak`` puts
the default step (float32, contiguous) against the *best* of its repetition's GEMM probes
instead: the share of what the chip could do at that moment that a training step uses (the
run's best would hold a step to another moment's speed, and a shared machine's moves). A
precision the GEMM step found emulated (bf16 without AVX-512 BF16 or AMX) is left out, with
``bf16_training_note``: its steps would take minutes and measure the emulation.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping
from typing import Any

from egofusion.bench.gemm import GemmTimer
from egofusion.bench.models import (
    build_model,
    crop_hw,
    optimizer_factory,
    pose_loss,
    random_batch,
    to_channels_last,
    train_step,
)
from egofusion.bench.settings import BenchSettings
from egofusion.bench.stats import median, paired_ratios, ratio, spread

__all__ = ["VARIANTS", "step_flops", "flops_at", "measure_flops"]

#: variant -> (precision, channels_last)
VARIANTS: dict[str, tuple[str, bool]] = {
    "contiguous": ("fp32", False),
    "channels_last": ("fp32", True),
    "bf16": ("bf16", False),
    "bf16_channels_last": ("bf16", True),
}


def step_flops(model, batch) -> int:
    """FLOPs of forward + backward of one float32 training step on ``batch``."""
    from torch.utils.flop_counter import FlopCounterMode

    loss_fn = pose_loss()
    model.train()
    model.zero_grad(set_to_none=True)
    with FlopCounterMode(display=False) as counter:
        out = model(batch)
        loss_fn(out.pose, batch["target"])["loss"].backward()
    model.zero_grad(set_to_none=True)
    return int(counter.get_total_flops())


def flops_at(
    s: BenchSettings,
    hw: tuple[int, int],
    batch_size: int,
    repeats: int,
    precisions: tuple[str, ...] = ("fp32", "bf16"),
) -> dict[str, Any]:
    """Step times, samples/s and FLOP efficiency of the variants in ``precisions``."""
    import torch

    torch.manual_seed(0)
    base = build_model(s.encoder)
    batch = random_batch(batch_size, hw)
    flops = step_flops(base, batch)
    variants = {}
    for name, (precision, cl) in VARIANTS.items():
        if precision not in precisions:
            continue
        model = copy.deepcopy(base)
        b = batch
        if cl:
            model = model.to(memory_format=torch.channels_last)
            b = to_channels_last(batch)
        model.train()
        opt = optimizer_factory()(params=model.parameters())
        variants[name] = {"model": model, "batch": b, "opt": opt, "precision": precision}
        variants[name].update(times=[], peaks=[], best=[])
    loss_fn = pose_loss()
    for v in variants.values():  # warm-up: allocator, oneDNN primitives, AdamW state
        train_step(v["model"], loss_fn, v["opt"], v["batch"], v["precision"])
    gemms = {p: GemmTimer(s.gemm_n, p) for p in precisions}
    for g in gemms.values():
        g.fn()
    peaks: dict[str, list[float]] = {p: [] for p in gemms}
    best: dict[str, list[float]] = {p: [] for p in gemms}
    for r in range(repeats):
        for p, g in gemms.items():
            probes = [g.gflops() for _ in range(3)]
            peaks[p].append(median(probes))
            best[p].append(max(probes))
        order = list(variants.values())
        for v in order if r % 2 == 0 else order[::-1]:
            v["times"].append(time_step(v, loss_fn))
            v["peaks"].append(peaks[v["precision"]][-1])
            v["best"].append(best[v["precision"]][-1])
    out: dict[str, Any] = {
        "input_hw": list(hw),
        "batch_size": batch_size,
        "flops_per_step": flops,
        "gflops_per_sample": flops / batch_size / 1e9,
        "repeats": repeats,
        "gemm_gflops_interleaved": {p: median(x) for p, x in peaks.items()},
        "gemm_gflops_per_repeat": {p: [round(y, 1) for y in x] for p, x in peaks.items()},
    }
    out["gemm_gflops_best"] = {p: max(x) for p, x in best.items()}
    out["gemm_gflops_best_per_repeat"] = {p: [round(y, 1) for y in x] for p, x in best.items()}
    for name, v in variants.items():
        t = median(v["times"])
        fractions = [flops / ti / 1e9 / pk for ti, pk in zip(v["times"], v["peaks"], strict=True)]
        of_best = [flops / ti / 1e9 / pk for ti, pk in zip(v["times"], v["best"], strict=True)]
        out[name] = {
            "precision": v["precision"],
            "step_s": t,
            "samples_per_s": batch_size / t,
            "samples_per_s_per_repeat": [batch_size / ti for ti in v["times"]],
            "gflops_per_s": flops / t / 1e9,
            **spread("fraction_of_gemm_peak", fractions),
            **spread("fraction_of_best_peak", of_best),
            "step_times_s": [round(x, 4) for x in v["times"]],
        }
    t_fp32, t_cl = variants["contiguous"]["times"], variants["channels_last"]["times"]
    out.update(spread("channels_last_speedup", paired_ratios(t_fp32, t_cl)))
    if "bf16" in variants:
        out.update(spread("bf16_over_fp32", paired_ratios(t_fp32, variants["bf16"]["times"])))
        out.update(
            spread(
                "bf16_channels_last_over_fp32",
                paired_ratios(t_fp32, variants["bf16_channels_last"]["times"]),
            )
        )
    return out


def time_step(v: dict[str, Any], loss_fn) -> float:
    """Seconds of one training step of variant ``v``."""
    t0 = time.perf_counter()
    train_step(v["model"], loss_fn, v["opt"], v["batch"], v["precision"])
    return time.perf_counter() - t0


def _lift(
    prefix: str, name: str, at: dict[str, Any], key: str = "fraction_of_gemm_peak"
) -> dict[str, float]:
    """``key{,_min,_max}`` of variant ``name`` as ``prefix{,_min,_max}``."""
    v = at[name]
    return {prefix + sfx: v[key + sfx] for sfx in ("", "_min", "_max")}


def measure_flops(s: BenchSettings, emulated: Mapping[str, bool] | None = None) -> dict[str, Any]:
    """Both resolutions; ``emulated`` (from the GEMM step) leaves emulated precisions out."""
    emulated = dict(emulated or {})
    skip = {p for p, e in emulated.items() if e and not s.measure_emulated}
    precisions = tuple(p for p in ("fp32", "bf16") if p not in skip)
    cpu_hw = crop_hw(s.cpu_size, s.cpu_scale)
    cpu = flops_at(s, cpu_hw, s.batch_size, max(3, s.flops_repeats), precisions)
    paper_hw = crop_hw(s.paper_size, s.paper_scale)
    paper = flops_at(s, paper_hw, s.paper_batch, s.flops_repeats, precisions)
    out: dict[str, Any] = {}
    for at, tag in ((paper, ""), (cpu, "_cpu_preset")):
        base = f"flops_fraction_of_gemm_peak{tag}"
        out.update(_lift(base, "contiguous", at))
        out.update(_lift(f"{base}_channels_last", "channels_last", at))
        if "bf16" in at:
            out.update(_lift(f"{base}_bf16", "bf16", at))
        # The training step as Lightning runs it by default (float32, contiguous) against the
        # best GEMM probe of its repetition: what fraction of the chip the step uses (issue 24).
        out.update(
            _lift(f"train_step_fraction_of_peak{tag}", "contiguous", at, "fraction_of_best_peak")
        )
    for at, tag in ((cpu, "cpu_preset"), (paper, "full")):
        out[f"train_samples_per_s_{tag}_fp32"] = at["contiguous"]["samples_per_s"]
        if "bf16" in at:
            out[f"train_samples_per_s_{tag}_bf16"] = at["bf16"]["samples_per_s"]
            for sfx in ("", "_min", "_max"):
                out[f"bf16_over_fp32_{tag}{sfx}"] = at[f"bf16_over_fp32{sfx}"]
    if "bf16" in paper:
        out["bf16_channels_last_over_fp32_full"] = paper["bf16_channels_last_over_fp32"]
    else:
        out["bf16_training_note"] = (
            "bf16 training steps left out: bf16 is emulated on this CPU (see the GEMM step's "
            "bf16_note); egofusion-bench --measure-emulated runs them anyway"
        )
    out["channels_last_speedup_full"] = ratio(
        paper["contiguous"]["step_s"], paper["channels_last"]["step_s"]
    )
    return {**out, "paper": paper, "cpu_preset": cpu, "precisions": list(precisions)}
