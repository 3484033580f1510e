"""What this CPU is and which precisions it computes natively: model name, SIMD flags, probes.

Three kinds of CPU have run egofusion: one with AMX and AVX-512 BF16, an AVX-512 one without
them, and an AVX2-only AMD EPYC. bf16 matrix products are native only with ``avx512_bf16`` or
``amx_bf16``; elsewhere oneDNN converts to float32 and back, and on the AVX2 EPYC a bf16 GEMM
ran about 400x slower than float32 (0.29 against 116 GFLOP/s at n = 2048). int8 is native with
VNNI (``avx512_vnni``, ``avx_vnni``) or AMX tiles; without them fbgemm's AVX2 int8 kernels still
beat float32, so int8 counts as emulated only where a probe measures it slower than float32.

Pure Python on ``/proc/cpuinfo`` except :func:`probe_gemm_gflops`, which needs torch.
"""

from __future__ import annotations

import functools
import platform
import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "FLAGS_OF_INTEREST",
    "NATIVE_FLAGS",
    "cpu_model",
    "cpu_flags",
    "native_precision",
    "host_cpu",
    "available_cores",
    "cpu_slug",
    "probe_gemm_gflops",
    "precision_status",
    "classify",
]

#: The flags that decide speed here, in the order the host block lists them.
FLAGS_OF_INTEREST = (
    "avx2",
    "fma",
    "avx512f",
    "avx512_bf16",
    "avx512_vnni",
    "avx_vnni",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
)

#: precision -> the flags any one of which makes it native.
NATIVE_FLAGS: dict[str, tuple[str, ...]] = {
    "fp32": (),
    "bf16": ("avx512_bf16", "amx_bf16"),
    "int8": ("avx512_vnni", "avx_vnni", "amx_int8"),
}

PROBE_N = 256  # a bf16 GEMM of this size takes ~25 ms even where it is emulated 400x


@functools.cache
def _cpuinfo() -> dict[str, str]:
    """The first processor block of /proc/cpuinfo (empty where there is none, e.g. macOS)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    out: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if out:
                break
            continue
        key, _, value = line.partition(":")
        out.setdefault(key.strip(), value.strip())
    return out


def cpu_model() -> str:
    """The CPU's model name ("AMD EPYC", "Intel(R) Xeon(R) ..."), or the platform's guess."""
    return _cpuinfo().get("model name") or platform.processor() or platform.machine()


def cpu_flags() -> frozenset[str]:
    """Every feature flag of this CPU from /proc/cpuinfo (empty where unknown)."""
    return frozenset(_cpuinfo().get("flags", "").split())


def native_precision(precision: str) -> bool:
    """True where the CPU has an instruction for ``precision`` ("fp32", "bf16", "int8")."""
    if precision not in NATIVE_FLAGS:
        raise ValueError(f"precision must be one of {sorted(NATIVE_FLAGS)}, got {precision!r}")
    wanted = NATIVE_FLAGS[precision]
    return not wanted or bool(cpu_flags() & set(wanted))


def available_cores() -> int:
    """The cores this process may run on: its CPU affinity where the OS tells it (a job's
    allocation under SLURM or taskset), else the machine's count."""
    import os

    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity else os.cpu_count() or 1


def host_cpu() -> dict[str, Any]:
    """The CPU block of every result file: model, cores, the flags of interest."""
    import os

    flags = cpu_flags()
    return {
        "cpu_model": cpu_model(),
        "cpu_cores": os.cpu_count(),
        "cpu_flags": {f: f in flags for f in FLAGS_OF_INTEREST},
        "native": {p: native_precision(p) for p in NATIVE_FLAGS},
    }


def cpu_slug(machine: Mapping[str, Any]) -> str:
    """``amd-epyc-avx2``: a :func:`host_cpu` block's model name, lower case and without marks,
    clock or "Processor", then its widest vector extension (amx, avx512, avx2), as the names
    of the files in docs/results/bench/."""
    model = str(machine.get("cpu_model") or "unknown").lower()
    model = re.sub(r"\((r|tm)\)|@.*$|\b(processor|cpu)\b", " ", model)
    slug = "-".join(re.findall(r"[a-z0-9]+", model)) or "unknown"
    flags = machine.get("cpu_flags") or {}
    simd = next((s for s, f in (("amx", "amx_tile"), ("avx512", "avx512f"), ("avx2", "avx2"))
                 if flags.get(f)), None)  # fmt: skip
    return f"{slug}-{simd}" if simd else slug


def probe_gemm_gflops(precision: str, n: int = PROBE_N, repeats: int = 3) -> float:
    """Best GFLOP/s of an ``(n, n)`` product over ``repeats`` 20-ms rounds, on one thread.

    ``precision`` is "fp32" or "bf16" (``torch.mm``); the int8 products torch offers are raced
    in :mod:`egofusion.bench.gemm`. Used to tell an emulated precision from a native one by
    speed, and to put a measured factor in the warning of :func:`precision_status`.
    """
    import torch

    dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[precision]
    g = torch.Generator().manual_seed(0)
    a = torch.randn(n, n, generator=g).to(dtype)
    b = torch.randn(n, n, generator=g).to(dtype)
    out = torch.empty(n, n, dtype=dtype)

    def fn():
        return torch.mm(a, b, out=out)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a comparison of precisions; robust to a busy second core
    try:
        fn()
        rates = []
        for _ in range(repeats):
            calls, t0 = 0, time.perf_counter()
            while (dt := time.perf_counter() - t0) < 0.02 or calls == 0:
                fn()
                calls += 1
            rates.append(calls * 2.0 * n**3 / dt / 1e9)
    finally:
        torch.set_num_threads(threads)
    return max(rates)


@functools.cache
def precision_status(precision: str = "bf16") -> dict[str, Any]:
    """Is ``precision`` ("bf16") emulated here, and how much slower than float32 it multiplies.

    ``{"precision", "native", "emulated", "gflops", "gflops_fp32", "slowdown"}``: a precision is
    emulated where the CPU has no instruction for it *and* a probe GEMM runs slower than
    float32 (``slowdown`` = fp32 rate / this rate). Cached: one probe per process.
    """
    return classify(precision, probe_gemm_gflops(precision), probe_gemm_gflops("fp32"))


def classify(precision: str, rate: float, fp32: float) -> dict[str, Any]:
    """:func:`precision_status` from measured rates of ``precision`` and of float32."""
    native = native_precision(precision)
    slowdown = fp32 / rate if rate > 0 else float("inf")
    return {
        "precision": precision,
        "native": native,
        "emulated": (not native) and slowdown > 1.0,
        "gflops": rate,
        "gflops_fp32": fp32,
        "slowdown": slowdown,
        "probe_n": PROBE_N,
    }
