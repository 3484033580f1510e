"""``latency_ms_full`` / ``latency_ms_cpu_preset``: raw files -> pose for one frame pair.

Read 2 PNGs + 1 scan, DIS medium flow (full frame, for context), LiDAR projection straight into
the crop, crop, normalise, model forward (eval, batch 1, ``inference_mode``); median and range
over ``latency_repeats`` frames after one warm-up, with the median split per stage.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from egofusion.bench.data import write_bench_sequence
from egofusion.bench.models import build_model
from egofusion.bench.settings import BenchSettings
from egofusion.bench.stats import median
from egofusion.bench.targets import LATENCY_BUDGET_MS

__all__ = ["latency_at", "measure_latency"]


def latency_at(s: BenchSettings, root: Path, entry, repeats: int) -> dict[str, Any]:
    """Median ms of read 2 PNGs + 1 scan -> flow -> depth -> crop -> normalise -> model(1)."""
    import torch

    from egofusion.data.cache import _crop_box  # the box the cache crops with
    from egofusion.data.datasets import IMAGENET_MEAN, IMAGENET_STD, compute_norm_stats
    from egofusion.data.depth import project_lidar
    from egofusion.data.flow import FlowEstimator
    from egofusion.data.kitti import open_sequence, read_image, read_velodyne

    seq = open_sequence(root, "00")
    top, left, h, w = _crop_box(seq)
    rows, cols = slice(top, top + h), slice(left, left + w)
    # Project straight into the crop, as the cache does (same result as project-then-crop).
    P2_crop = np.array([[1.0, 0, -left], [0, 1.0, -top], [0, 0, 1.0]]) @ seq.calib.P2
    stats = compute_norm_stats({"00": entry}, [("00", t) for t in range(entry.n_pairs)])
    fa, fb = (torch.from_numpy(v).view(1, 2, 1, 1) for v in stats.flow_affine)
    da, db = stats.depth_affine
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    flow_fn = FlowEstimator(method="dis", preset="medium")
    torch.manual_seed(0)
    model = build_model(s.encoder).eval()

    def once(i: int) -> dict[str, float]:
        t = [time.perf_counter()]
        img1 = read_image(seq.image_paths[i])
        img2 = read_image(seq.image_paths[i + 1])
        scan = read_velodyne(seq.scan_paths[i])
        t.append(time.perf_counter())
        f = flow_fn(img1, img2)  # (H, W, 2), full frame for context
        t.append(time.perf_counter())
        d = project_lidar(scan, P2_crop, seq.calib.T_cam0_velo, (w, h))  # (h, w)
        t.append(time.perf_counter())
        rgb = torch.from_numpy(np.ascontiguousarray(img1[rows, cols])).permute(2, 0, 1)[None]
        batch = {
            "rgb": (rgb.float().div_(255.0) - mean) / std,  # (1, 3, h, w)
            "flow": torch.from_numpy(np.ascontiguousarray(f[rows, cols])).permute(2, 0, 1)[None]
            * fa
            + fb,  # (1, 2, h, w)
            "depth": torch.from_numpy(d)[None, None] * da + db,  # (1, 1, h, w)
        }
        t.append(time.perf_counter())
        with torch.inference_mode():
            pose = model(batch).pose  # (1, 3)
        assert pose.shape == (1, 3)
        t.append(time.perf_counter())
        names = ("read", "flow", "depth", "crop_normalise", "model")
        return {k: 1e3 * (t[j + 1] - t[j]) for j, k in enumerate(names)}

    once(0)  # warm-up
    runs = [once(r % (len(seq) - 1)) for r in range(repeats)]
    split = {f"{k}_ms": median(x[k] for x in runs) for k in runs[0]}
    totals = [sum(x.values()) for x in runs]
    total = median(totals)
    return {
        "latency_ms": total,
        "latency_ms_min": min(totals),
        "latency_ms_max": max(totals),
        **split,
        "image_wh": list(seq.image_size),
        "input_hw": [h, w],
        "points_per_scan": int(read_velodyne(seq.scan_paths[0]).shape[0]),
        "repeats": repeats,
        "within_budget": total <= LATENCY_BUDGET_MS,
    }


def measure_latency(s: BenchSettings, full_root: Path, full_entry, work: Path) -> dict[str, Any]:
    from egofusion.data.cache import PrepConfig, build_sequence_cache

    cpu_root = write_bench_sequence(
        work / "cpu_seq", 3, s.cpu_size, s.cpu_scale, s.cpu_scan_azimuth
    )
    cpu_entry = build_sequence_cache(
        cpu_root, "00", work / "cpu_cache", PrepConfig(), progress=False
    )
    full = latency_at(s, full_root, full_entry, s.latency_repeats)
    cpu = latency_at(s, cpu_root, cpu_entry, s.latency_repeats)
    return {
        **{f"latency_ms_full{k[10:]}": v for k, v in full.items() if k.startswith("latency_ms")},
        **{
            f"latency_ms_cpu_preset{k[10:]}": v
            for k, v in cpu.items()
            if k.startswith("latency_ms")
        },
        "latency_budget_ms": LATENCY_BUDGET_MS,
        "full": full,
        "cpu_preset": cpu,
    }
