"""`egofusion-bench`: the performance suite (training, loading, FLOP efficiency, preprocessing,
latency, memory), one JSON and one table with each figure against its target.

    egofusion-bench                       # full run (~15 min on 2 cores)
    egofusion-bench --quick --json q.json # tiny preset, fewer repetitions (< 5 min)

Every figure is a ratio (or a latency) measured within one run: both sides of a ratio are
timed in the same process, interleaved repetition by repetition after a warm-up, and the median
of the repetitions is kept, so a noisy shared machine shifts both sides alike.

Measurements (``measure_*`` functions, each returns a plain dict):

1. ``lightning_over_plain``: training samples/s of ``EgomotionModule`` under ``lightning.Trainer``
   over a plain PyTorch loop, same model (intermediate fusion, 2x resnet18 + PerDofHeads),
   batches, loss (PoseLoss), optimiser (AdamW) and resolution (CPU preset crop 27x144).
2. ``loader_over_model(_paper)``: ``EgoMotionDataModule`` train-loader samples/s over the model's
   training samples/s, at the CPU preset and at the paper crop 219x1152 (a hand-made 8-frame
   KITTI-size sequence, cached with ``build_sequence_cache``, read through ``FrameDataset``).
3. ``flops_fraction_of_gemm_peak(_cpu_preset)``: FLOP/s of one training step (FlopCounterMode
   over forward + backward, divided by the measured time of the whole step) over the float32
   ``torch.mm`` peak of this machine, contiguous and channels_last.
4. ``prep_over_flow_only``: preprocessing throughput (``build_sequence_cache``) over DIS flow
   alone on the same frames, i.e. the share of preprocessing time that is flow.
5. ``latency_ms_full`` / ``latency_ms_cpu_preset``: raw files -> pose for one frame pair.
6. ``peak_rss_gib``: peak RSS of a subprocess training at the paper crop, batch 12; and
   ``cache_bytes_per_frame`` from the cache manifests.

The data-loader method (warm-up pass, then the median of timed passes) follows
``benchmarks/bench_loader.py``, which stays the tool for loader studies (worker counts, prep
workers); the few lines needed are repeated here because ``benchmarks/`` is not installed.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import functools
import json
import math
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "TARGETS",
    "BenchSettings",
    "write_kitti_like_sequence",
    "measure_gemm_peak",
    "measure_lightning_over_plain",
    "measure_loader",
    "measure_flops",
    "measure_prep",
    "measure_latency",
    "measure_peak_rss",
    "run",
    "write_json",
    "render_table",
    "main",
]

#: key -> (comparison, target, unit, description). Keys without a target are informational.
TARGETS: dict[str, tuple[str | None, float | None, str, str]] = {
    "lightning_over_plain": (">=", 0.97, "x", "Lightning / plain loop, training samples/s"),
    "loader_over_model": (">=", 3.0, "x", "train loader / model samples/s, CPU preset"),
    "loader_over_model_paper": (">=", 3.0, "x", "loader / model samples/s, 219x1152"),
    "flops_fraction_of_gemm_peak": (">=", 0.40, "", "train-step FLOP/s / GEMM peak, 219x1152"),
    "flops_fraction_of_gemm_peak_channels_last": (
        ">=",
        0.40,
        "",
        "same, channels_last model and inputs",
    ),
    "flops_fraction_of_gemm_peak_cpu_preset": (None, None, "", "same at the CPU preset 27x144"),
    "gemm_peak_gflops": (None, None, "GFLOP/s", "float32 torch.mm peak"),
    "prep_over_flow_only": (">=", 0.80, "x", "build_sequence_cache / DIS flow only, per pair"),
    "latency_ms_full": ("<=", 100.0, "ms", "raw files -> pose, 1241x376 -> 219x1152"),
    "latency_ms_cpu_preset": ("<=", 100.0, "ms", "raw files -> pose, 155x47 -> 27x144"),
    "peak_rss_gib": (None, None, "GiB", "peak RSS, training 219x1152 batch 12"),
    "cache_bytes_per_frame": (None, None, "B", "cache size per frame, loader preset"),
    "cache_bytes_per_frame_full": (None, None, "B", "cache size per frame, 219x1152"),
}
LATENCY_BUDGET_MS = 100.0  # KITTI: 10 Hz camera and LiDAR

# KITTI odometry sequence 00 (public calibration): rectified intrinsics shared by P0..P3 at
# 1241x376, camera 2's offset column of P2, and Tr (velodyne -> cam0).
_KITTI_SIZE = (1241, 376)
_KITTI_K = np.array([[718.856, 0.0, 607.1928], [0.0, 718.856, 185.2157], [0.0, 0.0, 1.0]])
_KITTI_P2_COL3 = np.array([45.38225, -0.1130887, 0.003779761])
_KITTI_TR = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class BenchSettings:
    """Sizes of every measurement; :meth:`full`, :meth:`quick` and :meth:`smoke` are the presets.

    ``encoder`` is the registry name of both branch encoders (resnet18 = the default model);
    ``paper_size`` is the raw ``(W, H)`` of the hand-made sequence and ``paper_scale`` its crop
    scale (1241x376 at scale 1 -> the Eigen crop 219x1152); ``cpu_size``/``cpu_scale`` the same
    for the CPU preset (155x47 at 0.125 -> 27x144).
    """

    preset: str = "default"
    cache_dir: str = ".egofusion_cache"
    encoder: str = "resnet18"
    batch_size: int = 12
    paper_batch: int = 4
    rss_batch: int = 12
    paper_size: tuple[int, int] = _KITTI_SIZE
    paper_scale: float = 1.0
    cpu_size: tuple[int, int] = (155, 47)
    cpu_scale: float = 0.125
    prep_frames: int = 8
    scan_azimuth: int = 1900  # x 64 beams = 121,600 rays, about a KITTI HDL-64E scan
    cpu_scan_azimuth: int = 720  # as the default synthetic preset
    train_batches: int = 30
    warmup_batches: int = 5
    repeats: int = 5
    flops_repeats: int = 5
    prep_repeats: int = 5
    latency_repeats: int = 15
    loader_passes: int = 5
    loader_max_batches: int | None = None
    loader_workers: tuple[int, ...] = (0, 2)
    paper_loader_samples: int = 96
    gemm_n: int = 2048
    gemm_repeats: int = 10
    rss_steps: int = 2
    progress: bool = False

    @classmethod
    def full(cls, **kw: Any) -> BenchSettings:
        return cls(**kw)

    @classmethod
    def quick(cls, **kw: Any) -> BenchSettings:
        base = dict(
            preset="tiny",
            train_batches=10,
            warmup_batches=2,
            repeats=3,
            flops_repeats=2,
            prep_repeats=3,
            latency_repeats=5,
            loader_passes=3,
            loader_max_batches=20,
            loader_workers=(0,),
            paper_loader_samples=36,
            gemm_repeats=5,
            rss_steps=2,
        )
        base.update(kw)
        return cls(**base)

    @classmethod
    def smoke(cls, **kw: Any) -> BenchSettings:
        """Seconds-sized: tiny encoder, quarter-size "paper" frames; for the test suite."""
        base = dict(
            preset="tiny",
            encoder="test_tiny",
            batch_size=4,
            paper_batch=2,
            rss_batch=2,
            paper_size=(311, 94),
            paper_scale=0.25,
            prep_frames=4,
            scan_azimuth=200,
            cpu_scan_azimuth=100,
            train_batches=4,
            warmup_batches=1,
            repeats=1,
            flops_repeats=1,
            prep_repeats=1,
            latency_repeats=2,
            loader_passes=1,
            loader_max_batches=3,
            loader_workers=(0,),
            paper_loader_samples=8,
            gemm_n=256,
            gemm_repeats=2,
            rss_steps=1,
        )
        base.update(kw)
        return cls(**base)


# --------------------------------------------------------------------------- helpers


def _median(xs: Iterable[float]) -> float:
    return float(statistics.median(list(xs)))


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b > 0 else math.nan


def _host() -> dict[str, Any]:
    import cv2
    import lightning
    import torch

    return {
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch_interop_threads": torch.get_num_interop_threads(),
        "cv2_threads": cv2.getNumThreads(),
        "omp_num_threads_env": os.environ.get("OMP_NUM_THREADS"),
        "omp_wait_policy_env": os.environ.get("OMP_WAIT_POLICY"),
        # Other processes on the machine: the 1-minute load average (2 cores: > 2 is contended).
        "loadavg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "torch": torch.__version__,
        "lightning": lightning.__version__,
        "opencv": cv2.__version__,
        "mkldnn": bool(torch.backends.mkldnn.is_available()),
        "cuda": bool(torch.cuda.is_available()),
    }


def _build_model(encoder: str = "resnet18"):
    """The default network of conf/: intermediate fusion, rgb | flow+depth, PerDofHeads."""
    from egofusion.models.encoders import build_encoder
    from egofusion.models.fusion import IntermediateFusion
    from egofusion.models.heads import PerDofHeads

    return IntermediateFusion(
        modalities=("rgb", "flow", "depth"),
        encoder=functools.partial(build_encoder, name=encoder, pretrained=False),
        head=functools.partial(PerDofHeads, hidden=(2048, 512), dropout=0.3),
        grouping="paper",
    )


def _loss():
    from egofusion.models.loss import PoseLoss

    return PoseLoss(w_tr=1.0, w_rt=10.0)  # conf/config.yaml


def _optimizer_factory():
    import torch

    return functools.partial(torch.optim.AdamW, lr=1e-4, weight_decay=1e-2)  # conf/optimizer


def _random_batch(batch: int, hw: tuple[int, int], seed: int = 0) -> dict[str, Any]:
    """A training batch like the data module's: rgb (B,3,H,W), flow (B,2,H,W), depth, target."""
    import torch

    g = torch.Generator().manual_seed(seed)
    h, w = hw
    return {
        "rgb": torch.randn(batch, 3, h, w, generator=g),
        "flow": torch.randn(batch, 2, h, w, generator=g),
        "depth": torch.randn(batch, 1, h, w, generator=g),
        "target": torch.randn(batch, 3, generator=g) * torch.tensor([0.05, 1.0, 0.01]),
    }


