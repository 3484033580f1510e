"""``parallel_jobs_speedup``: two training jobs with one thread each over one job with two.

Issue 14 item 6: on C cores running J jobs, each job should use C/J threads. Three child
processes are started once: two with ``torch.set_num_threads(1)`` (and ``OMP_NUM_THREADS=1``),
one with 2 threads. Each builds the default model, trains ``parallel_warmup`` untimed steps at
the CPU preset's input size (27x144) with a plain loop, then waits. In every repetition the
parent releases the pair together and then the single job (order alternating); each job trains
``parallel_steps`` timed steps and reports its monotonic start and end. Throughput = samples of
the released jobs / (last end - first start), so the pair's figure includes any imbalance
between its two jobs. The figure is the median (and range) of the per-repetition ratios.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

from egofusion.bench.models import (
    build_model,
    crop_hw,
    optimizer_factory,
    pose_loss,
    random_batch,
    train_step,
)
from egofusion.bench.settings import BenchSettings
from egofusion.bench.stats import median, paired_ratios, spread

__all__ = ["measure_parallel_jobs"]


def _job_child(spec: str) -> None:
    """In a fresh interpreter: warm up, then one timed run per ``go`` line on stdin."""
    import torch

    cfg = json.loads(spec)
    torch.set_num_threads(cfg["threads"])
    torch.manual_seed(0)
    model = build_model(cfg["encoder"]).train()
    batch = random_batch(cfg["batch"], tuple(cfg["hw"]))
    opt = optimizer_factory()(params=model.parameters())
    loss_fn = pose_loss()
    for _ in range(cfg["warmup"]):
        train_step(model, loss_fn, opt, batch)
    print(json.dumps({"ready": True, "threads": torch.get_num_threads()}), flush=True)
    for line in sys.stdin:
        if line.strip() != "go":
            break
        t0 = time.monotonic()  # CLOCK_MONOTONIC: comparable across processes
        for _ in range(cfg["steps"]):
            train_step(model, loss_fn, opt, batch)
        t1 = time.monotonic()
        print(json.dumps({"t0": t0, "t1": t1, "samples": cfg["steps"] * cfg["batch"]}), flush=True)


class _Job:
    def __init__(self, spec: dict[str, Any]) -> None:
        env = dict(os.environ, OMP_NUM_THREADS=str(spec["threads"]))
        code = (
            "import sys; from egofusion.bench.parallel import _job_child; _job_child(sys.argv[1])"
        )
        # stderr to a file, not a pipe nobody reads until the end (a full pipe would block).
        self.stderr = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", code, json.dumps(spec)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.stderr,
            text=True,
            env=env,
        )

    def read(self) -> dict[str, Any]:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait()
            self.stderr.seek(0)
            err = self.stderr.read()[-2000:]
            raise RuntimeError(f"parallel_jobs child exited (rc {self.proc.returncode}):\n{err}")
        return json.loads(line)

    def go(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.close()
                self.proc.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self.stderr.close()


def _release(jobs: list[_Job]) -> dict[str, float]:
    for j in jobs:
        j.go()
    res = [j.read() for j in jobs]
    wall = max(r["t1"] for r in res) - min(r["t0"] for r in res)
    return {
        "samples_per_s": sum(r["samples"] for r in res) / wall,
        "wall_s": wall,
        "per_job_s": [r["t1"] - r["t0"] for r in res],
    }


def measure_parallel_jobs(s: BenchSettings) -> dict[str, Any]:
    """Samples/s of 2 jobs x 1 thread, of 1 job x 2 threads, and their ratio per repetition."""
    hw = crop_hw(s.cpu_size, s.cpu_scale)
    base = {
        "encoder": s.encoder,
        "batch": s.parallel_batch,
        "hw": list(hw),
        "steps": s.parallel_steps,
        "warmup": s.parallel_warmup,
    }
    pair = [_Job({**base, "threads": 1}) for _ in range(2)]
    single = [_Job({**base, "threads": 2})]
    runs: dict[str, list[dict[str, float]]] = {"pair": [], "single": []}
    try:
        threads = [j.read()["threads"] for j in pair + single]  # every job warmed up
        for r in range(s.parallel_repeats):
            order = [("pair", pair), ("single", single)]
            for name, jobs in order if r % 2 == 0 else order[::-1]:
                runs[name].append(_release(jobs))
    finally:
        for j in pair + single:
            j.close()
    per_rep = paired_ratios(
        [x["samples_per_s"] for x in runs["pair"]], [x["samples_per_s"] for x in runs["single"]]
    )
    return {
        **spread("parallel_jobs_speedup", per_rep),
        "two_jobs_one_thread_samples_per_s": median(x["samples_per_s"] for x in runs["pair"]),
        "one_job_two_threads_samples_per_s": median(x["samples_per_s"] for x in runs["single"]),
        "per_repeat_ratio": [round(x, 4) for x in per_rep],
        "runs": runs,
        "threads_per_job": {"pair": threads[:2], "single": threads[2]},
        "batch_size_per_job": s.parallel_batch,
        "input_hw": list(hw),
        "steps_per_job": s.parallel_steps,
        "repeats": s.parallel_repeats,
    }
