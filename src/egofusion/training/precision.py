"""Which floating-point precision this CPU trains fastest in.

``trainer.precision=auto`` picks ``bf16-mixed`` on CPUs with native bf16 arithmetic (AMX tiles
or AVX-512 BF16, where oneDNN runs bf16 convolutions and GEMMs several times faster than
float32) and ``32-true`` elsewhere, where bf16 would be emulated and slower.
"""

from __future__ import annotations

import functools
from pathlib import Path

__all__ = ["cpu_bf16_flags", "cpu_supports_bf16"]

BF16_FLAGS = ("amx_bf16", "avx512_bf16")


@functools.cache
def cpu_bf16_flags() -> tuple[str, ...]:
    """The bf16 feature flags of this CPU from /proc/cpuinfo (empty where unknown)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return ()
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return tuple(f for f in BF16_FLAGS if f in flags)
    return ()


@functools.cache
def cpu_supports_bf16() -> bool:
    """True when the CPU has native bf16 and torch's oneDNN backend can use it."""
    if not cpu_bf16_flags():
        return False
    import torch

    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return torch.backends.mkldnn.is_available()