def _to_channels_last(batch: Mapping[str, Any]) -> dict[str, Any]:
    import torch

    return {
        k: v.contiguous(memory_format=torch.channels_last)
        if isinstance(v, torch.Tensor) and v.dim() == 4
        else v
        for k, v in batch.items()
    }


def _train_step(model, loss_fn, optimizer, batch) -> None:
    optimizer.zero_grad(set_to_none=True)
    out = model(batch)
    loss = loss_fn(out.pose, batch["target"])["loss"]
    loss.backward()
    optimizer.step()


def _crop_hw(size: tuple[int, int], scale: float) -> tuple[int, int]:
    from egofusion.data.crop import eigen_crop_box

    _, _, h, w = eigen_crop_box(size, scale)
    return h, w


# --------------------------------------------------------------------------- test data on disk


def _texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """``(H, W, 3)`` uint8 value noise at three scales: corners at every scale for DIS."""
    import cv2

    img = np.zeros((height, width, 3), np.float32)
    for cell, weight in ((2, 0.25), (8, 0.4), (32, 0.35)):
        gh, gw = -(-height // cell) + 1, -(-width // cell) + 1
        coarse = rng.random((gh, gw, 3), dtype=np.float32)
        up = cv2.resize(coarse, (gw * cell, gh * cell), interpolation=cv2.INTER_CUBIC)
        img += weight * up[:height, :width]
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def _hdl64_scan(rng: np.random.Generator, n_azimuth: int) -> np.ndarray:
    """A scan shaped like KITTI's HDL-64E: 64 beams (+2 to -24.8 deg) x ``n_azimuth`` steps.

    Rays hit the ground (sensor 1.73 m above it) or an obstacle 4-80 m away whose range
    varies smoothly with azimuth; ``(M, 4)`` float32 x, y, z, reflectance in the velodyne frame
    (x forward, y left, z up). ``n_azimuth=1900`` gives ~120k points, as a real scan.
    """
    el = np.deg2rad(np.linspace(2.0, -24.8, 64))[:, None]  # (64, 1)
    az = np.linspace(-np.pi, np.pi, n_azimuth, endpoint=False)[None, :]  # (1, A)
    walls = np.interp(
        np.linspace(0, 36, n_azimuth), np.arange(37), rng.uniform(4.0, 80.0, 37)
    )  # (A,) range of the obstacle around the car
    with np.errstate(divide="ignore"):
        r_ground = np.where(np.sin(el) < 0, 1.73 / -np.sin(el), np.inf)  # (64, 1)
    r = np.minimum(r_ground, walls[None, :]) + rng.normal(0.0, 0.02, (64, n_azimuth))
    pts = np.stack(
        [
            r * np.cos(el) * np.cos(az),
            r * np.cos(el) * np.sin(az),
            r * np.sin(el),
            rng.uniform(0.0, 1.0, r.shape),
        ],
        axis=-1,
    ).reshape(-1, 4)
    return pts.astype(np.float32)


def write_kitti_like_sequence(
    root: str | os.PathLike,
    seq_id: str = "00",
    n_frames: int = 8,
    size: tuple[int, int] = _KITTI_SIZE,
    scale: float = 1.0,
    scan_azimuth: int = 1900,
    seed: int = 0,
) -> Path:
    """Write a KITTI-layout sequence (writers of :mod:`egofusion.data.kitti` only); returns root.

    Images ``size`` ``(W, H)`` of a texture sliding 3 px per frame (``size`` x 1/1241 of that),
    HDL-64-like scans, 1 m straight steps, KITTI seq-00 calibration with intrinsics scaled to
    ``size``; ``scale`` != 1 is written as ``S`` so the cache crops at that scale.
    """
    from egofusion.data.kitti import (
        Calibration,
        write_calib,
        write_image,
        write_poses,
        write_times,
        write_velodyne,
    )
    from egofusion.geometry import integrate_targets

    root = Path(root)
    W, H = size
    K = _KITTI_K.copy()
    K[0] *= W / _KITTI_SIZE[0]
    K[1] *= H / _KITTI_SIZE[1]
    t2 = np.linalg.solve(_KITTI_K, _KITTI_P2_COL3)  # metres; the same at every size
    P2 = K @ np.hstack([np.eye(3), t2[:, None]])
    P0 = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
    calib = Calibration(
        P={"P0": P0, "P1": P0.copy(), "P2": P2, "P3": P2.copy()},
        T_cam0_velo=_KITTI_TR.copy(),
        scale=scale,
    )
    seq_dir = root / "sequences" / seq_id
    write_calib(seq_dir / "calib.txt", calib)
    write_times(seq_dir / "times.txt", np.arange(n_frames) * 0.1)
    targets = np.tile([0.0, 1.0, 0.0], (n_frames - 1, 1))  # (dx, dz, dyaw) per frame
    write_poses(root / "poses" / f"{seq_id}.txt", integrate_targets(targets))
    rng = np.random.default_rng(seed)
    shift = max(1, round(3 * W / _KITTI_SIZE[0]))
    base = _texture(rng, H, W + shift * n_frames)
    for i in range(n_frames):
        frame = np.ascontiguousarray(base[:, shift * i : shift * i + W])
        write_image(seq_dir / "image_2" / f"{i:06d}.png", frame)
        write_velodyne(seq_dir / "velodyne" / f"{i:06d}.bin", _hdl64_scan(rng, scan_azimuth))
    return root


# --------------------------------------------------------------------------- 3. GEMM peak


def measure_gemm_peak(n: int = 2048, repeats: int = 10) -> dict[str, Any]:
    """Median GFLOP/s of ``torch.mm`` of two ``(n, n)`` float32 matrices, default threads."""
    import torch

    a, b = torch.randn(n, n), torch.randn(n, n)
    out = torch.empty(n, n)
    for _ in range(2):
        torch.mm(a, b, out=out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        torch.mm(a, b, out=out)
        times.append(time.perf_counter() - t0)
    flop = 2.0 * n**3
    return {
        "gemm_peak_gflops": flop / _median(times) / 1e9,
        "gemm_best_gflops": flop / min(times) / 1e9,
        "n": n,
        "repeats": repeats,
        "threads": torch.get_num_threads(),
        "seconds": [round(t, 5) for t in times],
    }


# --------------------------------------------------------------------------- 1. Lightning


class _ListDataset:
    """Pre-materialised batches as a map-style dataset (used with ``batch_size=None``)."""

    def __init__(self, batches: list[dict[str, Any]]) -> None:
        self.batches = batches

    def __len__(self) -> int:
        return len(self.batches)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.batches[i]


def _batch_loader(batches: list[dict[str, Any]]):
    from torch.utils.data import DataLoader

    # batch_size=None: each item already is a batch; both sides iterate this same loader.
    return DataLoader(_ListDataset(batches), batch_size=None, shuffle=False, num_workers=0)


def _plain_rate(model, batches, warmup: int) -> dict[str, float]:

    loss_fn = _loss()
    optimizer = _optimizer_factory()(params=model.parameters())
    model.train()
    n, starts = 0, []
    t_start = time.perf_counter()
    for i, batch in enumerate(_batch_loader(batches)):
        if i >= warmup:
            starts.append(time.perf_counter())  # batch fetched, as Lightning's batch_start
            n += batch["target"].shape[0]
        _train_step(model, loss_fn, optimizer, batch)
    t_end = time.perf_counter()
    return _rates(n, starts, t_end, t_start)


def _rates(n: int, starts: list[float], t_end: float, t_start: float) -> dict[str, Any]:
    """Samples/s over the timed batches, and the per-batch periods (start to next start)."""
    periods = [b - a for a, b in zip(starts, starts[1:] + [t_end], strict=True)]
    return {
        "samples_per_s": n / (t_end - starts[0]),
        "periods_s": periods,
        "batch_size": n / len(starts),
        "wall_s": t_end - t_start,
    }


def _lightning_rate(model, batches, warmup: int) -> dict[str, float]:
    import lightning.pytorch as pl

    from egofusion.training.module import EgomotionModule

    class StepTimer(pl.Callback):
        """Times batches ``warmup..end`` the way the plain loop does (batch fetched -> done)."""

        def __init__(self) -> None:
            self.starts: list[float] = []
            self.t1 = 0.0
            self.n = 0

        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            if batch_idx >= warmup:
                self.starts.append(time.perf_counter())
                self.n += batch["target"].shape[0]

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            if batch_idx >= warmup:
                self.t1 = time.perf_counter()

    module = EgomotionModule(model=model, loss=_loss(), optimizer=_optimizer_factory())
    timer = StepTimer()
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        precision="32-true",
        max_epochs=1,
        limit_train_batches=len(batches),
        limit_val_batches=0,
        num_sanity_val_steps=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[timer],
    )
    t_start = time.perf_counter()
    trainer.fit(module, train_dataloaders=_batch_loader(batches))
    t_end = time.perf_counter()
    return _rates(timer.n, timer.starts, timer.t1, t_start) | {"wall_s": t_end - t_start}


def measure_lightning_over_plain(s: BenchSettings) -> dict[str, Any]:
    """Training samples/s, EgomotionModule + Trainer.fit vs a plain loop; interleaved reps."""
    import logging

    import torch

    hw = _crop_hw(s.cpu_size, s.cpu_scale)
    batches = [_random_batch(s.batch_size, hw, seed=i) for i in range(s.train_batches)]
    torch.manual_seed(0)
    init = _build_model(s.encoder)
    plain, light = [], []
    for logger_name in ("lightning.pytorch", "lightning.fabric"):
        logging.getLogger(logger_name).setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no val loader", "few workers": expected here
        _plain_rate(copy.deepcopy(init), batches, s.warmup_batches)  # process-wide warm-up
        # Alternate the order so neither side always runs right after the other's warm state.
        for r in range(s.repeats):
            sides = [("plain", plain), ("lightning", light)]
            for name, out in sides if r % 2 == 0 else sides[::-1]:
                model = copy.deepcopy(init)
                fn = _plain_rate if name == "plain" else _lightning_rate
                out.append(fn(model, batches, s.warmup_batches))
    # Headline: batch size over the median per-batch period, pooled over the repetitions; a
    # burst of load from another process then spoils a few periods, not a whole repetition.
    p = s.batch_size / _median(t for x in plain for t in x["periods_s"])
    lt = s.batch_size / _median(t for x in light for t in x["periods_s"])
    p_tot = _median(x["samples_per_s"] for x in plain)
    l_tot = _median(x["samples_per_s"] for x in light)
    ratios = [a["samples_per_s"] / b["samples_per_s"] for a, b in zip(light, plain, strict=True)]
    return {
        "lightning_over_plain": _ratio(lt, p),
        "lightning_samples_per_s": lt,
        "plain_samples_per_s": p,
        "lightning_over_plain_total_time": _ratio(l_tot, p_tot),
        "per_repeat_ratio_total_time": [round(x, 4) for x in ratios],
        "lightning_periods_s": [[round(t, 4) for t in x["periods_s"]] for x in light],
        "plain_periods_s": [[round(t, 4) for t in x["periods_s"]] for x in plain],
        "lightning_over_plain_wall": _ratio(
            _median(x["wall_s"] for x in plain), _median(x["wall_s"] for x in light)
        ),
        "lightning_wall_s": [round(x["wall_s"], 3) for x in light],
        "plain_wall_s": [round(x["wall_s"], 3) for x in plain],
        "batch_size": s.batch_size,
        "input_hw": list(hw),
        "batches_per_repeat": s.train_batches,
        "timed_batches": s.train_batches - s.warmup_batches,
        "repeats": s.repeats,
        "encoder": s.encoder,
    }


# --------------------------------------------------------------------------- 3. FLOPs


def _step_flops(model, batch) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    loss_fn = _loss()
    model.train()
    model.zero_grad(set_to_none=True)
    with FlopCounterMode(display=False) as counter:
        out = model(batch)
        loss_fn(out.pose, batch["target"])["loss"].backward()
    model.zero_grad(set_to_none=True)
    return int(counter.get_total_flops())


def _flops_at(s: BenchSettings, hw: tuple[int, int], batch_size: int, repeats: int, gemm: float):
    """Step time and FLOP efficiency at one resolution, contiguous vs channels_last."""
    import torch

    torch.manual_seed(0)
    base = _build_model(s.encoder)
    batch = _random_batch(batch_size, hw)
    flops = _step_flops(base, batch)
    variants = {}
    for name in ("contiguous", "channels_last"):
        model = copy.deepcopy(base)
        b = batch
        if name == "channels_last":
            model = model.to(memory_format=torch.channels_last)
            b = _to_channels_last(batch)
        model.train()
        opt = _optimizer_factory()(params=model.parameters())
        variants[name] = {"model": model, "batch": b, "opt": opt, "times": []}
    loss_fn = _loss()
    for v in variants.values():  # warm-up: allocator, oneDNN primitives, AdamW state
        _train_step(v["model"], loss_fn, v["opt"], v["batch"])
    # The GEMM peak is re-measured between the steps, so that load from other processes on a
    # shared machine weighs on the numerator and the denominator alike.
    n = s.gemm_n
    a, b, c = torch.randn(n, n), torch.randn(n, n), torch.empty(n, n)
    gemm_times = []
    for r in range(repeats):
        for _ in range(3):
            t0 = time.perf_counter()
            torch.mm(a, b, out=c)
            gemm_times.append(time.perf_counter() - t0)
        order = list(variants.values())
        for v in order if r % 2 == 0 else order[::-1]:
            t0 = time.perf_counter()
            _train_step(v["model"], loss_fn, v["opt"], v["batch"])
            v["times"].append(time.perf_counter() - t0)
    gemm_local = 2.0 * n**3 / _median(gemm_times) / 1e9
    peak = gemm_local if math.isfinite(gemm_local) and gemm_local > 0 else gemm
    out: dict[str, Any] = {
        "input_hw": list(hw),
        "batch_size": batch_size,
        "flops_per_step": flops,
        "gflops_per_sample": flops / batch_size / 1e9,
        "repeats": repeats,
        "gemm_gflops_interleaved": gemm_local,
        "gemm_gflops_standalone": gemm,
    }
    for name, v in variants.items():
        t = _median(v["times"])
        out[name] = {
            "step_s": t,
            "samples_per_s": batch_size / t,
            "gflops_per_s": flops / t / 1e9,
            "fraction_of_gemm_peak": flops / t / 1e9 / peak,
            "fraction_of_standalone_gemm_peak": flops / t / 1e9 / gemm,
            "step_times_s": [round(x, 4) for x in v["times"]],
        }
    out["channels_last_speedup"] = _ratio(
        out["contiguous"]["step_s"], out["channels_last"]["step_s"]
    )
    return out


def measure_flops(s: BenchSettings, gemm_gflops: float) -> dict[str, Any]:
    cpu = _flops_at(
        s, _crop_hw(s.cpu_size, s.cpu_scale), s.batch_size, max(3, s.flops_repeats), gemm_gflops
    )
    paper = _flops_at(
        s, _crop_hw(s.paper_size, s.paper_scale), s.paper_batch, s.flops_repeats, gemm_gflops
    )
    return {
        "flops_fraction_of_gemm_peak": paper["contiguous"]["fraction_of_gemm_peak"],
        "flops_fraction_of_gemm_peak_channels_last": paper["channels_last"][
            "fraction_of_gemm_peak"
        ],
        "flops_fraction_of_gemm_peak_cpu_preset": cpu["contiguous"]["fraction_of_gemm_peak"],
        "flops_fraction_of_gemm_peak_cpu_preset_channels_last": cpu["channels_last"][
            "fraction_of_gemm_peak"
        ],
        "paper": paper,
        "cpu_preset": cpu,
    }


# --------------------------------------------------------------------------- 2. loader


def loader_pass(loader, max_batches: int | None) -> tuple[int, float]:
    """Samples and seconds of one pass over ``loader`` (at most ``max_batches`` batches)."""
    n, t0 = 0, time.perf_counter()
    for i, batch in enumerate(loader):
        n += batch["target"].shape[0]
        if max_batches is not None and i + 1 >= max_batches:
            break
    return n, time.perf_counter() - t0


def _loader_rate(loader, passes: int, max_batches: int | None) -> dict[str, Any]:
    loader_pass(loader, max_batches)  # warm-up: worker start, page cache
    rates, samples = [], []
    for _ in range(passes):
        n, dt = loader_pass(loader, max_batches)
        rates.append(n / dt)
        samples.append(n)
    return {"samples_per_s": _median(rates), "passes": passes, "samples_per_pass": samples}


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
            **_loader_rate(dm.train_dataloader(), s.loader_passes, s.loader_max_batches),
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
            **_loader_rate(loader, s.loader_passes, None),
            "num_workers": workers,
        }
        del loader
    return {"input_wh": list(entry.image_size), "runs": runs, "samples": len(indices)}


