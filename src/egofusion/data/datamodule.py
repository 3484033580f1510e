"""Lightning data module: dataset root -> caches -> train/val/test datasets and loaders.

The last data stage before the models. ``prepare_data`` generates the synthetic world (on first
use, under ``cache_dir``) or checks the KITTI root, then builds or reuses the per-sequence caches
(:mod:`egofusion.data.cache`). ``setup`` memory-maps the caches, splits each training sequence's
frames into train/val at random (seeded, :func:`split_frames`), computes the normalisation
statistics from the training frames only and builds the datasets (:mod:`egofusion.data.datasets`).

Split (dissertation §3.2): train sequences 00-08 without 03 (no LiDAR), test 09 and 10. Each
training sequence's pairs are split ~85/15 at random; with ``window > 1`` the split is by
contiguous chunks of ``window`` pairs, so training and validation windows never share frames.
Test samples keep frame order, sequence by sequence (for trajectory integration); with
``window > 1`` test windows are non-overlapping plus one last window ending at the sequence end.
"""

from __future__ import annotations

import random
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import lightning as L
import numpy as np
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from egofusion.data.cache import CacheEntry, PrepConfig, build_caches
from egofusion.data.datasets import (
    MODALITIES,
    FrameDataset,
    NormStats,
    SequenceWindowDataset,
    compute_norm_stats,
)

__all__ = ["EgoMotionDataModule", "split_frames"]

DEFAULT_TRAIN = ["00", "01", "02", "04", "05", "06", "07", "08"]
DEFAULT_TEST = ["09", "10"]


