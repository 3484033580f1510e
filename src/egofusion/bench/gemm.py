"""GEMM peaks of this machine per precision: float32, bfloat16 and int8 ``torch`` matmuls.

Model FLOP rates are reported against the peak of the precision they ran in (issue 15): an
fp32 step against the fp32 ``torch.mm``, a bf16-autocast step against the bf16 one. The int8
peak (``torch._int_mm``, int32 accumulation; a oneDNN/fbgemm quantized ``Linear`` where that
is missing) is what an int8 engine could reach.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import Any

from egofusion.bench.stats import median

__all__ = ["GemmTimer", "measure_gemm_peak"]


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
            self.fn, self.method = _int8_matmul(n)
        else:
            raise ValueError(f"GemmTimer: dtype must be fp32, bf16 or int8, got {dtype!r}")

    def gflops(self) -> float:
        t0 = time.perf_counter()
        self.fn()
        return 2.0 * self.n**3 / (time.perf_counter() - t0) / 1e9


def _int8_matmul(n: int) -> tuple[Callable[[], Any], str]:
    """An int8 x int8 product: ``torch._int_mm``, else a quantized Linear; raises if neither."""
    import torch

    g = torch.Generator().manual_seed(0)
    a = torch.randint(-128, 128, (n, n), dtype=torch.int8, generator=g)
    b = torch.randint(-128, 128, (n, n), dtype=torch.int8, generator=g)
    errors = []
    try:
        torch._int_mm(a, b)
        return (lambda: torch._int_mm(a, b)), "torch._int_mm int8 -> int32"
    except (RuntimeError, AttributeError, NotImplementedError) as e:
        errors.append(f"torch._int_mm: {e}")
    try:
        import torch.ao.nn.quantized as nnq

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # quantized tensors are deprecated in torch 2.x
            lin = nnq.Linear(n, n)
            lin.set_weight_bias(torch.quantize_per_tensor(b.float(), 0.1, 0, torch.qint8), None)
            x = torch.quantize_per_tensor(a.float(), 0.1, 128, torch.quint8)
            lin(x)
        engine = torch.backends.quantized.engine
        return (lambda: lin(x)), f"torch.ao.nn.quantized.Linear ({engine})"
    except (RuntimeError, AttributeError, NotImplementedError) as e:
        errors.append(f"quantized Linear: {e}")
    raise RuntimeError("; ".join(errors))


def measure_gemm_peak(n: int = 2048, repeats: int = 10) -> dict[str, Any]:
    """Median GFLOP/s of ``(n, n)`` matmuls per precision, default threads, after 2 warm-ups.

    Keys: ``gemm_peak_gflops`` (fp32), ``gemm_peak_gflops_bf16``, ``gemm_peak_gops_int8``
    (absent, with ``int8_note``, where torch has no int8 CPU matmul here).
    """
    import torch

    timers: dict[str, GemmTimer] = {"fp32": GemmTimer(n, "fp32"), "bf16": GemmTimer(n, "bf16")}
    notes: dict[str, str] = {}
    try:
        timers["int8"] = GemmTimer(n, "int8")
    except RuntimeError as e:
        notes["int8_note"] = f"no int8 matmul in torch {torch.__version__} on this CPU: {e}"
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
    out["gemm_best_gflops"] = max(rates["fp32"])
    out["bf16_gemm_over_fp32"] = out["gemm_peak_gflops_bf16"] / out["gemm_peak_gflops"]
    if "int8" in rates:
        out["int8_gemm_over_fp32"] = out["gemm_peak_gops_int8"] / out["gemm_peak_gflops"]
    return {
        **out,
        **notes,
        "methods": {k: t.method for k, t in timers.items()},
        "n": n,
        "repeats": repeats,
        "threads": torch.get_num_threads(),
        "gflops": {k: [round(x, 1) for x in v] for k, v in rates.items()},
    }