def measure_loader(
    s: BenchSettings, model_cpu_samples_per_s: float, model_paper_samples_per_s: float, entry
) -> dict[str, Any]:
    cpu = _datamodule_loader(s)
    paper = _paper_loader(s, entry)
    w0 = f"workers_{s.loader_workers[0]}"
    return {
        "loader_over_model": _ratio(cpu["runs"][w0]["samples_per_s"], model_cpu_samples_per_s),
        "loader_over_model_paper": _ratio(
            paper["runs"][w0]["samples_per_s"], model_paper_samples_per_s
        ),
        "headline_num_workers": s.loader_workers[0],
        "model_samples_per_s_cpu_preset": model_cpu_samples_per_s,
        "model_samples_per_s_paper": model_paper_samples_per_s,
        "cpu_preset": cpu,
        "paper": paper,
        "cache_bytes_per_frame": cpu["cache_bytes_per_frame"],
    }


# --------------------------------------------------------------------------- 4. preprocessing


def measure_prep(s: BenchSettings, root: Path, work: Path) -> dict[str, Any]:
    """``build_sequence_cache`` (force rebuild) vs DIS medium alone, same frames, interleaved."""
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
    tp, tf = _median(prep_t), _median(flow_t)
    pairs = n - 1
    return {
        # Per flow pair on both sides: the share of preprocessing time that is flow.
        "prep_over_flow_only": _ratio(tf, tp),
        "prep_frames_per_s": n / tp,
        "prep_pairs_per_s": pairs / tp,
        "flow_pairs_per_s": pairs / tf,
        "prep_ms_per_frame": 1e3 * tp / n,
        "flow_ms_per_pair": 1e3 * tf / pairs,
        "read_png_ms_per_frame": 1e3 * _median(read_t) / n,
        "depth_full_frame_ms_per_frame": 1e3 * _median(depth_t) / n,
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


# --------------------------------------------------------------------------- 5. latency


def _latency_at(s: BenchSettings, root: Path, entry, repeats: int) -> dict[str, Any]:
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
    model = _build_model(s.encoder).eval()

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
    split = {f"{k}_ms": _median(x[k] for x in runs) for k in runs[0]}
    total = _median(sum(x.values()) for x in runs)
    return {
        "latency_ms": total,
        **split,
        "image_wh": list(seq.image_size),
        "input_hw": [h, w],
        "points_per_scan": int(read_velodyne(seq.scan_paths[0]).shape[0]),
        "repeats": repeats,
        "within_budget": total <= LATENCY_BUDGET_MS,
    }


def measure_latency(s: BenchSettings, full_root: Path, full_entry, work: Path) -> dict[str, Any]:
    from egofusion.data.cache import PrepConfig, build_sequence_cache

    cpu_root = write_kitti_like_sequence(
        work / "cpu_seq",
        n_frames=3,
        size=s.cpu_size,
        scale=s.cpu_scale,
        scan_azimuth=s.cpu_scan_azimuth,
    )
    cpu_entry = build_sequence_cache(
        cpu_root, "00", work / "cpu_cache", PrepConfig(), progress=False
    )
    full = _latency_at(s, full_root, full_entry, s.latency_repeats)
    cpu = _latency_at(s, cpu_root, cpu_entry, s.latency_repeats)
    return {
        "latency_ms_full": full["latency_ms"],
        "latency_ms_cpu_preset": cpu["latency_ms"],
        "latency_budget_ms": LATENCY_BUDGET_MS,
        "full": full,
        "cpu_preset": cpu,
    }


# --------------------------------------------------------------------------- 6. memory


def _rss_child(spec: str) -> None:
    """Run in a fresh interpreter: train ``steps`` steps, print peak RSS and step times (JSON)."""
    import torch

    cfg = json.loads(spec)
    kib = _vm_hwm_kib() or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    torch.manual_seed(0)
    model = _build_model(cfg["encoder"]).train()
    batch = _random_batch(cfg["batch"], tuple(cfg["hw"]))
    opt = _optimizer_factory()(params=model.parameters())
    loss_fn = _loss()
    before = _vm_hwm_kib() or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    times = []
    for _ in range(cfg["steps"]):
        t0 = time.perf_counter()
        _train_step(model, loss_fn, opt, batch)
        times.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "hwm_kib": _vm_hwm_kib(),
                "imports_kib": kib,
                "before_kib": before,
                "ru_maxrss_kib": peak,
                "step_s": times,
            }
        )
    )


