"""Data loading throughput of EgoMotionDataModule (no model): samples/s of the train loader.

Builds (or reuses) the synthetic world and caches under ``--cache-dir``, sets the data module up
and iterates its train loader: one warm-up pass, then ``--passes`` timed passes; reports the
median samples/s per ``--num-workers`` setting. Also reports the cache size per frame and the
preprocessing time per frame recorded in the cache manifests; ``--measure-prep`` rebuilds the
caches in temporary folders, serially and with ``--prep-workers`` processes, to time that.

    python benchmarks/bench_loader.py                  # default preset, num_workers 2
    python benchmarks/bench_loader.py --quick          # tiny preset, 2 short passes
    python benchmarks/bench_loader.py --num-workers 0 2 --measure-prep --out bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import torch

from egofusion.bench import loader_pass
from egofusion.data.cache import build_caches
from egofusion.data.datamodule import EgoMotionDataModule


def _dm(args, num_workers: int) -> EgoMotionDataModule:
    return EgoMotionDataModule(
        source=args.source,
        root=args.root,
        preset=args.preset,
        cache_dir=args.cache_dir,
        modalities=args.modalities,
        batch_size=args.batch_size,
        num_workers=num_workers,
        persistent_workers=num_workers > 0,
        window=args.window,
        pair_rgb=args.pair_rgb,
        progress=not args.quiet,
    )


def measure_loader(args, num_workers: int) -> dict:
    dm = _dm(args, num_workers)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # absent/LiDAR-less sequences are expected here
        t0 = time.perf_counter()
        dm.prepare_data()
        prep_wall = time.perf_counter() - t0
        dm.setup("fit")
    loader = dm.train_dataloader()
    loader_pass(loader, args.max_batches)  # warm-up: worker start, page cache
    rates, passes = [], []
    for _ in range(args.passes):
        n, dt = loader_pass(loader, args.max_batches)
        rates.append(n / dt)
        passes.append({"samples": n, "seconds": round(dt, 4)})
    entries = dm.entries.values()
    n_frames = sum(e.n_frames for e in entries)
    return {
        "num_workers": num_workers,
        "samples_per_s": statistics.median(rates),
        "passes": passes,
        "train_samples": len(dm.train_dataset),
        "input_size_wh": list(dm.image_size),
        "cache_bytes_per_frame": sum(e.nbytes for e in entries) / n_frames,
        "prep_s_per_frame_manifest": sum(e.manifest["build_seconds"] for e in entries) / n_frames,
        "prepare_data_wall_s": round(prep_wall, 3),
        "describe": dm.describe(),
    }


def measure_prep(args) -> dict:
    """Rebuild every cache in fresh folders: serial vs ``--prep-workers`` processes."""
    dm = _dm(args, 0)
    root = dm.dataset_root
    cfg = dm.prep_config
    seqs = sorted(
        {s for s in dm.train_sequences_requested + dm.test_sequences_requested}
        & {p.name for p in (root / "sequences").iterdir()}
    )
    out = {}
    for workers in dict.fromkeys([0, args.prep_workers]):
        tmp = Path(tempfile.mkdtemp(prefix="bench_prep_"))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                entries = build_caches(root, seqs, tmp, cfg, num_workers=workers, progress=False)
                dt = time.perf_counter() - t0
            frames = sum(e.n_frames for e in entries.values())
            out[f"workers_{workers}"] = {
                "seconds": round(dt, 3),
                "frames": frames,
                "s_per_frame": dt / frames,
            }
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--source", choices=["synthetic", "kitti"], default="synthetic")
    p.add_argument("--root", default=None, help="KITTI root (with --source kitti)")
    p.add_argument(
        "--preset", default=None, help="synthetic preset (default: default; tiny with --quick)"
    )
    p.add_argument("--cache-dir", default=".egofusion_cache")
    p.add_argument("--num-workers", type=int, nargs="+", default=[2])
    p.add_argument("--batch-size", type=int, default=12)
    p.add_argument("--modalities", nargs="+", default=["rgb", "flow", "depth"])
    p.add_argument("--window", type=int, default=1)
    p.add_argument("--pair-rgb", action="store_true")
    p.add_argument("--passes", type=int, default=5)
    p.add_argument("--max-batches", type=int, default=None, help="batches per pass (default all)")
    p.add_argument("--measure-prep", action="store_true", help="also time fresh cache builds")
    p.add_argument("--prep-workers", type=int, default=2)
    p.add_argument("--quick", action="store_true", help="tiny preset, 2 passes of <= 20 batches")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--out", default=None, help="JSON file (default: print only)")
    args = p.parse_args(argv)
    if args.preset is None:
        args.preset = "tiny" if args.quick else "default"
    if args.quick:
        args.passes = min(args.passes, 2)
        args.max_batches = args.max_batches or 20

    runs = [measure_loader(args, w) for w in args.num_workers]
    result = {
        "benchmark": "bench_loader",
        "source": args.source,
        "preset": args.preset if args.source == "synthetic" else None,
        "samples_per_s": runs[0]["samples_per_s"],
        "num_workers": runs[0]["num_workers"],
        "batch_size": args.batch_size,
        "modalities": args.modalities,
        "window": args.window,
        "runs": runs,
        "host": {
            "cpus": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "python": platform.python_version(),
            "torch": torch.__version__,
        },
    }
    if args.measure_prep:
        result["prep"] = measure_prep(args)
    text = json.dumps(result, indent=2)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    print(text)
    return result


if __name__ == "__main__":
    main()