def split_frames(
    n_frames: int, val_fraction: float, seed: int, chunk: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Random train/val split of samples ``0..n_frames-1``; returns sorted ``(train, val)``.

    ``chunk > 1`` splits contiguous blocks of ``chunk`` samples instead of single ones (for
    windows). About ``round(val_fraction * blocks)`` blocks go to validation, at least one when
    ``val_fraction > 0`` and there are two or more blocks; a trailing block shorter than
    ``chunk`` stays in training. Deterministic in ``seed``.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction={val_fraction}: expected 0 <= val_fraction < 1")
    if chunk < 1:
        raise ValueError(f"chunk={chunk}: expected >= 1")
    n_blocks = -(-n_frames // chunk) if n_frames > 0 else 0
    n_val = int(round(val_fraction * n_blocks))
    if val_fraction > 0 and n_val == 0 and n_blocks >= 2:
        n_val = 1
    n_val = min(n_val, max(n_blocks - 1, 0))
    # A trailing partial block (fewer than `chunk` samples) holds no whole window, so it is
    # never drawn for validation while full blocks exist: otherwise a short sequence whose
    # only val block is that one gets no validation window at all.
    n_full = n_frames // chunk
    candidates = n_full if 0 < n_full < n_blocks else n_blocks
    rng = np.random.default_rng(seed)
    val_blocks = np.zeros(n_blocks, dtype=bool)
    val_blocks[rng.permutation(candidates)[:n_val]] = True
    is_val = np.repeat(val_blocks, chunk)[:n_frames]
    idx = np.arange(n_frames)
    return idx[~is_val], idx[is_val]


def _sequence_id(seq: str | int) -> str:
    """KITTI's two-digit id: the command line turns ``[9,10]`` into ints, ``"09"`` stays."""
    text = str(seq)
    return f"{int(text):02d}" if text.isdigit() else text


def _seq_seed(seed: int, seq: str) -> int:
    # Per-sequence seed that does not depend on which other sequences are present.
    return zlib.crc32(f"{seed}:{seq}".encode())


def _worker_init(worker_id: int) -> None:
    # torch seeds each worker from the loader's generator; pass that on to numpy and random.
    s = torch.initial_seed() % 2**32
    np.random.seed(s)
    random.seed(s)


class EgoMotionDataModule(L.LightningDataModule):
    """Train/val/test loaders of egomotion samples from a synthetic world or KITTI.

    Args:
        source: ``"synthetic"`` (generated under ``cache_dir`` on first use) or ``"kitti"``.
        root: KITTI root (``<root>/sequences``, ``<root>/poses``); required for ``"kitti"``.
        preset, synth_seed: synthetic world preset (``tiny``/``default``/``full``) and seed.
        cache_dir: caches (and the synthetic world) go here.
        train_sequences, test_sequences: requested ids; absent ones are skipped with one warning.
        val_fraction: share of each training sequence's samples held out for validation.
        modalities: subset of ``("rgb", "flow", "depth")``.
        batch_size, num_workers, pin_memory, persistent_workers: DataLoader settings.
        flow_method, flow_preset: optical flow of the cache (``dis``/``farneback``/``raft_*``).
        color_jitter: ColorJitter strengths for training RGB.
        window: samples per item (>1: :class:`SequenceWindowDataset`, tensors ``(T, ...)``).
        pair_rgb: add ``"rgb_next"`` (frame t+1) to samples (DeepVO).
        missing_modality: a sequence lacking depth is ``"skip"``-ped (warning) or an ``"error"``.
        seed: split, shuffling and worker seeds.
        max_frames_per_sequence: cap frames per sequence (quick runs; caches are built capped).
        prep_workers: processes for building caches (0/1: in this process).
        depth_invalid: ``"affine"`` or ``"zero"`` (see :mod:`egofusion.data.datasets`).
        progress: show rich progress bars while preprocessing.
    """

    def __init__(
        self,
        source: Literal["synthetic", "kitti"] = "synthetic",
        root: str | None = None,
        preset: str | None = "default",
        synth_seed: int = 0,
        cache_dir: str = ".egofusion_cache",
        train_sequences: Sequence[str] = tuple(DEFAULT_TRAIN),
        test_sequences: Sequence[str] = tuple(DEFAULT_TEST),
        val_fraction: float = 0.15,
        modalities: Sequence[str] = MODALITIES,
        batch_size: int = 12,
        num_workers: int = 2,
        pin_memory: bool = False,
        persistent_workers: bool = False,
        flow_method: str = "dis",
        flow_preset: str = "medium",
        color_jitter: dict[str, float] | None = None,
        window: int = 1,
        pair_rgb: bool = False,
        missing_modality: Literal["skip", "error"] = "skip",
        seed: int = 0,
        max_frames_per_sequence: int | None = None,
        prep_workers: int = 0,
        depth_invalid: Literal["affine", "zero"] = "affine",
        progress: bool = True,
        test_degradation: Any | None = None,
    ) -> None:
        super().__init__()
        if source not in ("synthetic", "kitti"):
            raise ValueError(f"source={source!r}: expected 'synthetic' or 'kitti'")
        if missing_modality not in ("skip", "error"):
            raise ValueError(f"missing_modality={missing_modality!r}: expected 'skip' or 'error'")
        bad = [m for m in modalities if m not in MODALITIES]
        if bad or not modalities:
            raise ValueError(f"modalities={list(modalities)}: expected a subset of {MODALITIES}")
        if window < 1 or batch_size < 1:
            raise ValueError(f"window={window}, batch_size={batch_size}: both must be >= 1")
        if source == "kitti" and not root:
            raise ValueError(
                "source='kitti' needs data.root: the folder holding sequences/NN/... and "
                "poses/NN.txt (KITTI odometry), or use source='synthetic'"
            )
        self.source = source
        self.root = root
        self.preset = preset
        self.synth_seed = synth_seed
        self.cache_dir = cache_dir
        self.train_sequences_requested = [_sequence_id(s) for s in train_sequences]
        self.test_sequences_requested = [_sequence_id(s) for s in test_sequences]
        self.val_fraction = val_fraction
        self.modalities = list(modalities)
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.pin_memory = pin_memory
        self.persistent_workers = persistent_workers
        self.flow_method = flow_method
        self.flow_preset = flow_preset
        self.color_jitter = dict(
            color_jitter
            if color_jitter is not None
            else {"brightness": 0.2, "contrast": 0.2, "saturation": 0.2}
        )
        self.window = window
        self.pair_rgb = pair_rgb
        self.missing_modality = missing_modality
        self.seed = seed
        self.max_frames_per_sequence = max_frames_per_sequence
        self.prep_workers = prep_workers
        self.depth_invalid = depth_invalid
        self.progress = progress
        self.test_degradation = test_degradation

        self._dataset_root: Path | None = None
        self.entries: dict[str, CacheEntry] = {}
        self.train_sequences: list[str] = []
        self.test_sequences: list[str] = []
        self.splits: dict[str, list[tuple[str, int]]] = {}
        self.stats: NormStats | None = None
        self.train_dataset: Dataset | None = None
        self.val_dataset: Dataset | None = None
        self.test_dataset: Dataset | None = None
        self._test_per_seq: dict[str, Dataset] = {}

    # ------------------------------------------------------------------ preparation

    @property
    def prep_config(self) -> PrepConfig:
        return PrepConfig(
            flow="flow" in self.modalities,
            flow_method=self.flow_method,
            flow_preset=self.flow_preset,
            depth="depth" in self.modalities,
            max_frames=self.max_frames_per_sequence,
        )

    @property
    def dataset_root(self) -> Path:
        """The KITTI-layout root: ``root``, or the synthetic world (generated on first access)."""
        if self._dataset_root is None:
            self._dataset_root = self._resolve_root()
        return self._dataset_root

    def _resolve_root(self) -> Path:
        if self.source == "synthetic":
            from egofusion.data.synth import ensure_world

            return Path(
                ensure_world(self.cache_dir, self.preset, self.synth_seed, progress=self.progress)
            )
        root = Path(self.root)  # type: ignore[arg-type]
        if not (root / "sequences").is_dir() or not (root / "poses").is_dir():
            raise FileNotFoundError(
                f"data.root={root}: expected the KITTI odometry layout "
                "<root>/sequences/NN/{image_2,velodyne,calib.txt,times.txt} and "
                "<root>/poses/NN.txt (data_odometry_color, _velodyne, _calib, _poses unpacked "
                "into one folder); "
                + ("folder not found" if not root.exists() else "sequences/ or poses/ missing")
            )
        return root

    def _present(self, root: Path) -> tuple[list[str], list[str]]:
        from egofusion.data.kitti import list_sequences

        present = set(list_sequences(root))
        train = [s for s in self.train_sequences_requested if s in present]
        test = [s for s in self.test_sequences_requested if s in present]
        missing = [
            s
            for s in dict.fromkeys(self.train_sequences_requested + self.test_sequences_requested)
            if s not in present
        ]
        if missing:
            warnings.warn(
                f"sequences {', '.join(missing)} requested but not in {root} "
                f"(found {', '.join(sorted(present)) or 'none'}); skipping them",
                UserWarning,
                stacklevel=3,
            )
        return train, test

    def _build(self) -> dict[str, CacheEntry]:
        root = self.dataset_root
        train, test = self._present(root)
        self._check_nonempty(train, test, root, "present")
        jobs = [(list(dict.fromkeys(train + test)), self.prep_config)]
        if self.test_degradation is not None:
            # Robustness pass: test sequences are re-preprocessed from degraded raw data (flow
            # recomputed from the degraded images); training statistics stay the clean ones.
            overlap = sorted(set(train) & set(test))
            if overlap:
                raise ValueError(
                    f"test_degradation needs disjoint train and test sequences; both hold {overlap}"
                )
            degraded = replace(self.prep_config, degradation=self.test_degradation)
            jobs = [(train, self.prep_config), (test, degraded)]
        entries: dict[str, CacheEntry] = {}
        for seq_ids, config in jobs:
            entries |= build_caches(
                root,
                seq_ids,
                self.cache_dir,
                config,
                missing_modality=self.missing_modality,
                num_workers=self.prep_workers,
                progress=self.progress,
            )
        train = [s for s in train if s in entries]
        test = [s for s in test if s in entries]
        self._check_nonempty(train, test, root, "usable with modalities " + str(self.modalities))
        self.train_sequences, self.test_sequences = train, test
        return entries

    @staticmethod
    def _check_nonempty(train: list[str], test: list[str], root: Path, what: str) -> None:
        for name, seqs in (("train_sequences", train), ("test_sequences", test)):
            if not seqs:
                raise ValueError(
                    f"no sequence of {name} is {what} under {root}; set data.{name} to ids "
                    "that exist there"
                )

    def prepare_data(self) -> None:
        """Generate the synthetic world if needed and build/refresh the caches (rank 0 only)."""
        self.entries = self._build()

    # ------------------------------------------------------------------ setup

    def setup(self, stage: str | None = None) -> None:
        """Load the caches (building any that are missing), split, compute stats, build datasets."""
        if self.train_dataset is not None:
            return
        # On other ranks prepare_data did not run here; complete caches are only re-opened.
        if not self.entries:
            self.entries = self._build()
        chunk = self.window if self.window > 1 else 1
        train_idx: list[tuple[str, int]] = []
        val_idx: list[tuple[str, int]] = []
        for s in self.train_sequences:
            tr, va = split_frames(
                self.entries[s].n_pairs, self.val_fraction, _seq_seed(self.seed, s), chunk
            )
            train_idx += [(s, int(t)) for t in tr]
            val_idx += [(s, int(t)) for t in va]
        test_idx = {
            s: [(s, t) for t in range(self.entries[s].n_pairs)] for s in self.test_sequences
        }
        self.splits = {
            "train": train_idx,
            "val": val_idx,
            "test": [ix for s in self.test_sequences for ix in test_idx[s]],
        }
        self.stats = compute_norm_stats(self.entries, train_idx)

        def frames(indices, augment):
            return FrameDataset(
                self.entries,
                indices,
                modalities=self.modalities,
                norm_stats=self.stats,
                augment=augment,
                color_jitter=self.color_jitter,
                pair_rgb=self.pair_rgb,
                depth_invalid=self.depth_invalid,
            )

        def wrap(ds, train_like):
            if self.window == 1:
                return ds
            if train_like:
                return SequenceWindowDataset(ds, self.window, stride=1)
            return SequenceWindowDataset(ds, self.window, stride=self.window, cover_end=True)

        self.train_dataset = wrap(frames(train_idx, True), True)
        self.val_dataset = wrap(frames(val_idx, False), True)
        self._test_per_seq = {
            s: wrap(frames(test_idx[s], False), False) for s in self.test_sequences
        }
        self.test_dataset = ConcatDataset(list(self._test_per_seq.values()))

    # ------------------------------------------------------------------ loaders

    def _loader(self, ds: Dataset, shuffle: bool, drop_last: bool = False) -> DataLoader:
        gen = torch.Generator().manual_seed(self.seed)
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            shuffle=shuffle,
            drop_last=drop_last,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers and self.num_workers > 0,
            worker_init_fn=_worker_init if self.num_workers > 0 else None,
            generator=gen,
        )

    def _require(self, ds: Dataset | None) -> Dataset:
        if ds is None:
            raise RuntimeError("call setup() (or prepare_data() then setup()) first")
        return ds

    def train_dataloader(self) -> DataLoader:
        ds = self._require(self.train_dataset)
        return self._loader(ds, shuffle=True, drop_last=len(ds) > self.batch_size)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self._require(self.val_dataset), shuffle=False)

    def test_dataloader(self) -> DataLoader:
        """All test sequences, one after another, each in frame order (never shuffled)."""
        return self._loader(self._require(self.test_dataset), shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self.test_dataloader()

    def sequence_dataloader(self, seq: str) -> DataLoader:
        """Frame-ordered loader of one test sequence (as in ``test_dataloader``)."""
        self._require(self.test_dataset)
        if seq not in self._test_per_seq:
            raise KeyError(f"sequence {seq} is not a test sequence here: {self.test_sequences}")
        return self._loader(self._test_per_seq[seq], shuffle=False)

    # ------------------------------------------------------------------ facts

    def test_poses(self, seq: str) -> np.ndarray:
        """Ground truth ``(N, 4, 4)`` T_w_cam0 of a (present) sequence, as cached."""
        if seq not in self.entries:
            raise KeyError(f"sequence {seq} not loaded; loaded: {sorted(self.entries)}")
        return np.array(self.entries[seq].poses)

    def _train_targets(self) -> np.ndarray:
        """``(N, 3)`` targets (dx, dz, dyaw) of the training samples."""
        idx = self.splits.get("train")
        if not idx:
            raise RuntimeError("call setup() first")
        by_seq: dict[str, list[int]] = {}
        for s, t in idx:
            by_seq.setdefault(s, []).append(t)
        rows = [np.asarray(self.entries[s].targets)[ts] for s, ts in by_seq.items()]
        return np.concatenate(rows)

    @property
    def train_target_mean(self) -> np.ndarray:
        """``(3,)`` mean (dx, dz, dyaw) over the training samples (mean-motion baseline)."""
        return self._train_targets().mean(0)

    @property
    def train_target_std(self) -> np.ndarray:
        """``(3,)`` standard deviation of (dx, dz, dyaw) over the training samples."""
        return self._train_targets().std(0)

    @property
    def norm_stats(self) -> dict[str, Any]:
        if self.stats is None:
            raise RuntimeError("call setup() first")
        return self.stats.as_dict()

    @property
    def image_size(self) -> tuple[int, int]:
        """Cropped input ``(W, H)`` (tensors are ``(C, H, W)``)."""
        if not self.entries:
            raise RuntimeError("call prepare_data() or setup() first")
        return next(iter(self.entries.values())).image_size

    def describe(self) -> str:
        """One-paragraph summary: source, sequences, samples per split, input size."""
        if not self.splits:
            return f"EgoMotionDataModule(source={self.source}, not set up)"
        w, h = self.image_size
        where = f"{self.source}:{self.preset}" if self.source == "synthetic" else str(self.root)
        per = {
            k: ", ".join(
                f"{s}:{sum(1 for ss, _ in v if ss == s)}" for s in dict.fromkeys(x for x, _ in v)
            )
            for k, v in self.splits.items()
        }
        lines = [
            f"EgoMotionDataModule {where} modalities={self.modalities} input {w}x{h} "
            f"window={self.window} batch={self.batch_size}",
            f"  train {len(self.splits['train'])} samples ({per['train']})",
            f"  val   {len(self.splits['val'])} samples ({per['val']})",
            f"  test  {len(self.splits['test'])} samples ({per['test']})",
        ]
        if self.window > 1:
            lines.append(
                f"  windows: train {len(self.train_dataset)}, val {len(self.val_dataset)}, "
                f"test {len(self.test_dataset)}"
            )
        return "\n".join(lines)
