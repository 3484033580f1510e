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

Each modality is read, augmented and normalised as its declaration says
(:mod:`egofusion.modalities`): rows from the cache -> ``to_tensor`` -> (training only) one
augmentation draw -> ``normalizer``. The DataLoader fetches a batch at once
(:meth:`FrameDataset.__getitems__`, in its worker or in the main process): the draws are made
sample by sample (the torch RNG calls of :meth:`FrameDataset.sample`, in its order), each
modality's draws are then applied to the whole batch by its declaration's
``augmentation_batch`` (without one: to each sample while drawing), and the batch is
normalised; ``dataset[i]`` is a batch of one. All statistics come from the training split only
(:func:`compute_norm_stats` on the training indices). For the dissertation's three (§3.2):

- RGB: ``/255``, then (training only) the ``augment=`` arm's photometric draw on the
  ``[0, 1]`` tensor (the dissertation's ColorJitter(brightness, contrast, saturation) by
  default), then ImageNet mean/std (``modalities/rgb.py``).
- Flow: min-max per axis, then standardised: one affine map per axis (``modalities/flow.py``).
- Depth: min-max over valid training pixels, then standardised; ``depth_invalid`` decides where
  no-return pixels land (``modalities/depth.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from egofusion.constants import DEFAULT_MODALITIES, MODALITIES
from egofusion.data.cache import CacheEntry
from egofusion.modalities import available_modalities, get_modality
from egofusion.modalities.depth import DEPTH_INVALID
from egofusion.modalities.rgb import IMAGENET_MEAN, IMAGENET_STD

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

Index = tuple[str, int]


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class NormStats:
    """Training-split normalisation constants (plain floats, JSON-friendly via ``as_dict``).

    Flow per axis (u, v): ``flow_min``, ``flow_max`` (pixels), ``flow_mean_mm``, ``flow_std_mm``
    (of the min-maxed values). Depth over valid pixels: ``depth_min``, ``depth_max`` (m),
    ``depth_mean_mm``, ``depth_std_mm``, ``depth_valid_fraction``. ``extra``: the constants of
    every other modality with statistics, by name (``Modality.fit_stats``); absent from
    ``as_dict`` when empty, so a checkpoint of rgb, flow and depth holds what it always held.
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
    extra: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, hash=False)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if not d["extra"]:
            del d["extra"]
        d["depth_invalid_value"] = self.depth_invalid_value
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> NormStats:
        """Inverse of :meth:`as_dict` (as stored in a checkpoint); derived keys are ignored.

        Raises ValueError naming the missing or unknown keys, so a checkpoint written by
        another version fails here instead of normalising with defaults.
        """
        names = {f.name for f in fields(cls)} - {"extra"}
        given = set(d) - {"depth_invalid_value", "extra"}
        if given != names:
            raise ValueError(
                f"normalisation statistics: missing keys {sorted(names - given)}, unknown keys "
                f"{sorted(given - names)} (expected NormStats.as_dict() of egofusion)"
            )
        kw = {
            k: tuple(float(x) for x in d[k]) if isinstance(d[k], (list, tuple)) else float(d[k])
            for k in names
        }
        extra = {str(m): dict(v) for m, v in dict(d.get("extra") or {}).items()}
        return cls(**kw, extra=extra)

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


def compute_norm_stats(entries: Mapping[str, CacheEntry], indices: Sequence[Index]) -> NormStats:
    """Combine per-row cache statistics over ``indices`` (pass the training split only).

    Sample ``(seq, t)`` contributes row t of every modality with statistics (flow pair t, depth
    frame t, ...), each combined by its declaration's ``fit_stats``. Reads only the small
    ``*_stats.npy`` arrays, never the images.
    """
    by_seq: dict[str, list[int]] = {}
    for s, t in indices:
        by_seq.setdefault(s, []).append(int(t))
    rows: dict[str, list[np.ndarray]] = {}
    for s, ts in by_seq.items():
        e = entries[s]
        idx = np.asarray(sorted(ts))
        for name in available_modalities():
            st = e.stats(name)
            if st is not None:
                rows.setdefault(name, []).append(np.asarray(st[idx]))  # (k, *stats_shape)
    kw: dict[str, Any] = {}
    extra: dict[str, dict[str, Any]] = {}
    image_size = next(iter(entries.values())).image_size if entries else (0, 0)
    for name, parts in rows.items():
        m = get_modality(name)
        fitted = m.fit_stats(np.concatenate(parts), image_size)  # type: ignore[misc]
        if m.flat_stats:
            kw.update(fitted)
        else:
            extra[name] = fitted
    return NormStats(**kw, extra=extra)


# --------------------------------------------------------------------------- datasets


class FrameDataset(Dataset):
    """One sample per index ``(sequence, t)``: the pair t -> t+1 of a cached sequence.

    Args:
        entries: sequence id -> :class:`~egofusion.data.cache.CacheEntry`.
        indices: samples as ``(sequence, t)`` with ``0 <= t < N-1``; order is kept.
        modalities: registered modality names (default rgb, flow, depth); a sequence whose
            cache lacks a requested modality raises here (never silent zeros).
        norm_stats: training-split :class:`NormStats` (required for a modality with statistics,
            such as flow or depth).
        augment: apply the modalities' augmentations (training split only).
        color_jitter: deprecated shorthand for ``augmentation_params["rgb"]`` (RGB's
            ColorJitter strengths); wins over it where given.
        augmentation_params: modality name -> parameters of its augmentation, or None for no
            augmentation of that modality (the data module passes the ``augment=`` arm's,
            :func:`egofusion.modalities.augmentation.modality_params`); a modality it leaves out
            gets its declaration's ``augmentation_params`` (rgb: the dissertation's ColorJitter).
        pair_rgb: also return frame t+1 of an image modality that declares ``next_name``
            (``"rgb_next"``), under the same augmentation draw.
        depth_invalid: ``"affine"`` or ``"zero"``, see ``modalities/depth.py``.
    """

    def __init__(
        self,
        entries: Mapping[str, CacheEntry],
        indices: Sequence[Index],
        modalities: Sequence[str] = DEFAULT_MODALITIES,
        norm_stats: NormStats | None = None,
        augment: bool = False,
        color_jitter: Mapping[str, float] | None = None,
        pair_rgb: bool = False,
        depth_invalid: Literal["affine", "zero"] = "affine",
        augmentation_params: Mapping[str, Mapping[str, float]] | None = None,
    ) -> None:
        unknown = [m for m in modalities if m not in MODALITIES]
        if unknown or not modalities:
            raise ValueError(
                f"modalities={list(modalities)}: expected a subset of {list(MODALITIES)}"
            )
        if depth_invalid not in DEPTH_INVALID:
            raise ValueError(f"depth_invalid={depth_invalid!r}: expected 'affine' or 'zero'")
        self.modalities = tuple(modalities)
        declared = {m: get_modality(m) for m in self.modalities}
        with_stats = [m for m, d in declared.items() if d.stats_name is not None]
        if norm_stats is None and with_stats:
            raise ValueError(
                f"norm_stats is required for {'/'.join(with_stats)}: pass "
                "compute_norm_stats(entries, train_indices) (training split only)"
            )
        self.entries = dict(entries)
        self.indices: list[Index] = [(str(s), int(t)) for s, t in indices]
        self.norm_stats = norm_stats if norm_stats is not None else NormStats()
        self.augment = augment
        params: dict[str, dict[str, Any] | None] = {
            name: dict(get_modality(name).augmentation_params) for name in available_modalities()
        }
        params.update(
            {k: None if v is None else dict(v) for k, v in dict(augmentation_params or {}).items()}
        )
        if color_jitter is not None:
            params["rgb"] = dict(color_jitter)
        self.augmentation_params = params
        self.color_jitter = params.get("rgb")
        self.pair_rgb = pair_rgb
        self.depth_invalid = depth_invalid
        for s in sorted({s for s, _ in self.indices}):
            if s not in self.entries:
                raise KeyError(f"sequence {s} in indices but not in entries {sorted(self.entries)}")
            e = self.entries[s]
            for m in self.modalities:
                if not e.has(m):
                    raise ValueError(
                        f"sequence {s}: modality {m!r} requested but its cache ({e.path}) has "
                        f"none; drop {m!r} or the sequence"
                    )
            bad = [t for ss, t in self.indices if ss == s and not 0 <= t < e.n_pairs]
            if bad:
                raise IndexError(f"sequence {s}: frames {bad[:5]} outside 0..{e.n_pairs - 1}")
        self._normalize = {
            m: d.normalizer(self.norm_stats, depth_invalid=depth_invalid)  # type: ignore[misc]
            for m, d in declared.items()
        }
        self._next = {m: d.next_name for m, d in declared.items() if pair_rgb and d.next_name}
        self._batched = {
            m: d.augmentation_batch for m, d in declared.items() if d.augmentation_batch
        }

    def __len__(self) -> int:
        return len(self.indices)

    def make_photometric(self) -> dict[str, Callable[[torch.Tensor], torch.Tensor]] | None:
        """One augmentation draw per modality (None without augmentation), for use across
        several frames (the pair t, t+1 and every sample of a window).

        Every registered modality with an augmentation draws, served or not, in registry
        order: the torch RNG stream (and so the dropout masks drawn after it) is then the same
        for every modality subset, as it was when RGB's ColorJitter was the only draw. A
        modality whose parameters are None (the ``none`` arm, or ``augment.<name>: null``)
        draws nothing.
        """
        if not self.augment:
            return None
        draws = {}
        for name in available_modalities():
            m = get_modality(name)
            params = self.augmentation_params.get(name, m.augmentation_params)
            if m.augmentation is not None and params is not None:
                draws[name] = m.augmentation(params)
        return draws

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.__getitems__([i])[0]

    def __getitems__(self, indices: Sequence[int]) -> list[dict[str, Any]]:
        """Samples ``indices`` as the DataLoader fetches a batch (in its worker, or in the main
        process with ``num_workers=0``): per sample, in order, one draw per modality
        (:meth:`make_photometric`) and its rows; then each modality's draws applied to the
        whole batch at once (its ``augmentation_batch``) and the batch normalised.

        The draws are those of drawing sample by sample (the same torch RNG calls in the same
        order), and the samples equal :meth:`sample` with them, bitwise but for the steps a
        declaration's ``augmentation_batch`` says match to float32 rounding (rgb's blur).
        """
        draws, rows = [], []
        for i in indices:
            d = self.make_photometric()
            rows.append(self.read_rows(i, d))
            draws.append(d)
        batch = {m: torch.stack([r[m] for r in rows]).unsqueeze(1) for m in self.modalities}
        batch = self.finish_batch(batch, draws)  # (B, 1, k, *row)
        return [
            self._pack(i, {m: x[b, 0] for m, x in batch.items()}) for b, i in enumerate(indices)
        ]

    def _row(self, i: int, m: str) -> torch.Tensor:
        """Sample ``i``'s rows ``(k, *row)`` of modality ``m``, as a tensor, unnormalised."""
        seq, t = self.indices[i]
        stop = t + 2 if m in self._next else t + 1
        return get_modality(m).to_tensor(self.entries[seq].array(m)[t:stop])

    def read_rows(
        self, i: int, photometric: Mapping[str, Callable[[torch.Tensor], torch.Tensor]] | None
    ) -> dict[str, torch.Tensor]:
        """Sample ``i``'s rows ``(k, *row)`` of each modality, as tensors, unnormalised; a
        modality whose declaration has no ``augmentation_batch`` gets its draw here, per sample
        (the others in :meth:`finish_batch`)."""
        out: dict[str, torch.Tensor] = {}
        for m in self.modalities:
            x = self._row(i, m)
            if photometric is not None and m in photometric and m not in self._batched:
                x = photometric[m](x)
            out[m] = x
        return out

    def finish_batch(
        self,
        batch: Mapping[str, torch.Tensor],
        draws: Sequence[Mapping[str, Callable[[torch.Tensor], torch.Tensor]] | None],
    ) -> dict[str, torch.Tensor]:
        """``(B, T, k, *row)`` rows of each modality (from :meth:`read_rows`) with ``draws[b]``
        the draws of sample ``b`` (None: none) -> augmented by the modalities'
        ``augmentation_batch`` and normalised, same shapes."""
        out: dict[str, torch.Tensor] = {}
        for m, x in batch.items():
            apply = self._batched.get(m)
            if apply is not None and draws and all(d is not None and m in d for d in draws):
                x = apply([d[m] for d in draws], x)  # type: ignore[index]
            flat = x.reshape(-1, *x.shape[3:])  # (B * T * k, *row): rows, as normalizers take
            out[m] = self._normalize[m](flat).reshape(x.shape)
        return out

    def sample(
        self,
        i: int,
        photometric: Mapping[str, Callable[[torch.Tensor], torch.Tensor]] | None = None,
    ) -> dict[str, Any]:
        """Sample ``i`` with given augmentation draws (None: none), each applied to this sample
        alone and normalised alone: what a batch of one gives, and the reference
        :meth:`__getitems__` is tested against (``tests/test_augment.py``)."""
        out: dict[str, torch.Tensor] = {}
        for m in self.modalities:
            x = self._row(i, m)
            if photometric is not None and m in photometric:
                x = photometric[m](x)
            out[m] = self._normalize[m](x)
        return self._pack(i, out)

    def _pack(self, i: int, rows: Mapping[str, torch.Tensor]) -> dict[str, Any]:
        """The sample dict of index ``i`` from its normalised ``(k, *row)`` rows."""
        seq, t = self.indices[i]
        e = self.entries[seq]
        out: dict[str, Any] = {}
        for m, x in rows.items():
            out[m] = x[0]
            if m in self._next:
                out[self._next[m]] = x[1]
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
    augmentation draw is shared by the whole window.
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
        return self.__getitems__([i])[0]

    def __getitems__(self, indices: Sequence[int]) -> list[dict[str, Any]]:
        """Windows ``indices`` as the DataLoader fetches a batch: per window, in order, one draw
        (:meth:`FrameDataset.make_photometric`) and the rows of its samples; then the batch's
        ``(B, T, k, *row)`` rows augmented and normalised at once
        (:meth:`FrameDataset.finish_batch`)."""
        fd = self.frame_dataset
        draws, rows = [], []
        for i in indices:
            d = fd.make_photometric()
            rows.append([fd.read_rows(k, d) for k in self.windows[i]])
            draws.append(d)
        batch = {
            m: torch.stack([torch.stack([r[m] for r in window]) for window in rows])
            for m in fd.modalities
        }
        batch = fd.finish_batch(batch, draws)  # (B, T, k, *row)
        out = []
        for b, i in enumerate(indices):
            samples = [
                fd._pack(k, {m: x[b, t] for m, x in batch.items()})
                for t, k in enumerate(self.windows[i])
            ]
            out.append(_stack(samples))
        return out


def _stack(samples: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The samples of a window as one dict: tensors stacked ``(T, ...)``, the rest the first's."""
    out: dict[str, Any] = {}
    for key, v in samples[0].items():
        out[key] = torch.stack([s[key] for s in samples]) if isinstance(v, torch.Tensor) else v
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
