"""Cost of the training augmentation per sample, and what recomputing the flow would cost.

Three questions, on the tiny synthetic world (the CPU preset's 27x144 crop, 10 frames a
sequence; generated under ``--cache-dir`` on first use), one torch and one OpenCV thread:

1. ``ms/sample``: the training loader (``train_dataloader()``, batches of ``data.batch_size``
   from conf/data/synthetic.yaml, ``num_workers`` 0: read, collate, augment, normalise, as a
   training step gets them) under each ``augment=`` arm (none, dissertation, strong), per
   sample; ``ms_per_sample`` draws per sample and applies each batch's draws at once, as
   training does, ``ms_per_sample_alone`` applies each sample's draws to it alone
   (``FrameDataset.sample``) in the same loader. Repetitions interleaved arm by arm and path
   by path, medians and ranges over repetitions.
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

    OMP_NUM_THREADS=1 python benchmarks/bench_augment.py    # under a minute on one core
    python benchmarks/bench_augment.py --reps 9 --out augment.json
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import yaml
from torch.utils.data import Dataset

from egofusion.bench.report import publish
from egofusion.bench.suite import host_info
from egofusion.data.datamodule import EgoMotionDataModule
from egofusion.data.flow import compute_flow
from egofusion.data.loaders import seeded_loader
from egofusion.evaluation.degrade import DEFAULT_STRENGTHS, parse_degradations

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf" / "augment"
DATA_CONF = REPO / "conf" / "data" / "synthetic.yaml"
BENCH = REPO / "docs" / "results" / "bench"
ARMS = ("none", "dissertation", "strong")
PATHS = ("batch", "alone")  # a batch's draws applied at once (training), or each sample's alone
KITTI_CROP = (1216, 352)  # (width, height): the default preset's crop at KITTI's full size


def datamodule(cache_dir: str, arm: str, batch_size: int) -> EgoMotionDataModule:
    augment = yaml.safe_load((CONF / f"{arm}.yaml").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tiny world lacks most sequences: expected
        dm = EgoMotionDataModule(
            preset="tiny",
            cache_dir=cache_dir,
            batch_size=batch_size,
            num_workers=0,
            progress=False,
            augment=augment,
        )
        dm.prepare_data()
        dm.setup("fit")
    return dm


class Alone(Dataset):
    """The training dataset with each sample's draws applied to it alone and normalised alone
    (``FrameDataset.sample``); the loader collates the samples."""

    def __init__(self, ds) -> None:
        self.ds = ds

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int):
        return self.ds.sample(i, self.ds.make_photometric())


def loaders(dm: EgoMotionDataModule) -> dict[str, Any]:
    """Each path's training loader: the data module's, and the same loader over :class:`Alone`."""
    ds = dm.train_dataset
    alone = seeded_loader(
        Alone(ds),
        batch_size=dm.batch_size,
        shuffle=True,
        drop_last=len(ds) > dm.batch_size,
        num_workers=0,
        pin_memory=False,
        persistent_workers=False,
        seed=dm.seed,
    )
    return {"batch": dm.train_dataloader(), "alone": alone}


def time_batches(loader, batches: int) -> float:
    """Milliseconds per sample over ``batches`` batches of ``loader`` (epoch after epoch)."""
    done = samples = 0
    t0 = time.perf_counter()
    while done < batches:
        for batch in loader:
            done += 1
            samples += len(batch["target"])
            if done == batches:
                break
    return (time.perf_counter() - t0) * 1e3 / samples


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


def summary(per_arm: dict[str, list[float]]) -> dict[str, dict[str, Any]]:
    return {
        arm: {"median": statistics.median(v), "min": min(v), "max": max(v), "reps": v}
        for arm, v in per_arm.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache-dir", default=".egofusion_cache")
    ap.add_argument(
        "--samples", type=int, default=200, help="samples per repetition (whole batches)"
    )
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

    batch_size = int(yaml.safe_load(DATA_CONF.read_text())["batch_size"])
    batches = -(-args.samples // batch_size)
    dms = {arm: datamodule(args.cache_dir, arm, batch_size) for arm in ARMS}
    runs = {arm: loaders(dms[arm]) for arm in ARMS}
    for arm in ARMS:  # warm-up
        for path in PATHS:
            time_batches(runs[arm][path], 2)
    per_arm: dict[str, dict[str, list[float]]] = {p: {arm: [] for arm in ARMS} for p in PATHS}
    for r in range(args.reps):
        order = ARMS if r % 2 == 0 else ARMS[::-1]
        for arm in order:
            for path in PATHS if r % 2 == 0 else PATHS[::-1]:
                torch.manual_seed(r)
                per_arm[path][arm].append(time_batches(runs[arm][path], batches))

    entry = dms["none"].entries[dms["none"].train_sequences[0]]
    rgb = np.asarray(entry.array("rgb"))
    a, b = (np.ascontiguousarray(rgb[k].transpose(1, 2, 0)) for k in (0, 1))
    kitti = [cv2.resize(x, KITTI_CROP, interpolation=cv2.INTER_LINEAR) for x in (a, b)]
    dis = {
        f"{a.shape[1]}x{a.shape[0]}": time_dis(a, b, 50),
        f"{KITTI_CROP[0]}x{KITTI_CROP[1]}": time_dis(*kitti, 10),
    }
    change = flow_change(dms["none"], pairs=args.pairs)

    result = {
        "benchmark": "bench_augment",
        "world": "tiny",
        "crop_hw": [int(a.shape[0]), int(a.shape[1])],
        "modalities": ["rgb", "flow", "depth"],
        "threads": 1,
        "batch_size": batch_size,
        "num_workers": 0,
        "samples_per_rep": batches * batch_size,
        "reps": args.reps,
        "ms_per_sample": summary(per_arm["batch"]),
        "ms_per_sample_alone": summary(per_arm["alone"]),
        "dis_ms_per_pair": dis,
        "flow_change_rms_px": change,
        "flow_augment": {arm: (dms[arm].augment or {}).get("flow") for arm in ARMS},
        "host": host,
    }
    print(
        f"CPU: {host['cpu_model']}, 1 thread, {args.reps} reps x {batches} batches of "
        f"{batch_size} through the training loader"
    )
    print(f"{'arm':<14}{'path':<7}{'ms/sample median':>18}{'min':>8}{'max':>8}")
    for path, key in (("batch", "ms_per_sample"), ("alone", "ms_per_sample_alone")):
        for arm, v in result[key].items():
            print(f"{arm:<14}{path:<7}{v['median']:>18.3f}{v['min']:>8.3f}{v['max']:>8.3f}")
    for size, ms in dis.items():
        print(f"DIS medium, one pair at {size}: {ms['median']:.2f} ms")
    for key, c in change.items():
        print(f"DIS flow change under {key}: {c['rms_px']:.3f} px RMS")
    publish(result, "augment", BENCH, out=args.out, started=started)


if __name__ == "__main__":
    main()
