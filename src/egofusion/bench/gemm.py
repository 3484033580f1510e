"""GEMM peaks of this machine per precision: float32, bfloat16 and int8 ``torch`` matmuls.

Model FLOP rates are reported against the peak of the precision they ran in (issue 15): an
fp32 step against the fp32 ``torch.mm``, a bf16-autocast step against the bf16 one. The int8
peak (the fastest of ``torch._int_mm`` and oneDNN/x86 quantized ``Linear``, int32
accumulation, raced at a small size first) is what an int8 engine could reach.

Every precision is first probed at ``PROBE_N`` beside float32. One the CPU only emulates
(:func:`egofusion.hardware.classify`: no instruction for it and slower than float32, as bf16
without AVX-512 BF16 or AMX) keeps that brief probe as its figure, is marked in
``emulated``, and the suite leaves it out of the steps that would take minutes (issue 24: on
an AVX2-only EPYC a bf16 GEMM at n = 2048 ran at 0.29 GFLOP/s, and the peak step alone took
7 minutes).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import Any

from egofusion.bench.stats import median
from egofusion.hardware import NATIVE_FLAGS, classify

__all__ = ["GemmTimer", "PROBE_N", "int8_matmul", "machine_speed_gflops", "measure_gemm_peak"]


class GemmTimer:
    """One ``(n, n) @ (n, n)`` product of ``dtype`` (``"fp32"``, ``"bf16"`` or ``"int8"``).

    ``gflops()`` times it once and returns GFLOP/s (GOP/s for int8); ``fn`` is the product.
    """

    def __init__(self, n: int, dtype: str) -> None:
        import torch

        self.n, self.dtype = n, dtype
        g = torch.Generator().manual_seed(0)
        if dtype in ("fp32", "bf16"):
            tdtype = torch.float32 if dtype == "fp32" else torch.bfloat16
            a = torch.randn(n, n, generator=g).to(tdtype)
            b = torch.randn(n, n, generator=g).to(tdtype)
            out = torch.empty(n, n, dtype=tdtype)
            self.fn: Callable[[], Any] = lambda: torch.mm(a, b, out=out)
            self.method = f"torch.mm {tdtype}"
        elif dtype == "int8":
            self.fn, self.method = int8_matmul(n)
        else:
            raise ValueError(f"GemmTimer: dtype must be fp32, bf16 or int8, got {dtype!r}")

    def gflops(self) -> float:
        t0 = time.perf_counter()
        self.fn()
        return 2.0 * self.n**3 / (time.perf_counter() - t0) / 1e9

    def gflops_over(self, seconds: float) -> float:
        """GFLOP/s of as many products as fit in ``seconds`` (at least one): small sizes."""
        calls, t0 = 0, time.perf_counter()
        while True:
            self.fn()
            calls += 1
            dt = time.perf_counter() - t0
            if dt >= seconds:
                return calls * 2.0 * self.n**3 / dt / 1e9


def machine_speed_gflops(n: int = 1024, rounds: int = 5, seconds: float = 0.1) -> float:
    """Median float32 GFLOP/s of ``(n, n)`` products at this process's torch threads.

    The machine's speed when a result file was made, in every bench file's host block
    (``gemm_fp32_gflops`` at the start, ``gemm_fp32_gflops_end`` at the end; about a second
    each). A shared or throttled machine runs at different speeds at different hours: two
    files' timings compare only where their probes agree, or as ratios of them.
    """
    timer = GemmTimer(n, "fp32")
    timer.fn()  # warm-up: oneDNN's primitive, the pages of a, b, out
    return median(timer.gflops_over(seconds) for _ in range(rounds))


PROBE_N = 256  # size at which the int8 candidates are raced before the real timing


def _int8_candidates(n: int) -> list[tuple[Callable[[], Any], str]]:
    """Every int8 x int8 -> int32 product torch offers here, at size ``n``.

    ``torch._int_mm`` first, then a quantized ``Linear`` for each quantized engine (oneDNN uses
    AMX/VNNI int8 tiles, x86/fbgemm VNNI). A candidate that raises is left out.
    """
    import torch

    g = torch.Generator().manual_seed(0)
    a = torch.randint(-128, 128, (n, n), dtype=torch.int8, generator=g)
    b = torch.randint(-128, 128, (n, n), dtype=torch.int8, generator=g)
    out: list[tuple[Callable[[], Any], str]] = []
    try:
        small = a[:32, :32].contiguous()
        torch._int_mm(small, small)  # does it run at all (cheap at any n)
        out.append(((lambda: torch._int_mm(a, b)), "torch._int_mm int8 -> int32"))
    except (RuntimeError, AttributeError, NotImplementedError):
        pass
    try:
        import torch.ao.nn.quantized as nnq
    except ImportError:
        return out
    supported = set(torch.backends.quantized.supported_engines)
    for engine in ("onednn", "x86", "fbgemm"):
        if engine not in supported:
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # quantized tensors are deprecated in torch 2.x
                previous = torch.backends.quantized.engine
                torch.backends.quantized.engine = engine
                lin = nnq.Linear(n, n)
                lin.set_weight_bias(torch.quantize_per_tensor(b.float(), 0.1, 0, torch.qint8), None)
                x = torch.quantize_per_tensor(a.float(), 0.1, 128, torch.quint8)
                lin(x)
                torch.backends.quantized.engine = previous
        except (RuntimeError, AttributeError, NotImplementedError):
            continue

        def run(lin=lin, x=x, engine=engine):
            import torch

            previous = torch.backends.quantized.engine
            torch.backends.quantized.engine = engine
            try:
                return lin(x)
            finally:
                torch.backends.quantized.engine = previous

        out.append((run, f"torch.ao.nn.quantized.Linear ({engine})"))
    return out


def int8_matmul(n: int) -> tuple[Callable[[], Any], str]:
    """The fastest int8 product here (see :func:`_int8_candidates`), raced at ``PROBE_N``.

    The race matters: on some CPU builds ``torch._int_mm`` is a reference loop (under 1 GOP/s
    where oneDNN's quantized Linear reaches ~100), and timing it at full size takes minutes.
    Raises ``RuntimeError`` where torch has no int8 matmul at all.
    """
    probes = _int8_candidates(PROBE_N)
    if not probes:
        raise RuntimeError("neither torch._int_mm nor a quantized Linear runs here")
    best, best_time = None, float("inf")
    for fn, method in probes:
        fn()
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        if dt < best_time:
            best, best_time = method, dt
    for fn, method in _int8_candidates(n):
        if method == best:
            return fn, method
    raise RuntimeError(f"int8 candidate {best} ran at n={PROBE_N} but not at n={n}")


def measure_gemm_peak(
    n: int = 2048, repeats: int = 10, measure_emulated: bool = False
) -> dict[str, Any]:
    """Median GFLOP/s of ``(n, n)`` matmuls per precision, default threads, after 2 warm-ups.

    Keys: ``gemm_peak_gflops`` (fp32), ``gemm_peak_gflops_bf16``, ``gemm_peak_gops_int8``
    (absent, with ``int8_note``, where torch has no int8 CPU matmul here); ``emulated``
    (precision -> bool, see the module docstring) and ``probe`` (each precision's rate at
    ``PROBE_N`` on one thread, next to float32's). An emulated precision's peak is its probe figure, at
    ``PROBE_N``, unless ``measure_emulated``; ``sizes`` says which n each figure comes from.
    """
    import torch

    probe_timers: dict[str, GemmTimer] = {
        "fp32": GemmTimer(PROBE_N, "fp32"),
        "bf16": GemmTimer(PROBE_N, "bf16"),
    }
    notes: dict[str, str] = {}
    try:
        probe_timers["int8"] = GemmTimer(PROBE_N, "int8")
    except RuntimeError as e:
        notes["int8_note"] = f"no int8 matmul in torch {torch.__version__} on this CPU: {e}"
    # On one thread: the probe compares precisions, and at this size a second OpenMP thread
    # on a busy core made float32 30x slower here (barrier waits), not the bf16 one.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for t in probe_timers.values():
            t.gflops_over(0.02)  # warm-up: oneDNN primitives, the int8 engine
        samples: dict[str, list[float]] = {k: [] for k in probe_timers}
        for _ in range(3):  # interleaved rounds, best of three: a peak
            for k, t in probe_timers.items():
                samples[k].append(t.gflops_over(0.02))
    finally:
        torch.set_num_threads(threads)
    probe = {k: max(v) for k, v in samples.items()}
    status = {k: classify(k, probe[k], probe["fp32"]) for k in probe if k != "fp32"}
    emulated = {k: bool(v["emulated"]) for k, v in status.items()}
    full = [k for k in probe if k == "fp32" or measure_emulated or not emulated[k]]
    timers: dict[str, GemmTimer] = {k: GemmTimer(n, k) for k in full}
    for t in timers.values():
        t.fn()
        t.fn()
    rates: dict[str, list[float]] = {k: [] for k in timers}
    for _ in range(repeats):  # interleaved, so load on the machine weighs on all alike
        for k, t in timers.items():
            rates[k].append(t.gflops())
    names = {
        "fp32": "gemm_peak_gflops",
        "bf16": "gemm_peak_gflops_bf16",
        "int8": "gemm_peak_gops_int8",
    }
    out: dict[str, Any] = {names[k]: median(v) for k, v in rates.items()}
    for k in emulated:
        if k not in rates:
            out[names[k]] = probe[k]
            notes[f"{k}_note"] = (
                f"{k} is emulated on this CPU (no {' / '.join(NATIVE_FLAGS[k])}): "
                f"{probe[k]:.2f} against {probe['fp32']:.1f} GFLOP/s fp32 at n={PROBE_N} on one thread, "
                f"{status[k]['slowdown']:.0f}x slower; measured once at n={PROBE_N} and left "
                "out of the long steps (egofusion-bench --measure-emulated to include it)"
            )
    out["gemm_best_gflops"] = max(rates["fp32"])
    # Per precision, the best rate seen (the probe's where only the probe ran): the peak that
    # train_step_fraction_of_peak and engine_model_fraction_of_peak divide by.
    best = {k: max(rates[k]) if k in rates else probe[k] for k in probe}
    out["bf16_gemm_over_fp32"] = out["gemm_peak_gflops_bf16"] / out["gemm_peak_gflops"]
    if "int8" in probe:
        out["int8_gemm_over_fp32"] = out["gemm_peak_gops_int8"] / out["gemm_peak_gflops"]
    return {
        **out,
        **notes,
        "emulated": emulated,
        "probe": {"n": PROBE_N, **{k: round(v, 2) for k, v in probe.items()}},
        "sizes": {k: (n if k in rates else PROBE_N) for k in probe},
        "best": best,
        "methods": {k: t.method for k, t in probe_timers.items()},
        "n": n,
        "repeats": repeats,
        "threads": torch.get_num_threads(),
        "gflops": {k: [round(x, 1) for x in v] for k, v in rates.items()},
    }
