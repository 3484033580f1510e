"""``loader_over_model(_paper)``: train-loader samples/s over the model's training samples/s.

At the CPU preset the loader is ``EgoMotionDataModule.train_dataloader()``; at 219x1152 it is
``FrameDataset`` over a hand-made 8-frame KITTI-size sequence cached with
``build_sequence_cache``. Method (as ``benchmarks/bench_loader.py``): one warm-up pass, then
timed passes. The loader and the model are measured in separate loops, so the range of a ratio
is taken over every pair of a loader pass and a model repetition.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from typing import Any

from egofusion.bench.settings import BenchSettings
from egofusion.bench.stats import all_pair_ratios, median, spread

__all__ = ["loader_pass", "loader_rate", "measure_loader"]


def loader_pass(loader, max_batches: int | None) -> tuple[int, float]:
    """Samples and seconds of one pass over ``loader`` (at most ``max_batches`` batches)."""
    n, t0 = 0, time.perf_counter()
    for i, batch in enumerate(loader):
        n += batch["target"].shape[0]
        if max_batches is not None and i + 1 >= max_batches:
            break
    return n, time.perf_counter() - t0


def loader_rate(loader, passes: int, max_batches: int | None) -> dict[str, Any]:
    """Median samples/s over ``passes`` timed passes after one warm-up pass."""
    loader_pass(loader, max_batches)  # warm-up: worker start, page cache
    rates, samples = [], []
    for _ in range(passes):
        n, dt = loader_pass(loader, max_batches)
        rates.append(n / dt)
        samples.append(n)
    return {
        "samples_per_s": median(rates),
        "samples_per_s_per_pass": rates,
        "passes": passes,
        "samples_per_pass": samples,
    }


def _datamodule_loader(s: BenchSettings) -> dict[str, Any]:
    """Train loader of the data module at the CPU preset (world and caches built if missing)."""
    from egofusion.data.datamodule import EgoMotionDataModule

    runs, dm = {}, None
    for workers in s.loader_workers:
        dm = EgoMotionDataModule(
            source="synthetic",
            preset=s.preset,
            cache_dir=s.cache_dir,
            batch_size=s.batch_size,
            num_workers=workers,
            persistent_workers=workers > 0,
            progress=s.progress,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # sequences without LiDAR (03) are skipped
            t0 = time.perf_counter()
            dm.prepare_data()
            prep_wall = time.perf_counter() - t0
            dm.setup("fit")
        runs[f"workers_{workers}"] = {
            **loader_rate(dm.train_dataloader(), s.loader_passes, s.loader_max_batches),
            "num_workers": workers,
            "prepare_data_wall_s": round(prep_wall, 3),
        }
    assert dm is not None
    entries = dm.entries.values()
    n_frames = sum(e.n_frames for e in entries)
    return {
        "preset": s.preset,
        "runs": runs,
        "train_samples": len(dm.train_dataset),
        "input_wh": list(dm.image_size),
        "cache_bytes_per_frame": sum(e.nbytes for e in entries) / n_frames,
        "prep_s_per_frame_manifest": sum(e.manifest["build_seconds"] for e in entries) / n_frames,
    }


def _paper_loader(s: BenchSettings, entry) -> dict[str, Any]:
    """FrameDataset/DataLoader over the hand-made full-size cache, as the train loader reads.

    The few pairs are repeated to fill ``paper_loader_samples``; they are all in the page cache
    then, as the CPU-preset cache is after its warm-up pass, so both sides measure decode,
    normalisation, ColorJitter and collation rather than the disk.
    """
    import torch
    from torch.utils.data import DataLoader

    from egofusion.data.datasets import FrameDataset, compute_norm_stats

    seq = entry.manifest["sequence"]
    base = [(seq, t) for t in range(entry.n_pairs)]
    indices = (base * -(-s.paper_loader_samples // len(base)))[: s.paper_loader_samples]
    entries = {seq: entry}
    ds = FrameDataset(
        entries,
        indices,
        norm_stats=compute_norm_stats(entries, base),
        augment=True,  # the train split's ColorJitter
    )
    runs = {}
    for workers in s.loader_workers:
        loader = DataLoader(
            ds,
            batch_size=s.batch_size,
            shuffle=True,
            num_workers=workers,
            persistent_workers=workers > 0,
            generator=torch.Generator().manual_seed(0),
        )
        runs[f"workers_{workers}"] = {
            **loader_rate(loader, s.loader_passes, None),
            "num_workers": workers,
        }
        del loader
    return {"input_wh": list(entry.image_size), "runs": runs, "samples": len(indices)}


def measure_loader(
    s: BenchSettings,
    model_cpu_samples_per_s: Sequence[float],
    model_paper_samples_per_s: Sequence[float],
    entry,
) -> dict[str, Any]:
    """Loader rates over the model rates of each repetition (CPU preset, 219x1152)."""
    cpu = _datamodule_loader(s)
    paper = _paper_loader(s, entry)
    w0 = f"workers_{s.loader_workers[0]}"
    cpu_rates = cpu["runs"][w0]["samples_per_s_per_pass"]
    paper_rates = paper["runs"][w0]["samples_per_s_per_pass"]
    return {
        **spread("loader_over_model", all_pair_ratios(cpu_rates, model_cpu_samples_per_s)),
        **spread(
            "loader_over_model_paper", all_pair_ratios(paper_rates, model_paper_samples_per_s)
        ),
        "headline_num_workers": s.loader_workers[0],
        "model_samples_per_s_cpu_preset": median(model_cpu_samples_per_s),
        "model_samples_per_s_paper": median(model_paper_samples_per_s),
        "cpu_preset": cpu,
        "paper": paper,
        "cache_bytes_per_frame": cpu["cache_bytes_per_frame"],
    }
