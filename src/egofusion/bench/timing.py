"""Timing several arms alike: repetitions interleaved, so load from other processes falls on
every arm of a benchmark script, and its ratios can be taken repetition by repetition."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

__all__ = ["interleaved_ms"]


def interleaved_ms(
    arms: Mapping[str, Callable[[], object]],
    repeats: int,
    steps: int = 1,
    warmup: int = 2,
    alternate: bool = True,
    progress: Callable[[int], None] | None = None,
) -> dict[str, list[float]]:
    """arm -> milliseconds of one call, a value per repetition (the mean of its ``steps``).

    Each arm is called ``warmup`` times first (oneDNN primitive caches, the allocator). Then each
    repetition times every arm once, in the given order, reversed every other repetition when
    ``alternate`` (no arm always runs right after another). ``progress(r)`` after repetition r
    (1-based)."""
    for fn in arms.values():
        for _ in range(warmup):
            fn()
    names = list(arms)
    out: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeats):
        for name in names[::-1] if alternate and r % 2 else names:
            fn = arms[name]
            t0 = time.perf_counter()
            for _ in range(steps):
                fn()
            out[name].append(1e3 * (time.perf_counter() - t0) / steps)
        if progress is not None:
            progress(r + 1)
    return out