def _vm_hwm_kib() -> int | None:
    """Peak RSS of this process's own address space (``VmHWM``), None where /proc is absent.

    Preferred over ``ru_maxrss``: Linux carries ``ru_maxrss`` over ``execve``, so a child
    started from a large parent reports at least the parent's peak at fork time.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def measure_peak_rss(s: BenchSettings) -> dict[str, Any]:
    hw = _crop_hw(s.paper_size, s.paper_scale)
    spec = json.dumps(
        {"encoder": s.encoder, "batch": s.rss_batch, "hw": list(hw), "steps": s.rss_steps}
    )
    code = "import sys; from egofusion.bench import _rss_child; _rss_child(sys.argv[1])"
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    proc = subprocess.run(
        [sys.executable, "-c", code, spec], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"peak-RSS subprocess failed (rc {proc.returncode}):\n{proc.stderr[-2000:]}"
        )
    child = json.loads(proc.stdout.strip().splitlines()[-1])
    children_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    gib = 1024.0**2  # ru_maxrss is in KiB on Linux
    peak_kib = child["hwm_kib"] if child["hwm_kib"] is not None else child["ru_maxrss_kib"]
    return {
        "peak_rss_gib": peak_kib / gib,
        "peak_rss_source": "VmHWM" if child["hwm_kib"] is not None else "ru_maxrss",
        "rss_after_imports_gib": child["imports_kib"] / gib,
        "rss_model_built_gib": child["before_kib"] / gib,
        "child_ru_maxrss_gib": child["ru_maxrss_kib"] / gib,
        # Both ru_maxrss figures include the parent's peak at fork (kept over execve) and,
        # for RUSAGE_CHILDREN, every child waited for so far (DataLoader workers included).
        "rusage_children_max_gib": children_kib / gib,
        "rusage_children_max_before_gib": before / gib,
        "step_s": [round(x, 3) for x in child["step_s"]],
        "samples_per_s_last_step": s.rss_batch / child["step_s"][-1],
        "batch_size": s.rss_batch,
        "input_hw": list(hw),
        "steps": s.rss_steps,
    }


# --------------------------------------------------------------------------- suite


def run(s: BenchSettings, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every measurement with settings ``s``; returns the JSON-ready result dict."""
    import torch

    log = log or (lambda msg: None)
    t_start = time.perf_counter()
    result: dict[str, Any] = {
        "benchmark": "egofusion-bench",
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "settings": asdict(s),
        "host": _host(),
    }
    details: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    clock = [time.perf_counter()]

    def lap(name: str) -> None:
        now = time.perf_counter()
        seconds[name] = round(now - clock[0], 2)
        clock[0] = now

    work = Path(tempfile.mkdtemp(prefix="egofusion_bench_"))
    try:
        log("GEMM peak")
        details["gemm"] = measure_gemm_peak(s.gemm_n, s.gemm_repeats)
        gemm = details["gemm"]["gemm_peak_gflops"]
        lap("gemm")
        log("Lightning vs plain loop")
        details["lightning"] = measure_lightning_over_plain(s)
        lap("lightning")
        log("FLOP efficiency")
        details["flops"] = measure_flops(s, gemm)
        lap("flops")
        log("full-size sequence + preprocessing")
        full_root = write_kitti_like_sequence(
            work / "full_seq",
            n_frames=s.prep_frames,
            size=s.paper_size,
            scale=s.paper_scale,
            scan_azimuth=s.scan_azimuth,
        )
        details["prep"] = measure_prep(s, full_root, work)
        full_entry = details["prep"].pop("_entry")
        lap("prep")
        log("data loaders")
        details["loader"] = measure_loader(
            s,
            details["lightning"]["plain_samples_per_s"],
            details["flops"]["paper"]["contiguous"]["samples_per_s"],
            full_entry,
        )
        lap("loader")
        log("latency")
        details["latency"] = measure_latency(s, full_root, full_entry, work)
        lap("latency")
        log("peak RSS (subprocess)")
        details["memory"] = measure_peak_rss(s)
        lap("memory")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    d = details
    result.update(
        {
            "lightning_over_plain": d["lightning"]["lightning_over_plain"],
            "loader_over_model": d["loader"]["loader_over_model"],
            "loader_over_model_paper": d["loader"]["loader_over_model_paper"],
            "flops_fraction_of_gemm_peak": d["flops"]["flops_fraction_of_gemm_peak"],
            "flops_fraction_of_gemm_peak_channels_last": d["flops"][
                "flops_fraction_of_gemm_peak_channels_last"
            ],
            "flops_fraction_of_gemm_peak_cpu_preset": d["flops"][
                "flops_fraction_of_gemm_peak_cpu_preset"
            ],
            "flops_fraction_of_gemm_peak_cpu_preset_channels_last": d["flops"][
                "flops_fraction_of_gemm_peak_cpu_preset_channels_last"
            ],
            "flops_batch_size_paper": s.paper_batch,
            "gemm_peak_gflops": d["gemm"]["gemm_peak_gflops"],
            "prep_over_flow_only": d["prep"]["prep_over_flow_only"],
            "latency_ms_full": d["latency"]["latency_ms_full"],
            "latency_ms_cpu_preset": d["latency"]["latency_ms_cpu_preset"],
            "latency_budget_ms": LATENCY_BUDGET_MS,
            "latency_split_ms_full": _split(d["latency"]["full"]),
            "latency_split_ms_cpu_preset": _split(d["latency"]["cpu_preset"]),
            "peak_rss_gib": d["memory"]["peak_rss_gib"],
            "cache_bytes_per_frame": d["loader"]["cache_bytes_per_frame"],
            "cache_bytes_per_frame_preset": s.preset,
            "cache_bytes_per_frame_full": d["prep"]["cache_bytes_per_frame_full"],
        }
    )
    result["passed"] = {k: _passes(k, result[k]) for k, t in TARGETS.items() if t[0] is not None}
    result["targets"] = {k: {"op": t[0], "value": t[1]} for k, t in TARGETS.items() if t[0]}
    result["details"] = details
    result["seconds_per_measurement"] = seconds
    result["total_seconds"] = round(time.perf_counter() - t_start, 1)
    result["host"]["torch_threads_end"] = torch.get_num_threads()
    if hasattr(os, "getloadavg"):
        result["host"]["loadavg_1min_end"] = os.getloadavg()[0]
    return result


