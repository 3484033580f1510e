"""Torch datasets over the preprocessing cache: one frame pair per sample, or windows of them.

Sits between :mod:`egofusion.data.cache` (memory-mapped arrays) and the Lightning data module.
A sample is the dict fixed in docs/CONTRACTS.md::

    {"rgb": (3, h, w) float32, "flow": (2, h, w) float32, "depth": (1, h, w) float32,
     "target": (3,) float32 (dx, dz, dyaw), "sequence": str, "frame": int}
    (+ "rgb_next": (3, h, w) float32 when pair_rgb)

with only the requested modalities present. Sample ``t`` of a sequence is the pair t -> t+1:
RGB and depth of frame t, flow t -> t+1, the target from t to t+1. A sequence cached without
ground truth (KITTI 11-21 ship no ``poses/NN.txt``) gives ``target`` = NaN ``(3,)``: it can be
predicted, never trained or scored on.

Normalisation (dissertation §3.2), all statistics from the training split only
(:func:`compute_norm_stats` on the training indices):

- RGB: ``/255``, then (training only) ColorJitter(brightness, contrast, saturation) on the
  ``[0, 1]`` tensor, then ImageNet mean/std.
- Flow: min-max per axis (training min/max), then standardised with the mean/std of the
  min-maxed training values. Both steps use dataset-wide constants, so the composition is one
  affine map per axis, ``a * u + b``; it equals plain standardisation and is computed so.
- Depth: min-max over valid (non-zero) training pixels, then standardised with the mean/std of
  the min-maxed valid pixels. ``depth_invalid="affine"`` (default) applies that same affine map
  to every pixel, so "no return" (0 m) lands at ``norm_stats.depth_invalid_value``, below every
  valid return (all valid depths are >= min_depth > 0): distinguishable and order-preserving.
  Setting no-return pixels to 0 after standardising (``depth_invalid="zero"``) is available,
  but puts them at the mean valid depth, where they cannot be told from real returns.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from egofusion.constants import MODALITIES
from egofusion.data.cache import CacheEntry

__all__ = [
    "MODALITIES",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "NormStats",
    "compute_norm_stats",
    "FrameDataset",
    "SequenceWindowDataset",
    "raw_frames",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DEFAULT_JITTER = {"brightness": 0.2, "contrast": 0.2, "saturation": 0.2}

Index = tuple[str, int]


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class NormStats:
    """Training-split normalisation constants (plain floats, JSON-friendly via ``as_dict``).

    Flow per axis (u, v): ``flow_min``, ``flow_max`` (pixels), ``flow_mean_mm``, ``flow_std_mm``
    (of the min-maxed values). Depth over valid pixels: ``depth_min``, ``depth_max`` (m),
    ``depth_mean_mm``, ``depth_std_mm``, ``depth_valid_fraction``.
    """

    flow_min: tuple[float, float] = (0.0, 0.0)
    flow_max: tuple[float, float] = (1.0, 1.0)
    flow_mean_mm: tuple[float, float] = (0.0, 0.0)
    flow_std_mm: tuple[float, float] = (1.0, 1.0)
    depth_min: float = 0.0
    depth_max: float = 1.0
    depth_mean_mm: float = 0.0
    depth_std_mm: float = 1.0
    depth_valid_fraction: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["depth_invalid_value"] = self.depth_invalid_value
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> NormStats:
        """Inverse of :meth:`as_dict` (as stored in a checkpoint); derived keys are ignored.

        Raises ValueError naming the missing or unknown keys, so a checkpoint written by
        another version fails here instead of normalising with defaults.
        """
        names = {f.name for f in fields(cls)}
        given = set(d) - {"depth_invalid_value"}
        if given != names:
            raise ValueError(
                f"normalisation statistics: missing keys {sorted(names - given)}, unknown keys "
                f"{sorted(given - names)} (expected NormStats.as_dict() of egofusion)"
            )
        kw = {
            k: tuple(float(x) for x in d[k]) if isinstance(d[k], (list, tuple)) else float(d[k])
            for k in names
        }
        return cls(**kw)

    @property
    def flow_affine(self) -> tuple[np.ndarray, np.ndarray]:
        """``(a, b)`` each ``(2,)`` float32: normalised = a * flow + b (min-max then z-score)."""
        lo, hi = np.asarray(self.flow_min), np.asarray(self.flow_max)
        rng = np.where(hi > lo, hi - lo, 1.0)
        mean, std = np.asarray(self.flow_mean_mm), np.asarray(self.flow_std_mm)
        std = np.where(std > 0, std, 1.0)
        a = 1.0 / (rng * std)
        b = -(lo / rng + mean) / std
        return a.astype(np.float32), b.astype(np.float32)

    @property
    def depth_affine(self) -> tuple[float, float]:
        """``(a, b)``: normalised = a * depth_m + b for valid pixels."""
        rng = self.depth_max - self.depth_min if self.depth_max > self.depth_min else 1.0
        std = self.depth_std_mm if self.depth_std_mm > 0 else 1.0
        return 1.0 / (rng * std), -(self.depth_min / rng + self.depth_mean_mm) / std

    @property
    def depth_invalid_value(self) -> float:
        """Where no-return pixels land under ``depth_invalid="affine"`` (the affine map of 0 m)."""
        return float(self.depth_affine[1])


def _mean_std(count: float, s: float, ss: float) -> tuple[float, float]:
    if count <= 0:
        return 0.0, 1.0
    mean = s / count
    var = max(ss / count - mean * mean, 0.0)
    return mean, math.sqrt(var)


def compute_norm_stats(entries: Mapping[str, CacheEntry], indices: Sequence[Index]) -> NormStats:
    """Combine per-frame cache statistics over ``indices`` (pass the training split only).

    Sample ``(seq, t)`` contributes flow pair t and depth frame t. Reads only the small
    ``*_stats.npy`` arrays, never the images.
    """
    by_seq: dict[str, list[int]] = {}
    for s, t in indices:
        by_seq.setdefault(s, []).append(int(t))
    flow_rows, depth_rows = [], []
    for s, ts in by_seq.items():
        e = entries[s]
        idx = np.asarray(sorted(ts))
        if e.flow_stats is not None:
            flow_rows.append(np.asarray(e.flow_stats[idx]))  # (k, 2, 5)
        if e.depth_stats is not None:
            depth_rows.append(np.asarray(e.depth_stats[idx]))  # (k, 5)
    kw: dict[str, Any] = {}
    if flow_rows:
        f = np.concatenate(flow_rows)  # (K, 2, 5): count, sum, sumsq, min, max
        lo, hi = f[:, :, 3].min(0), f[:, :, 4].max(0)
        mm_mean, mm_std = [], []
        for a in range(2):
            mean, std = _mean_std(f[:, a, 0].sum(), f[:, a, 1].sum(), f[:, a, 2].sum())
            rng = hi[a] - lo[a] if hi[a] > lo[a] else 1.0
            mm_mean.append((mean - lo[a]) / rng)
            mm_std.append(std / rng)
        kw.update(
            flow_min=tuple(float(v) for v in lo),
            flow_max=tuple(float(v) for v in hi),
            flow_mean_mm=tuple(float(v) for v in mm_mean),
            flow_std_mm=tuple(float(v) for v in mm_std),
        )
    if depth_rows:
        d = np.concatenate(depth_rows)  # (K, 5)
        count = d[:, 0].sum()
        if count > 0:
            lo, hi = float(d[:, 3].min()), float(d[:, 4].max())
            mean, std = _mean_std(count, d[:, 1].sum(), d[:, 2].sum())
            rng = hi - lo if hi > lo else 1.0
            e0 = next(iter(entries.values()))
            w, h = e0.image_size
            kw.update(
                depth_min=lo,
                depth_max=hi,
                depth_mean_mm=(mean - lo) / rng,
                depth_std_mm=std / rng,
                depth_valid_fraction=float(count / (len(d) * w * h)),
            )
    return NormStats(**kw)


# --------------------------------------------------------------------------- photometric


def _jitter_fn(params: Mapping[str, float]) -> Callable[[torch.Tensor], torch.Tensor]:
    """Draw one ColorJitter parameter set (torch RNG) and return a function applying it.

    Uses torchvision's ``ColorJitter.get_params`` so the ranges and the random order of the
    three adjustments are torchvision's; applying one draw to RGB, RGB_next and every frame of a
    window keeps them photometrically consistent (what the motion cue needs).
    """
    import torchvision.transforms.functional as TF
    from torchvision.transforms import ColorJitter

    cj = ColorJitter(
        brightness=params.get("brightness", 0.0),
        contrast=params.get("contrast", 0.0),
        saturation=params.get("saturation", 0.0),
    )
    order, b, c, s, _ = ColorJitter.get_params(cj.brightness, cj.contrast, cj.saturation, None)

    def apply(x: torch.Tensor) -> torch.Tensor:  # (..., 3, H, W) float in [0, 1]
        for fn_id in order.tolist():
            if fn_id == 0 and b is not None:
                x = TF.adjust_brightness(x, b)
            elif fn_id == 1 and c is not None:
                x = TF.adjust_contrast(x, c)
            elif fn_id == 2 and s is not None:
                x = TF.adjust_saturation(x, s)
        return x

    return apply


# --------------------------------------------------------------------------- datasets


class FrameDataset(Dataset):
    """One sample per index ``(sequence, t)``: the pair t -> t+1 of a cached sequence.

    Args:
        entries: sequence id -> :class:`~egofusion.data.cache.CacheEntry`.
        indices: samples as ``(sequence, t)`` with ``0 <= t < N-1``; order is kept.
        modalities: subset of ``("rgb", "flow", "depth")``; a sequence whose cache lacks a
            requested modality raises here (never silent zeros).
        norm_stats: training-split :class:`NormStats` (required for flow or depth).
        augment: apply ColorJitter to RGB (training split only).
        color_jitter: ``dict(brightness, contrast, saturation)``; default 0.2 each.
        pair_rgb: also return ``"rgb_next"`` (frame t+1), jittered like ``"rgb"``.
        depth_invalid: ``"affine"`` or ``"zero"``, see the module docstring.
    """

    def __init__(
        self,
        entries: Mapping[str, CacheEntry],
        indices: Sequence[Index],
        modalities: Sequence[str] = MODALITIES,
        norm_stats: NormStats | None = None,
        augment: bool = False,
        color_jitter: Mapping[str, float] | None = None,
        pair_rgb: bool = False,
        depth_invalid: Literal["affine", "zero"] = "affine",
    ) -> None:
        unknown = [m for m in modalities if m not in MODALITIES]
        if unknown or not modalities:
            raise ValueError(f"modalities={list(modalities)}: expected a subset of {MODALITIES}")
        if depth_invalid not in ("affine", "zero"):
            raise ValueError(f"depth_invalid={depth_invalid!r}: expected 'affine' or 'zero'")
        if norm_stats is None and ("flow" in modalities or "depth" in modalities):
            raise ValueError(
                "norm_stats is required for flow/depth: pass compute_norm_stats(entries, "
                "train_indices) (training split only)"
            )
        self.entries = dict(entries)
        self.indices: list[Index] = [(str(s), int(t)) for s, t in indices]
        self.modalities = tuple(modalities)
        self.norm_stats = norm_stats if norm_stats is not None else NormStats()
        self.augment = augment
        self.color_jitter = dict(DEFAULT_JITTER if color_jitter is None else color_jitter)
        self.pair_rgb = pair_rgb
        self.depth_invalid = depth_invalid
        for s in sorted({s for s, _ in self.indices}):
            if s not in self.entries:
                raise KeyError(f"sequence {s} in indices but not in entries {sorted(self.entries)}")
            e = self.entries[s]
            for m, has in (("flow", e.has_flow), ("depth", e.has_depth)):
                if m in self.modalities and not has:
                    raise ValueError(
                        f"sequence {s}: modality {m!r} requested but its cache ({e.path}) has "
                        f"none; drop {m!r} or the sequence"
                    )
            bad = [t for ss, t in self.indices if ss == s and not 0 <= t < e.n_pairs]
            if bad:
                raise IndexError(f"sequence {s}: frames {bad[:5]} outside 0..{e.n_pairs - 1}")
        self._mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
        self._std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
        self._flow_a, self._flow_b = (
            torch.from_numpy(v).view(2, 1, 1) for v in self.norm_stats.flow_affine
        )
        self._depth_a, self._depth_b = self.norm_stats.depth_affine

    def __len__(self) -> int:
        return len(self.indices)

    def make_photometric(self) -> Callable[[torch.Tensor], torch.Tensor] | None:
        """One jitter draw (or None without augmentation), for use across several frames."""
        return _jitter_fn(self.color_jitter) if self.augment else None

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.sample(i, self.make_photometric())

    def sample(
        self, i: int, photometric: Callable[[torch.Tensor], torch.Tensor] | None = None
    ) -> dict[str, Any]:
        """Sample ``i`` with a given photometric transform (None: no jitter)."""
        seq, t = self.indices[i]
        e = self.entries[seq]
        out: dict[str, Any] = {}
        if "rgb" in self.modalities:
            frames = [t, t + 1] if self.pair_rgb else [t]
            rgb = torch.from_numpy(np.array(e.rgb[frames[0] : frames[-1] + 1]))  # (k, 3, h, w)
            x = rgb.float().div_(255.0)
            if photometric is not None:
                x = photometric(x)
            x = (x - self._mean) / self._std
            out["rgb"] = x[0]
            if self.pair_rgb:
                out["rgb_next"] = x[1]
        if "flow" in self.modalities:
            f = torch.from_numpy(np.asarray(e.flow[t], dtype=np.float32))  # (2, h, w)
            out["flow"] = f * self._flow_a + self._flow_b
        if "depth" in self.modalities:
            d = torch.from_numpy(np.asarray(e.depth[t], dtype=np.float32))  # (1, h, w)
            z = d * self._depth_a + self._depth_b
            if self.depth_invalid == "zero":
                z = torch.where(d > 0, z, torch.zeros_like(z))
            out["depth"] = z
        if e.targets is None:  # no ground truth for this sequence
            out["target"] = torch.full((3,), float("nan"))
        else:
            out["target"] = torch.from_numpy(np.asarray(e.targets[t], dtype=np.float32))
        out["sequence"] = seq
        out["frame"] = t
        return out


class SequenceWindowDataset(Dataset):
    """``window`` consecutive samples of one sequence, stacked: each tensor gets a leading T.

    Windows are taken inside runs of consecutive frames present in ``frame_dataset.indices``
    (so a window never crosses a split or a sequence boundary), starting every ``stride``
    frames of a run. ``cover_end=True`` adds a last window ending at each run's end, so every
    frame is covered (the last two windows may overlap). ``"frame"`` is the first frame; one
    ColorJitter draw is shared by the whole window.
    """

    def __init__(
        self,
        frame_dataset: FrameDataset,
        window: int,
        stride: int = 1,
        cover_end: bool = False,
    ) -> None:
        if window < 1 or stride < 1:
            raise ValueError(f"window={window}, stride={stride}: both must be >= 1")
        self.frame_dataset = frame_dataset
        self.window = window
        self.stride = stride
        pos = {ix: k for k, ix in enumerate(frame_dataset.indices)}
        seqs: dict[str, list[int]] = {}
        for s, t in frame_dataset.indices:
            seqs.setdefault(s, []).append(t)
        self.windows: list[list[int]] = []  # positions into frame_dataset
        for s in dict.fromkeys(s for s, _ in frame_dataset.indices):
            ts = sorted(set(seqs[s]))
            runs, start = [], 0
            for k in range(1, len(ts) + 1):
                if k == len(ts) or ts[k] != ts[k - 1] + 1:
                    runs.append((ts[start], ts[k - 1]))
                    start = k
            for a, b in runs:
                last = b - window + 1
                if last < a:
                    continue
                starts = list(range(a, last + 1, stride))
                if cover_end and starts[-1] != last:
                    starts.append(last)
                for t0 in starts:
                    self.windows.append([pos[(s, t)] for t in range(t0, t0 + window)])

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i: int) -> dict[str, Any]:
        photometric = self.frame_dataset.make_photometric()
        samples = [self.frame_dataset.sample(k, photometric) for k in self.windows[i]]
        out: dict[str, Any] = {}
        for key, v in samples[0].items():
            if isinstance(v, torch.Tensor):
                out[key] = torch.stack([s[key] for s in samples])  # (T, ...)
            else:
                out[key] = v
        return out


def raw_frames(dataset: FrameDataset | SequenceWindowDataset) -> set[Index]:
    """Every raw frame ``(sequence, frame)`` that some item of ``dataset`` reads.

    Sample ``t`` reads frames t and t+1 (RGB of t and, for flow and the target, t+1); a window
    reads all frames of its samples. The data module uses it to prove that no frame is shared
    between training and validation.
    """
    if isinstance(dataset, SequenceWindowDataset):
        indices = dataset.frame_dataset.indices
        samples = [indices[k] for w in dataset.windows for k in w]
    else:
        samples = dataset.indices
    return {(s, f) for s, t in samples for f in (t, t + 1)}
