"""The headline figures of ``egofusion-bench``, their targets and the pass/fail rule."""

from __future__ import annotations

import math

__all__ = ["TARGETS", "RANGED", "OPTIONAL", "LATENCY_BUDGET_MS", "passes"]

LATENCY_BUDGET_MS = 100.0  # KITTI: 10 Hz camera and LiDAR

#: key -> (comparison, target, unit, description). Keys without a target are informational.
TARGETS: dict[str, tuple[str | None, float | None, str, str]] = {
    "lightning_over_plain": (">=", 0.97, "x", "Lightning / plain loop, training samples/s"),
    "loader_over_model": (">=", 3.0, "x", "train loader / model samples/s, CPU preset"),
    "loader_over_model_paper": (">=", 3.0, "x", "loader / model samples/s, 219x1152"),
    "flops_fraction_of_gemm_peak": (
        ">=",
        0.40,
        "",
        "fp32 train-step FLOP/s / fp32 GEMM peak, 219x1152",
    ),
    "flops_fraction_of_gemm_peak_channels_last": (
        ">=",
        0.40,
        "",
        "same, channels_last model and inputs",
    ),
    "flops_fraction_of_gemm_peak_cpu_preset": (None, None, "", "same at the CPU preset 27x144"),
    "train_step_fraction_of_peak": (
        ">=",
        0.60,
        "",
        "fp32 train-step FLOP/s / best fp32 GEMM probe of its repetition, 219x1152",
    ),
    "train_step_fraction_of_peak_cpu_preset": (None, None, "", "same at the CPU preset 27x144"),
    "flops_fraction_of_gemm_peak_cpu_preset_channels_last": (
        None,
        None,
        "",
        "same, channels_last, 27x144",
    ),
    "flops_fraction_of_gemm_peak_bf16": (
        None,
        None,
        "",
        "bf16 autocast step / bf16 GEMM peak, 219x1152",
    ),
    "flops_fraction_of_gemm_peak_cpu_preset_bf16": (None, None, "", "same at 27x144"),
    "gemm_peak_gflops": (None, None, "GFLOP/s", "float32 torch.mm peak"),
    "gemm_peak_gflops_bf16": (None, None, "GFLOP/s", "bfloat16 torch.mm peak"),
    "gemm_peak_gops_int8": (None, None, "GOP/s", "int8 torch._int_mm peak (int32 accumulate)"),
    "train_samples_per_s_cpu_preset_fp32": (None, None, "/s", "training samples/s, 27x144, fp32"),
    "train_samples_per_s_cpu_preset_bf16": (None, None, "/s", "same under bf16 autocast"),
    "train_samples_per_s_full_fp32": (None, None, "/s", "training samples/s, 219x1152, fp32"),
    "train_samples_per_s_full_bf16": (None, None, "/s", "same under bf16 autocast"),
    "bf16_over_fp32_cpu_preset": (
        None,
        None,
        "x",
        "bf16 autocast / fp32 training samples/s, 27x144",
    ),
    "bf16_over_fp32_full": (None, None, "x", "same at 219x1152"),
    "parallel_jobs_speedup": (None, None, "x", "2 jobs x 1 thread / 1 job x 2 threads, samples/s"),
    "prep_over_flow_only": (">=", 0.80, "x", "build_sequence_cache / DIS flow only, per pair"),
    "latency_ms_full": ("<=", LATENCY_BUDGET_MS, "ms", "raw files -> pose, 1241x376 -> 219x1152"),
    "latency_ms_cpu_preset": ("<=", LATENCY_BUDGET_MS, "ms", "raw files -> pose, 155x47 -> 27x144"),
    "latency_ms_full_engine": (
        "<=",
        LATENCY_BUDGET_MS,
        "ms",
        "same with the exported engine (egofusion.bench.engine)",
    ),
    "engine_over_torch_fp32": (None, None, "x", "engine / torch fp32 pipeline, frames/s"),
    "engine_model_fraction_of_peak": (
        ">=",
        0.70,
        "",
        "engine model pass FLOP/s / best GEMM probe of its precision in its round, 219x1152",
    ),
    "fps_full_engine": (">=", 10.0, "/s", "engine pipeline, stages overlapped across frames"),
    "fps_full_engine_over_stage_bound": (
        ">=",
        0.90,
        "x",
        "fps_full_engine / (1000 / the slowest stage's ms): 1 = stages overlap fully",
    ),
    "fps_full_engine_over_compute_bound": (
        ">=",
        0.90,
        "x",
        "fps_full_engine / min(1000 / the slowest stage's ms, cores * 1000 / the stages' "
        "CPU ms per frame summed): 1 = the stages use what the cores allow",
    ),
    "peak_rss_gib": (None, None, "GiB", "peak RSS, training 219x1152 batch 12"),
    "cache_bytes_per_frame": (None, None, "B", "cache size per frame, loader preset"),
    "cache_bytes_per_frame_full": (None, None, "B", "cache size per frame, 219x1152"),
}

#: Keys reported with ``_min`` and ``_max`` over the repetitions (ratios and latencies).
RANGED = frozenset(
    k
    for k in TARGETS
    if "_over_" in k or "fraction" in k or k.startswith("latency_ms") or k.endswith("speedup")
)

#: Keys that come from optional parts (an engine that is not installed, an int8 path that torch
#: lacks here, a precision this CPU only emulates); they are left out of the JSON, with a note,
#: when their part is missing.
OPTIONAL = frozenset(
    {
        "latency_ms_full_engine",
        "engine_over_torch_fp32",
        "fps_full_engine",
        "engine_model_fraction_of_peak",
        "fps_full_engine_over_stage_bound",
        "fps_full_engine_over_compute_bound",
        "gemm_peak_gops_int8",
        # bf16 training steps: left out where bf16 is emulated (bench/gemm.py)
        "flops_fraction_of_gemm_peak_bf16",
        "flops_fraction_of_gemm_peak_cpu_preset_bf16",
        "train_samples_per_s_cpu_preset_bf16",
        "train_samples_per_s_full_bf16",
        "bf16_over_fp32_cpu_preset",
        "bf16_over_fp32_full",
    }
)


def passes(key: str, value: float | None) -> bool | None:
    """True/False against the target of ``key``; None without a target or a finite value."""
    op, target = TARGETS[key][:2]
    if op is None or target is None or value is None or not math.isfinite(value):
        return None
    return bool(value >= target) if op == ">=" else bool(value <= target)
