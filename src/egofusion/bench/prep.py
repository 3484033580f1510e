"""``prep_over_flow_only``: ``build_sequence_cache`` throughput over DIS flow alone.

Both sides run on the same frames of a KITTI-size sequence, interleaved (order alternating)
after a warm-up, both per flow pair: the figure is the share of preprocessing time that is
flow. One extra pass per repetition times PNG decoding and full-frame depth projection alone.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from egofusion.bench.settings import BenchSettings
from egofusion.bench.stats import median, paired_ratios, spread

__all__ = ["measure_prep"]


def measure_prep(s: BenchSettings, root: Path, work: Path) -> dict[str, Any]:
    """``build_sequence_cache`` (force rebuild) vs DIS medium alone, same frames, interleaved.

    The returned ``_entry`` is the built cache (for the loader and latency measurements); the
    caller pops it before writing JSON.
    """
    import cv2

    from egofusion.data.cache import PrepConfig, build_sequence_cache
    from egofusion.data.depth import project_lidar
    from egofusion.data.flow import FlowEstimator
    from egofusion.data.kitti import open_sequence

    seq = open_sequence(root, "00")
    n = len(seq)
    config = PrepConfig(flow_method="dis", flow_preset="medium")
    images = [seq.image(i) for i in range(n)]
    flow = FlowEstimator(method="dis", preset="medium")
    flow(images[0], images[1])  # warm-up
    cache_dir = work / "prep_cache"
    entry = build_sequence_cache(root, "00", cache_dir, config, progress=False)  # warm-up
    prep_t, flow_t, read_t, depth_t = [], [], [], []
    for r in range(s.prep_repeats):
        for side in ("prep", "flow") if r % 2 == 0 else ("flow", "prep"):
            t0 = time.perf_counter()
            if side == "prep":
                entry = build_sequence_cache(
                    root, "00", cache_dir, config, progress=False, force=True
                )
                prep_t.append(time.perf_counter() - t0)
            else:
                for i in range(n - 1):
                    flow(images[i], images[i + 1])
                flow_t.append(time.perf_counter() - t0)
        # Where the rest of the time goes (one pass, same frames): PNG decoding, projection.
        t0 = time.perf_counter()
        for i in range(n):
            seq.image(i)
        read_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for i in range(n):
            project_lidar(seq.scan(i), seq.calib.P2, seq.calib.T_cam0_velo, seq.image_size)
        depth_t.append(time.perf_counter() - t0)
    tp, tf = median(prep_t), median(flow_t)
    pairs = n - 1
    return {
        # Per flow pair on both sides (same pairs): the share of preprocessing time that is flow.
        **spread("prep_over_flow_only", paired_ratios(flow_t, prep_t)),
        "prep_frames_per_s": n / tp,
        "prep_pairs_per_s": pairs / tp,
        "flow_pairs_per_s": pairs / tf,
        "prep_ms_per_frame": 1e3 * tp / n,
        "flow_ms_per_pair": 1e3 * tf / pairs,
        "read_png_ms_per_frame": 1e3 * median(read_t) / n,
        "depth_full_frame_ms_per_frame": 1e3 * median(depth_t) / n,
        "frames": n,
        "image_wh": list(seq.image_size),
        "points_per_scan": int(seq.scan(0).shape[0]),
        "repeats": s.prep_repeats,
        "cv2_threads": cv2.getNumThreads(),
        "prep_s": [round(x, 4) for x in prep_t],
        "flow_s": [round(x, 4) for x in flow_t],
        "cache_bytes_per_frame_full": entry.nbytes / entry.n_frames,
        "_entry": entry,
    }
