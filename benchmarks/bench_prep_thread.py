"""A/B: preprocessing with optical flow in a worker thread (the default) against the same
pipeline run synchronously, on a 12-frame 1241x376 KITTI-like sequence (~120k-point scans).

    python benchmarks/bench_prep_thread.py

Builds alternate between the two variants (4 each, order swapped every round); medians.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from concurrent.futures import Future
from pathlib import Path

import egofusion.data.cache as cache
from egofusion.bench import BenchSettings, write_bench_sequence


class SynchronousPool:
    """Drop-in for ThreadPoolExecutor that runs each task at submission."""

    def __init__(self, max_workers: int = 1) -> None:
        pass

    def __enter__(self) -> SynchronousPool:
        return self

    def __exit__(self, *exc) -> bool:
        return False

    def submit(self, fn, *args) -> Future:
        future: Future = Future()
        future.set_result(fn(*args))
        return future


def main() -> None:
    settings = BenchSettings()
    work = Path(tempfile.mkdtemp())
    root = write_bench_sequence(
        work / "full",
        n_frames=12,
        size=settings.paper_size,
        scale=settings.paper_scale,
        scan_azimuth=settings.scan_azimuth,
    )
    config = cache.PrepConfig()
    cache.build_sequence_cache(root, "00", work / "c", config, progress=False)  # warm-up
    variants = {"thread": cache.ThreadPoolExecutor, "sync": SynchronousPool}
    seconds: dict[str, list[float]] = {name: [] for name in variants}
    for r in range(4):
        order = list(variants) if r % 2 == 0 else list(reversed(variants))
        for name in order:
            cache.ThreadPoolExecutor = variants[name]
            t0 = time.perf_counter()
            cache.build_sequence_cache(root, "00", work / "c", config, progress=False, force=True)
            seconds[name].append(time.perf_counter() - t0)
    cache.ThreadPoolExecutor = variants["thread"]
    med = {name: statistics.median(v) for name, v in seconds.items()}
    print(
        f"build, flow in a worker thread: {med['thread']:.3f} s; synchronous: {med['sync']:.3f} s; "
        f"speed-up {med['sync'] / med['thread']:.2f}x"
    )


if __name__ == "__main__":
    main()
