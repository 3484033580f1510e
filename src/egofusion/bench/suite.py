"""``run(settings)``: every measurement in one process, as one JSON-ready dict.

Order: GEMM peaks, Lightning vs plain, FLOPs and bf16, preprocessing (on a hand-made KITTI-size
sequence), loaders, latency, parallel jobs, peak RSS, the exported engine. Headline keys (those
of :data:`~egofusion.bench.targets.TARGETS`, with ``_min``/``_max`` for ranged ones) are lifted
to the top level; everything each measurement returned stays under ``details``.
"""

from __future__ import annotations

import os
import platform
import shutil
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from egofusion.bench.data import write_bench_sequence
from egofusion.bench.engine import measure_engine_keys
from egofusion.bench.flops import measure_flops
from egofusion.bench.gemm import machine_speed_gflops, measure_gemm_peak
from egofusion.bench.latency import measure_latency
from egofusion.bench.lightning import measure_lightning_over_plain
from egofusion.bench.loader import measure_loader
from egofusion.bench.parallel import measure_parallel_jobs
from egofusion.bench.prep import measure_prep
from egofusion.bench.rss import measure_peak_rss
from egofusion.bench.settings import BenchSettings
from egofusion.bench.targets import LATENCY_BUDGET_MS, RANGED, TARGETS, passes
from egofusion.provenance import provenance

__all__ = ["STEPS", "run", "select_steps", "host_info", "finish_host_info", "headline"]


