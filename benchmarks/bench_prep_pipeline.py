"""Preprocessing throughput over flow-only throughput (``prep_over_flow_only``), before/after.

    python benchmarks/bench_prep_pipeline.py [--frames 64] [--repeats 3] [--before REV]

Writes a real-sized KITTI-like sequence (1241x376 multi-scale texture, 121,600-point HDL-64E
scans: the suite's `write_bench_sequence`), then alternates, in one process on the same frames:

- ``flow``: DIS medium alone over the N-1 pairs of already-decoded RGB frames (what the bench
  calls flow-only);
- ``after``: :func:`egofusion.data.cache.build_sequence_cache` of this tree (``force=True``);
- ``before``: the same function from ``cache.py`` at git revision ``--before`` (default: the
  commit before the pipeline rewrite), loaded from ``git show`` into a throwaway module.

Each ratio is flow seconds over build seconds of the same repetition (interleaved so that load
from other jobs hits both); the median and range over repetitions are printed, and JSON with
``--json PATH``. Builds are long enough (>= 60 frames) that fixed per-build costs (opening the
sequence, keys, fsync, manifest) don't dominate.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from egofusion.bench.data import write_bench_sequence
from egofusion.data.cache import PrepConfig, build_sequence_cache
from egofusion.data.flow import FlowEstimator
from egofusion.data.kitti import open_sequence

BEFORE_REV = "2880bdd"  # main before the streamed, threaded pipeline


def _old_cache_module(rev: str):
    repo = Path(__file__).resolve().parents[1]
    src = subprocess.run(
        ["git", "show", f"{rev}:src/egofusion/data/cache.py"],
        cwd=repo,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / f"cache_{rev}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(f"egofusion_cache_{rev}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _summary(values: list[float]) -> dict[str, float]:
    return {
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--before", default=BEFORE_REV, help="git revision of the 'before' cache.py")
    ap.add_argument("--no-before", action="store_true", help="measure this tree only")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="bench_prep_"))
    root = work / "kitti"
    write_bench_sequence(root, n_frames=args.frames)
    seq = open_sequence(root, "00")
    n = len(seq)
    images = [seq.image(i) for i in range(n)]
    flow = FlowEstimator("dis", "medium")
    flow(images[0], images[1])  # warm-up
    config = PrepConfig(flow_method="dis", flow_preset="medium")

    builders = {"after": build_sequence_cache}
    if not args.no_before:
        old = _old_cache_module(args.before)
        builders["before"] = old.build_sequence_cache
    for name, build in builders.items():  # warm-up (imports, first folder)
        build(root, "00", work / f"cache_{name}", config, progress=False)

    seconds: dict[str, list[float]] = {"flow": [], **{k: [] for k in builders}}
    sides = ["flow", *builders]
    for r in range(args.repeats):
        order = sides if r % 2 == 0 else sides[::-1]
        for side in order:
            t0 = time.perf_counter()
            if side == "flow":
                for i in range(n - 1):
                    flow(images[i], images[i + 1])
            else:
                old_cfg = config
                if side == "before":
                    old_cfg = old.PrepConfig(flow_method="dis", flow_preset="medium")
                builders[side](
                    root, "00", work / f"cache_{side}", old_cfg, progress=False, force=True
                )
            seconds[side].append(time.perf_counter() - t0)

    out: dict = {
        "frames": n,
        "image_wh": list(seq.image_size),
        "points_per_scan": int(seq.scan(0).shape[0]),
        "repeats": args.repeats,
        "seconds": {k: [round(v, 3) for v in vs] for k, vs in seconds.items()},
        "flow_ms_per_pair": 1e3 * statistics.median(seconds["flow"]) / (n - 1),
    }
    for name in builders:
        ratios = [f / p for f, p in zip(seconds["flow"], seconds[name], strict=True)]
        s = _summary(ratios)
        out[f"prep_over_flow_only_{name}"] = s["median"]
        out[f"prep_over_flow_only_{name}_min"] = s["min"]
        out[f"prep_over_flow_only_{name}_max"] = s["max"]
        out[f"prep_ms_per_frame_{name}"] = 1e3 * statistics.median(seconds[name]) / n
    print(json.dumps(out, indent=1))
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
