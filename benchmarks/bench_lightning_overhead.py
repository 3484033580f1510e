"""Lightning's fixed cost per training step, in milliseconds, where it can be seen.

    python benchmarks/bench_lightning_overhead.py [--encoder test_tiny] [--batch 2] [--reps 7]

``lightning_over_plain`` (egofusion-bench) compares samples/s of the default model, whose step
takes a few hundred ms on 2 cores, so a per-step cost of a millisecond or two is lost in the
noise of a shared machine. This script runs the same two sides (``egofusion.bench.lightning``:
``EgomotionModule`` under ``Trainer.fit`` vs a plain loop, same batches, steps, threads) on a
tiny encoder and batch, where the step is short and the fixed cost shows, interleaved over
``--reps`` repetitions, and prints the median per-batch period of each side and their
difference: the ms Lightning (and the module's ``self.log`` calls) add to every step. Divide it
by the default model's step time to get the expected ``lightning_over_plain``.
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import statistics
import warnings

import torch

from egofusion.bench.lightning import lightning_rate, plain_rate
from egofusion.bench.models import build_model, random_batch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--encoder", default="test_tiny")
    p.add_argument("--batch", type=int, default=2)
    p.add_argument("--hw", type=int, nargs=2, default=(27, 144))
    p.add_argument("--batches", type=int, default=60)
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--reps", type=int, default=7)
    args = p.parse_args()
    for name in ("lightning.pytorch", "lightning.fabric"):
        logging.getLogger(name).setLevel(logging.ERROR)
    warnings.simplefilter("ignore")
    batches = [random_batch(args.batch, tuple(args.hw), seed=i) for i in range(args.batches)]
    torch.manual_seed(0)
    init = build_model(args.encoder)
    sides = {"plain": plain_rate, "lightning": lightning_rate}
    periods: dict[str, list[float]] = {k: [] for k in sides}
    for fn in sides.values():
        fn(copy.deepcopy(init), batches[: args.warmup + 1], args.warmup)
    for r in range(args.reps):
        for name in list(sides) if r % 2 == 0 else list(sides)[::-1]:
            out = sides[name](copy.deepcopy(init), batches, args.warmup)
            periods[name].append(statistics.median(out["periods_s"]))
    diffs = [1e3 * (a - b) for a, b in zip(periods["lightning"], periods["plain"], strict=True)]
    result = {
        "encoder": args.encoder,
        "batch": args.batch,
        "threads": torch.get_num_threads(),
        "plain_ms_per_step": 1e3 * statistics.median(periods["plain"]),
        "lightning_ms_per_step": 1e3 * statistics.median(periods["lightning"]),
        "lightning_overhead_ms_per_step": statistics.median(diffs),
        "overhead_ms_min": min(diffs),
        "overhead_ms_max": max(diffs),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