def _split(lat: Mapping[str, Any]) -> dict[str, float]:
    return {k[:-3]: v for k, v in lat.items() if k.endswith("_ms") and k != "latency_ms"}


def _passes(key: str, value: float) -> bool | None:
    op, target = TARGETS[key][:2]
    if op is None or target is None or value is None or not math.isfinite(value):
        return None
    return bool(value >= target) if op == ">=" else bool(value <= target)


def write_json(path: str | os.PathLike, result: Mapping[str, Any]) -> Path:
    """Write ``result`` atomically: a temp file in the same folder, fsync, then ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(result, f, indent=2, default=_json_default)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (tuple, set)):
        return list(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _fmt(value: Any, unit: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if unit == "B":
        return f"{value / 1024:,.1f} KiB"
    if unit == "GFLOP/s":
        return f"{value:,.1f} GFLOP/s"
    if unit == "ms":
        return f"{value:,.1f} ms"
    if unit == "GiB":
        return f"{value:.2f} GiB"
    return f"{value:.3f}{unit}"


def render_table(result: Mapping[str, Any], file=None):
    """A rich table of every figure with its target and pass/fail; returns the Table."""
    from rich.console import Console
    from rich.table import Table

    s = result["settings"]
    table = Table(
        title=f"egofusion-bench (preset {s['preset']}, encoder {s['encoder']}, "
        f"{result['host']['torch_threads']} torch threads, {result.get('total_seconds', '?')} s)"
    )
    for col, just in (("figure", "left"), ("value", "right"), ("target", "right"), ("", "center")):
        table.add_column(col, justify=just)
    table.add_column("what", style="dim")
    for key, (op, target, unit, what) in TARGETS.items():
        value = result.get(key)
        ok = result.get("passed", {}).get(key)
        verdict = "-" if ok is None else ("[green]pass[/]" if ok else "[red]FAIL[/]")
        tgt = "-" if op is None else f"{op} {_fmt(target, unit)}"
        table.add_row(key, _fmt(value, unit), tgt, verdict, what)
    for name in ("full", "cpu_preset"):
        split = result.get(f"latency_split_ms_{name}", {})
        if split:
            parts = ", ".join(f"{k} {v:.1f}" for k, v in split.items())
            table.add_row(f"  latency split {name}", "", "", "", parts + " (ms)")
    console = Console(file=file or sys.stdout)
    if not console.is_terminal:  # files and pipes: wide enough for one line per figure
        console = Console(file=file or sys.stdout, width=150)
    console.print(table)
    return table


def main(argv: list[str] | None = None) -> int:
    """Console entry point; returns the exit status (the result goes to ``--json``)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="tiny preset, fewer repetitions (<5 min)")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write the result here")
    p.add_argument(
        "--cache-dir",
        default=os.environ.get("EGOFUSION_CACHE", ".egofusion_cache"),
        help="synthetic world and caches (default: $EGOFUSION_CACHE or .egofusion_cache)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch.set_num_threads for the whole run, GEMM peak included (default: torch's)",
    )
    p.add_argument("--progress", action="store_true", help="progress bars while preprocessing")
    args = p.parse_args(argv)
    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)
        # The RSS subprocess inherits the setting through OMP_NUM_THREADS.
        os.environ["OMP_NUM_THREADS"] = str(args.threads)
    make = BenchSettings.quick if args.quick else BenchSettings.full
    settings = make(cache_dir=args.cache_dir, progress=args.progress)

    def log(msg: str) -> None:
        print(f"[egofusion-bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)

    result = run(settings, log)
    if args.json:
        write_json(args.json, result)
        log(f"wrote {args.json}")
    render_table(result)
    return 0


if __name__ == "__main__":
    main()
