"""Cost of the training augmentation per sample, and what recomputing the flow would cost.

Three questions, on the tiny synthetic world (the CPU preset's 27x144 crop, 10 frames a
sequence; generated under ``--cache-dir`` on first use), one torch and one OpenCV thread:

1. ``ms/sample``: one training sample (rgb, flow, depth: read, augment, normalise) under each
   ``augment=`` arm (none, dissertation, strong), repetitions interleaved arm by arm, medians
   and ranges over repetitions.
2. ``dis_ms``: DIS (medium) on one frame pair at the crop size, and at the KITTI crop size
   (the crop upsampled to 1216x352): the cost of computing flow from the augmented pair for
   every training sample in the loader's process, against the cached flow strong perturbs.
3. ``flow_change_rms_px``: RMS change of the DIS flow of the crop when both frames are degraded
   as the robustness study degrades them (noise, blur, brightness_contrast at 1x and 2x): the
   scale of flow error that strong's flow noise stands in for.

Writes ``docs/results/bench/augment_<cpu>_<date>.json`` (atomically; ``--out`` elsewhere) with
the host block of ``egofusion-bench`` (1-minute load average at the start and the end), each
arm's flow step as run and a provenance block; docs/CONFIGURATION.md's augmentation block is
generated from the newest such file (``python -m egofusion.report.docs_tables --write``).

    OMP_NUM_THREADS=1 python benchmarks/bench_augment.py    # about 2 minutes on one core
    python benchmarks/bench_augment.py --reps 9 --out augment.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import yaml

from egofusion.bench.report import write_json
from egofusion.bench.suite import host_info
from egofusion.data.datamodule import EgoMotionDataModule
from egofusion.data.flow import compute_flow
from egofusion.evaluation.degrade import DEFAULT_STRENGTHS, parse_degradations
from egofusion.hardware import cpu_slug
from egofusion.provenance import provenance

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf" / "augment"
BENCH = REPO / "docs" / "results" / "bench"
ARMS = ("none", "dissertation", "strong")
KITTI_CROP = (1216, 352)  # (width, height): the default preset's crop at KITTI's full size


def datamodule(cache_dir: str, arm: str) -> EgoMotionDataModule:
    augment = yaml.safe_load((CONF / f"{arm}.yaml").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tiny world lacks most sequences: expected
        dm = EgoMotionDataModule(
            preset="tiny", cache_dir=cache_dir, num_workers=0, progress=False, augment=augment
        )
        dm.prepare_data()
        dm.setup("fit")
    return dm


def time_samples(ds, n: int) -> float:
    """Milliseconds per sample over ``n`` samples (cycling over the dataset)."""
    t0 = time.perf_counter()
    for i in range(n):
        ds[i % len(ds)]
    return (time.perf_counter() - t0) * 1e3 / n


def time_dis(img1: np.ndarray, img2: np.ndarray, reps: int) -> dict[str, float]:
    """Median, min and max milliseconds of DIS medium on one pair over ``reps`` runs."""
    compute_flow(img1, img2)  # warm-up: the estimator is built once
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        compute_flow(img1, img2)
        times.append((time.perf_counter() - t0) * 1e3)
    return {"median": statistics.median(times), "min": min(times), "max": max(times), "reps": reps}


def flow_change(dm: EgoMotionDataModule, pairs: int) -> dict[str, dict[str, Any]]:
    """RMS (px) of DIS(degraded pair) - DIS(clean pair) on the cached crops, by degradation
    key (``noise-0.05-s0``), with its kind and strength."""
    seq = dm.train_sequences[0]
    rgb = np.asarray(dm.entries[seq].array("rgb"))  # (N, 3, h, w) uint8
    kinds = ["brightness_contrast", "noise", "blur"]
    out = {}
    for d in parse_degradations(kinds, DEFAULT_STRENGTHS, seed=0, scales=(1, 2)):
        sq = []
        for t in range(min(pairs, len(rgb) - 1)):
            a, b = (np.ascontiguousarray(rgb[k].transpose(1, 2, 0)) for k in (t, t + 1))
            clean = compute_flow(a, b)
            degraded = compute_flow(d.apply_image(a, t), d.apply_image(b, t + 1))
            sq.append(float(np.mean((degraded - clean) ** 2)))
        out[d.key] = {
            "kind": d.kind,
            "strength": d.strength,
            "pairs": len(sq),
            "rms_px": float(np.sqrt(np.mean(sq))),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache-dir", default=".egofusion_cache")
    ap.add_argument("--samples", type=int, default=200, help="samples per repetition")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--pairs", type=int, default=8, help="frame pairs of the flow change")
    ap.add_argument(
        "--out", type=Path, help="the JSON (default: docs/results/bench/augment_<cpu>_<date>.json)"
    )
    args = ap.parse_args()
    started = time.time()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    host = host_info()  # after the thread counts are set: the block records them

    dms = {arm: datamodule(args.cache_dir, arm) for arm in ARMS}
    for arm in ARMS:  # warm-up
        time_samples(dms[arm].train_dataset, 20)
    per_arm: dict[str, list[float]] = {arm: [] for arm in ARMS}
    for r in range(args.reps):
        order = ARMS if r % 2 == 0 else ARMS[::-1]
        for arm in order:
            torch.manual_seed(r)
            per_arm[arm].append(time_samples(dms[arm].train_dataset, args.samples))

    entry = dms["none"].entries[dms["none"].train_sequences[0]]
    rgb = np.asarray(entry.array("rgb"))
    a, b = (np.ascontiguousarray(rgb[k].transpose(1, 2, 0)) for k in (0, 1))
    kitti = [cv2.resize(x, KITTI_CROP, interpolation=cv2.INTER_LINEAR) for x in (a, b)]
    dis = {
        f"{a.shape[1]}x{a.shape[0]}": time_dis(a, b, 50),
        f"{KITTI_CROP[0]}x{KITTI_CROP[1]}": time_dis(*kitti, 10),
    }
    change = flow_change(dms["none"], pairs=args.pairs)
    if hasattr(os, "getloadavg"):
        host["loadavg_1min_end"] = os.getloadavg()[0]

    result = {
        "benchmark": "bench_augment",
        "world": "tiny",
        "crop_hw": [int(a.shape[0]), int(a.shape[1])],
        "modalities": ["rgb", "flow", "depth"],
        "threads": 1,
        "samples_per_rep": args.samples,
        "reps": args.reps,
        "ms_per_sample": {
            arm: {"median": statistics.median(v), "min": min(v), "max": max(v), "reps": v}
            for arm, v in per_arm.items()
        },
        "dis_ms_per_pair": dis,
        "flow_change_rms_px": change,
        "flow_augment": {arm: (dms[arm].augment or {}).get("flow") for arm in ARMS},
        "host": host,
        "provenance": provenance(started=started),
    }
    print(f"CPU: {host['cpu_model']}, 1 thread, {args.reps} reps x {args.samples} samples")
    print(f"{'arm':<14}{'ms/sample median':>18}{'min':>8}{'max':>8}")
    for arm, v in result["ms_per_sample"].items():
        print(f"{arm:<14}{v['median']:>18.3f}{v['min']:>8.3f}{v['max']:>8.3f}")
    for size, ms in dis.items():
        print(f"DIS medium, one pair at {size}: {ms['median']:.2f} ms")
    for key, c in change.items():
        print(f"DIS flow change under {key}: {c['rms_px']:.3f} px RMS")
    load = host.get("loadavg_1min"), host.get("loadavg_1min_end")
    print(f"1-minute load average at the start / end: {load[0]} / {load[1]}")
    day = result["provenance"]["end"][:10]
    out = args.out or BENCH / f"augment_{cpu_slug(host)}_{day}.json"
    write_json(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
