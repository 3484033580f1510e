"""Cost of the training augmentation per sample, and what recomputing the flow would cost.

Three questions, on the tiny synthetic world (the CPU preset's 27x144 crop, 10 frames a
sequence; generated under ``--cache-dir`` on first use), one torch and one OpenCV thread:

1. ``ms/sample``: one training sample (rgb, flow, depth: read, augment, normalise) under each
   ``augment=`` arm (none, dissertation, strong), repetitions interleaved arm by arm, medians
   and ranges over repetitions.
2. ``dis_ms``: DIS (medium) on one frame pair at the crop size, and at the KITTI crop size
   (the crop upsampled to 1216x352): the cost of computing flow from the augmented pair for
   every training sample in the loader's process, against the cached flow strong perturbs.
3. ``flow_change_px``: RMS change of the DIS flow of the crop when both frames are degraded as
   the robustness study degrades them (noise, blur, brightness_contrast at 1x and 2x): the
   scale of flow error that strong's flow noise stands in for.

    python benchmarks/bench_augment.py                    # prints a table and the CPU
    python benchmarks/bench_augment.py --reps 9 --out augment.json
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch
import yaml

from egofusion.data.datamodule import EgoMotionDataModule
from egofusion.data.flow import compute_flow
from egofusion.evaluation.degrade import DEFAULT_STRENGTHS, parse_degradations

CONF = Path(__file__).resolve().parents[1] / "conf" / "augment"
ARMS = ("none", "dissertation", "strong")


def cpu_name() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown"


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


def time_dis(img1: np.ndarray, img2: np.ndarray, reps: int) -> float:
    compute_flow(img1, img2)  # warm-up: the estimator is built once
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        compute_flow(img1, img2)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def flow_change(dm: EgoMotionDataModule, pairs: int) -> dict[str, float]:
    """RMS (px) of DIS(degraded pair) - DIS(clean pair) on the cached crops."""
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
        out[d.key] = float(np.sqrt(np.mean(sq)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache-dir", default=".egofusion_cache")
    ap.add_argument("--samples", type=int, default=200, help="samples per repetition")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--out", help="write the figures as JSON here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)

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
    kitti = [cv2.resize(x, (1216, 352), interpolation=cv2.INTER_LINEAR) for x in (a, b)]
    dis = {
        f"{a.shape[1]}x{a.shape[0]}": time_dis(a, b, 50),
        "1216x352": time_dis(*kitti, 10),
    }
    change = flow_change(dms["none"], pairs=8)

    result = {
        "cpu": cpu_name(),
        "threads": 1,
        "samples_per_rep": args.samples,
        "reps": args.reps,
        "ms_per_sample": {
            arm: {"median": statistics.median(v), "min": min(v), "max": max(v)}
            for arm, v in per_arm.items()
        },
        "dis_ms_per_pair": dis,
        "flow_change_rms_px": change,
    }
    print(f"CPU: {result['cpu']}, 1 thread, {args.reps} reps x {args.samples} samples")
    print(f"{'arm':<14}{'ms/sample median':>18}{'min':>8}{'max':>8}")
    for arm, v in result["ms_per_sample"].items():
        print(f"{arm:<14}{v['median']:>18.3f}{v['min']:>8.3f}{v['max']:>8.3f}")
    for size, ms in dis.items():
        print(f"DIS medium, one pair at {size}: {ms:.2f} ms")
    for key, px in change.items():
        print(f"DIS flow change under {key}: {px:.3f} px RMS")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
