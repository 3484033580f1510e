"""Options for the overlapped engine pipeline, where the model keeps every core busy.

    python benchmarks/bench_engine_overlap.py [--repeats 4] [--frames 16] [--out f.json]

The deployment runner (``egofusion.export.runner.overlapped``) prepares frame pair t+1 in a
worker thread (decode, depth projection, DIS flow) while the engine runs pair t. On two cores
an engine at two threads leaves the worker no core of its own, and the frames/s stay below
1000 / the model's ms (``fps_full_engine_over_stage_bound`` in ``egofusion-bench``). This
script times ways to give the model the cores first, on the bench sequence at 219x1152 with
ONNX Runtime float32 (the engine the bench picks on the AVX2 EPYC), arms interleaved
repetition by repetition, reversed every other one:

- ``today``: the runner as it is (engine threads = cores, OpenCV's default threads);
- ``no_spin``: ONNX Runtime's pool threads sleep instead of spin-waiting between and after
  parallel regions (session option ``session.intra_op.allow_spinning=0``), so the cycles they
  spin on go to the worker;
- ``worker_nice``: the worker thread at nice +10 (Linux: per-thread ``setpriority``), so the
  scheduler runs it only where the model's threads leave a core idle;
- ``cv2_one_thread``: OpenCV at one thread (the worker's flow does not fan out over the cores
  the model is using);
- combinations: ``no_spin_worker_nice``, ``no_spin_cv2_one_thread``.

Reported per arm: frames/s (median and range over ``--repeats``), its ratio to ``today``
(paired per repetition) and the fraction of repetitions it was faster, with 1000 / the model's
ms alone beside them (each engine timed alone, interleaved). Writes
``docs/results/bench/engine_overlap_<cpu>_<date>.json`` (``--out`` elsewhere); the host block
names the CPU and the machine's GEMM speed at the start and the end.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: arm -> (ONNX Runtime spins, worker nice, OpenCV threads or None for its default)
ARMS: dict[str, tuple[bool, int, int | None]] = {
    "today": (True, 0, None),
    "no_spin": (False, 0, None),
    "worker_nice": (True, 10, None),
    "cv2_one_thread": (True, 0, 1),
    "no_spin_worker_nice": (False, 10, None),
    "no_spin_cv2_one_thread": (False, 0, 1),
}


def _niced(nice: int):
    """Wrap a pairs iterator so that the thread that draws it (the worker) runs ``nice`` lower."""

    def wrap(pairs):
        if nice:
            tid = threading.get_native_id()
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + nice)
        yield from pairs

    return wrap


def main(argv: list[str] | None = None) -> int:
    import cv2

    from egofusion.bench import engine as bench_engine
    from egofusion.bench.report import publish
    from egofusion.bench.stats import paired_ratios, spread
    from egofusion.bench.suite import host_info
    from egofusion.export.runner import OnnxRuntimeEngine

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=4)
    p.add_argument("--frames", type=int, default=16, help="frames of the bench sequence")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--work", type=Path, default=None)
    a = p.parse_args(argv)
    if not sys.platform.startswith("linux"):
        p.error("the worker_nice arms set a thread's priority, which needs Linux")
    started = time.time()
    host = host_info()
    threads = len(os.sched_getaffinity(0))
    work = a.work or Path(tempfile.mkdtemp(prefix="bench-engine-overlap-"))
    v = bench_engine.build_variants(
        work,
        "full",
        bench_engine.FULL_SIZE,
        1.0,
        a.frames,
        4,
        threads,
        lambda msg: print(msg, file=sys.stderr),
        (("onnxruntime", "fp32", "fp32"),),
    )
    engines = {
        spin: OnnxRuntimeEngine(v["files"]["fp32"], v["meta"], threads, "fp32", spin=bool(spin))
        for spin in (1, 0)
    }
    for run in engines.values():
        run(v["feeds"])  # warm-up
    fps: dict[str, list[float]] = {arm: [] for arm in ARMS}
    model_ms: dict[str, list[float]] = {"spin": [], "no_spin": []}
    default_cv2 = cv2.getNumThreads()
    for r in range(a.repeats):
        order = list(ARMS) if r % 2 == 0 else list(ARMS)[::-1]
        for arm in order:
            spin, nice, cv2_threads = ARMS[arm]
            cv2.setNumThreads(cv2_threads or default_cv2)
            try:
                got = bench_engine.pipeline_fps(v, engines[spin], 1, wrap_pairs=_niced(nice))
            finally:
                cv2.setNumThreads(default_cv2)
            fps[arm].append(got["fps"])
            bench_engine.settle_threads()
        for name, spin in (("spin", 1), ("no_spin", 0)):
            t0 = time.perf_counter()
            engines[spin](v["feeds"])
            model_ms[name].append(1e3 * (time.perf_counter() - t0))
            bench_engine.settle_threads()
        print(f"repeat {r + 1}/{a.repeats} done", file=sys.stderr)
    arms = {}
    for arm, xs in fps.items():
        over = paired_ratios(xs, fps["today"])
        arms[arm] = {
            **spread("fps", xs),
            **spread("over_today", over),
            "faster_in": f"{sum(x > 1 for x in over)}/{len(over)}",
            "fps_per_repeat": [round(x, 3) for x in xs],
        }
    result = {
        "benchmark": "bench_engine_overlap",
        "host": host,
        "engine": "onnxruntime fp32",
        "input_hw": list(v["meta"].crop_hw),
        "frames": a.frames,
        "repeats": a.repeats,
        "threads": threads,
        "model_ms_alone": {k: spread("ms", xs) for k, xs in model_ms.items()},
        "stage_bound_fps": 1e3 / spread("ms", model_ms["spin"])["ms"],
        "arms": arms,
    }
    publish(result, "engine_overlap", REPO / "docs" / "results" / "bench", a.out, started)
    for arm, r in arms.items():
        print(
            f"{arm:24s} {r['fps']:6.3f} fps [{r['fps_min']:.3f} .. {r['fps_max']:.3f}]  "
            f"x{r['over_today']:.3f} [{r['over_today_min']:.3f} .. {r['over_today_max']:.3f}] "
            f"faster in {r['faster_in']}"
        )
    print(f"1000 / the model's ms alone: {result['stage_bound_fps']:.3f} fps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