def host_info() -> dict[str, Any]:
    import cv2
    import lightning
    import torch

    from egofusion.hardware import host_cpu

    return {
        **host_cpu(),
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch_interop_threads": torch.get_num_interop_threads(),
        "cv2_threads": cv2.getNumThreads(),
        "omp_num_threads_env": os.environ.get("OMP_NUM_THREADS"),
        "omp_wait_policy_env": os.environ.get("OMP_WAIT_POLICY"),
        # Other processes on the machine: the 1-minute load average (2 cores: > 2 is contended).
        "loadavg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        # The machine's speed now (it varies by the hour on a shared host): see the function.
        "gemm_fp32_gflops": machine_speed_gflops(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "torch": torch.__version__,
        "lightning": lightning.__version__,
        "opencv": cv2.__version__,
        "mkldnn": bool(torch.backends.mkldnn.is_available()),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cuda": bool(torch.cuda.is_available()),
    }


def finish_host_info(host: dict[str, Any]) -> dict[str, Any]:
    """``host`` (from :func:`host_info` at the start) with the machine at the end: the
    1-minute load average and the float32 GEMM speed (``*_end``)."""
    if hasattr(os, "getloadavg"):
        host["loadavg_1min_end"] = os.getloadavg()[0]
    host["gemm_fp32_gflops_end"] = machine_speed_gflops()
    return host


def headline(measurement: Mapping[str, Any]) -> dict[str, Any]:
    """The keys of ``measurement`` that are headline figures (and their ranges)."""
    out = {}
    for k, v in measurement.items():
        base = k.removesuffix("_min").removesuffix("_max")
        if k in TARGETS or (base != k and base in RANGED):
            out[k] = v
    return out


#: Every measurement, in the order it runs, with the measurements whose results it reads.
STEPS: dict[str, tuple[str, ...]] = {
    "gemm": (),
    "lightning": (),
    "flops": ("gemm",),
    "prep": (),
    "loader": ("lightning", "flops", "prep"),
    "latency": ("prep",),
    "parallel": (),
    "memory": (),
    "engine": ("gemm",),
}


def select_steps(only: Sequence[str] | None) -> list[str]:
    """The steps to run for ``only`` (None: all), with what they need, in :data:`STEPS` order."""
    if not only:
        return list(STEPS)
    unknown = sorted(set(only) - set(STEPS))
    if unknown:
        raise ValueError(f"unknown bench steps {unknown}; the steps are {', '.join(STEPS)}")
    wanted: set[str] = set()
    todo = list(only)
    while todo:
        name = todo.pop()
        if name not in wanted:
            wanted.add(name)
            todo.extend(STEPS[name])
    return [k for k in STEPS if k in wanted]


def run(
    s: BenchSettings,
    log: Callable[[str], None] | None = None,
    partial: Callable[[dict[str, Any]], None] | None = None,
    only: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The measurements with settings ``s``; returns the JSON-ready result dict.

    ``only`` names a subset of :data:`STEPS` (their prerequisites run too); ``"complete"`` is
    True only when every step ran. ``partial(result)``, if given, receives the result so far
    (``"complete": False``, the measurements done under ``details``) after each measurement,
    so that a run stopped on a loaded machine still leaves its figures behind.
    """
    import torch

    log = log or (lambda msg: None)
    steps = select_steps(only)
    t_start = time.perf_counter()
    started = time.time()
    result: dict[str, Any] = {
        "benchmark": "egofusion-bench",
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "settings": asdict(s),
        "steps": steps,
        "host": host_info(),
    }
    d: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    clock = [time.perf_counter()]

    def step(name: str, msg: str, fn: Callable[[], dict[str, Any]]) -> None:
        if name not in steps:
            return
        log(msg)
        d[name] = fn()
        now = time.perf_counter()
        seconds[name] = round(now - clock[0], 2)
        clock[0] = now
        if partial is not None:
            done = {k: {j: w for j, w in v.items() if not j.startswith("_")} for k, v in d.items()}
            partial(
                {**result, "complete": False, "details": done, "seconds_per_measurement": seconds}
            )

    work = Path(tempfile.mkdtemp(prefix="egofusion_bench_"))
    skip: tuple[str, ...] = ()
    try:
        step(
            "gemm",
            "GEMM peaks (fp32, bf16, int8)",
            lambda: measure_gemm_peak(s.gemm_n, s.gemm_repeats, s.measure_emulated),
        )
        emulated = d["gemm"]["emulated"] if "gemm" in d else {}
        skip = tuple(p for p, e in emulated.items() if e and not s.measure_emulated)
        if skip:
            log(f"emulated on this CPU, left out of the long steps: {', '.join(skip)}")
        step("lightning", "Lightning vs plain loop", lambda: measure_lightning_over_plain(s))
        step("flops", "FLOP efficiency per precision", lambda: measure_flops(s, emulated))
        full_root = full_entry = None
        if "prep" in steps:
            full_root = write_bench_sequence(
                work / "full_seq", s.prep_frames, s.paper_size, s.paper_scale, s.scan_azimuth
            )
        step("prep", "preprocessing", lambda: measure_prep(s, full_root, work))
        if "prep" in d:
            full_entry = d["prep"].pop("_entry")
        step(
            "loader",
            "data loaders",
            lambda: measure_loader(
                s,
                d["lightning"]["plain_samples_per_s_per_repeat"],
                d["flops"]["paper"]["contiguous"]["samples_per_s_per_repeat"],
                full_entry,
            ),
        )
        step("latency", "latency", lambda: measure_latency(s, full_root, full_entry, work))
        step("parallel", "parallel jobs (subprocesses)", lambda: measure_parallel_jobs(s))
        step("memory", "peak RSS (subprocess)", lambda: measure_peak_rss(s))
        if s.engine:
            step(
                "engine",
                "exported engine",
                lambda: measure_engine_keys(s.preset == "tiny", work / "engine", skip),
            )
        elif "engine" in steps:
            d["engine"] = {"engine_note": "engine figures left out: BenchSettings(engine=False)"}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    for part in d.values():
        result.update(headline(part))
    result.update(
        {
            "flops_batch_size_paper": s.paper_batch,
            "latency_budget_ms": LATENCY_BUDGET_MS,
            "cache_bytes_per_frame_preset": s.preset,
        }
    )
    if "latency" in d:
        result["latency_split_ms_full"] = _split(d["latency"]["full"])
        result["latency_split_ms_cpu_preset"] = _split(d["latency"]["cpu_preset"])
    notes = {k: v for part in d.values() for k, v in part.items() if k.endswith("_note")}
    result["notes"] = notes
    result["emulated"] = d["gemm"]["emulated"] if "gemm" in d else None
    result["skipped_precisions"] = list(skip)
    result["complete"] = steps == list(STEPS)
    result["passed"] = {
        k: passes(k, result[k]) for k, t in TARGETS.items() if t[0] is not None and k in result
    }
    result["targets"] = {k: {"op": t[0], "value": t[1]} for k, t in TARGETS.items() if t[0]}
    result["details"] = d
    result["seconds_per_measurement"] = seconds
    result["total_seconds"] = round(time.perf_counter() - t_start, 1)
    result["host"]["torch_threads_end"] = torch.get_num_threads()
    result["provenance"] = provenance(started=started)
    finish_host_info(result["host"])
    return result


def _split(lat: Mapping[str, Any]) -> dict[str, float]:
    return {
        k[:-3]: v for k, v in lat.items() if k.endswith("_ms") and not k.startswith("latency_ms")
    }
