"""Lightning data module: dataset root -> caches -> train/val/test datasets and loaders.

The last data stage before the models. ``prepare_data`` generates the synthetic world (on first
use, under ``cache_dir``) or checks the KITTI root, then builds or reuses the per-sequence caches
(:mod:`egofusion.data.cache`). ``setup`` memory-maps the caches, splits each training sequence's
frames into train/val, computes the normalisation statistics from the training frames only (or
takes them from a checkpoint, :meth:`EgoMotionDataModule.checkpoint_metadata`) and builds the
datasets (:mod:`egofusion.data.datasets`).

Split (dissertation §3.2): train sequences 00-08 without 03 (no LiDAR), test 09 and 10; a
sequence may sit in one of them only. Validation comes from the training sequences:

- ``val_split="blocks"`` (default, :func:`split_blocks`): each training sequence gives a few
  contiguous validation blocks (about ``val_fraction`` of its pairs, placement seeded) and the
  training pair on either side of a block is dropped, so no raw frame is read by both a
  training and a validation sample, windows included (:func:`~egofusion.data.datasets.raw_frames`).
- ``val_split="random"`` (:func:`split_frames`): the dissertation's protocol, ~15 % of the pairs
  drawn at random (contiguous chunks of ``window`` pairs for windows). A validation pair then
  shares its frames with its training neighbours.

Test samples keep frame order, sequence by sequence (for trajectory integration); with
``window > 1`` test windows are non-overlapping plus one last window ending at the sequence end.
Test sequences may lack ground truth (KITTI 11-21): they are predicted, not scored
(:meth:`EgoMotionDataModule.has_ground_truth`).
"""

from __future__ import annotations

import dataclasses
import random
import warnings
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import lightning as L
import numpy as np
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from egofusion.constants import MODALITIES
from egofusion.data.cache import CacheEntry, PrepConfig, build_caches
from egofusion.data.datasets import (
    FrameDataset,
    NormStats,
    SequenceWindowDataset,
    compute_norm_stats,
    raw_frames,
)
from egofusion.data.degradation import Degradation

__all__ = ["EgoMotionDataModule", "split_frames", "split_blocks", "VAL_SPLITS", "INPUT_ARGUMENTS"]

DEFAULT_TRAIN = ["00", "01", "02", "04", "05", "06", "07", "08"]
DEFAULT_TEST = ["09", "10"]
VAL_SPLITS = ("blocks", "random")
#: Constructor arguments that fix the model's inputs; :meth:`checkpoint_metadata` records them.
INPUT_ARGUMENTS = (
    "modalities",
    "window",
    "pair_rgb",
    "flow_method",
    "flow_preset",
    "raft_weights",
    "image_scale",
    "target_size",
    "depth_invalid",
    "norm_stats",
    "train_target_mean",
    "train_target_std",
)


def _check_fraction(val_fraction: float) -> None:
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(
            f"data.val_fraction={val_fraction}: expected 0 <= val_fraction < 1 (the share of "
            "each training sequence held out for validation, 0.15 by default)"
        )


def split_frames(
    n_frames: int, val_fraction: float, seed: int, chunk: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Random train/val split of samples ``0..n_frames-1``; returns sorted ``(train, val)``.

    The dissertation's protocol (``data.val_split=random``). ``chunk > 1`` splits contiguous
    blocks of ``chunk`` samples instead of single ones (for windows). About
    ``round(val_fraction * blocks)`` blocks go to validation, at least one when
    ``val_fraction > 0`` and there are two or more blocks; a trailing block shorter than
    ``chunk`` stays in training. Deterministic in ``seed``. Neighbouring training and
    validation samples share a raw frame (sample t reads frames t and t+1).
    """
    _check_fraction(val_fraction)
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


def split_blocks(
    n_pairs: int, val_fraction: float, seed: int, window: int = 1, n_blocks: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Leak-free split of the pairs ``0..n_pairs-1`` of one sequence; returns sorted ``(train, val)``.

    ``round(val_fraction * n_pairs)`` pairs (at least ``window``, so validation holds a whole
    window) go to validation in up to ``n_blocks`` contiguous blocks of at least
    ``max(window, 2)`` pairs. The sequence is cut into as many equal segments and block k is
    placed at a seeded random offset inside segment k, so the blocks spread over the sequence.

    Pair t reads frames t and t+1, so a block of pairs ``[a, b)`` reads frames ``a..b``; the
    training pairs ``a-1`` and ``b`` would read frames ``a`` and ``b`` too and are dropped
    (they are in neither output). Training windows are cut from runs of consecutive training
    pairs, so they never reach a validation frame either.
    """
    _check_fraction(val_fraction)
    if window < 1 or n_blocks < 1:
        raise ValueError(f"window={window}, n_blocks={n_blocks}: both must be >= 1")
    idx = np.arange(max(n_pairs, 0))
    n_val = int(round(val_fraction * n_pairs))
    if val_fraction == 0 or n_pairs <= 0:
        return idx, idx[:0]
    n_val = min(max(n_val, window), n_pairs)
    k = max(1, min(n_blocks, n_val // max(window, 2)))
    lengths = [n_val // k + (1 if i < n_val % k else 0) for i in range(k)]
    bounds = [round(i * n_pairs / k) for i in range(k + 1)]
    rng = np.random.default_rng(seed)
    is_val = np.zeros(n_pairs, dtype=bool)
    for i, length in enumerate(lengths):
        lo, hi = bounds[i], max(bounds[i], bounds[i + 1] - length)
        a = min(int(rng.integers(lo, hi + 1)), n_pairs - length)
        is_val[a : a + length] = True
    # Guard pairs: training pairs that read a validation frame.
    touches = is_val.copy()
    touches[:-1] |= is_val[1:]  # pair t-1 reads frame t, the first frame of val pair t
    touches[1:] |= is_val[:-1]  # pair t+1 reads frame t+1, the last frame of val pair t
    return idx[~touches], idx[is_val]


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


def _as_degradation(value: Any) -> Degradation | None:
    """A :class:`~egofusion.data.degradation.Degradation`, also from the mapping Hydra makes."""
    if value is None:
        return None
    if isinstance(value, Degradation):
        return value
    if isinstance(value, Mapping):  # Hydra turns a dataclass passed to instantiate into a dict
        return Degradation(**dict(value))
    raise TypeError(
        f"test_degradation={value!r}: expected an egofusion.data.degradation.Degradation"
    )


def _check_kitti_root(root: str | None) -> None:
    """Fail early, in one line, on a KITTI root that cannot hold sequences."""
    if not root:
        raise ValueError(
            "data.root is not set: data=kitti needs the folder holding sequences/NN/... and "
            "poses/NN.txt (KITTI odometry), e.g. data.root=/data/kitti/odometry; or use "
            "data=synthetic"
        )
    path = Path(root).expanduser()
    layout = (
        "expected the KITTI odometry layout <root>/sequences/NN/{image_2,velodyne,calib.txt,"
        "times.txt} and <root>/poses/NN.txt (data_odometry_color, _velodyne, _calib, _poses "
        "unpacked into one folder)"
    )
    if not path.exists():
        raise FileNotFoundError(f"data.root={root}: folder not found; {layout}")
    if not path.is_dir():
        raise FileNotFoundError(f"data.root={root}: not a folder; {layout}")
    seq_root = path / "sequences"
    if not seq_root.is_dir():
        looks_like_sequences = path.name == "sequences" or any(
            p.is_dir() and p.name.isdigit() and (p / "image_2").is_dir() for p in path.iterdir()
        )
        if looks_like_sequences:
            raise FileNotFoundError(
                f"data.root={root} is the sequences/ folder itself: set data.root to its "
                f"parent, data.root={path.resolve().parent}"
            )
        raise FileNotFoundError(f"data.root={root}: no sequences/ folder; {layout}")
    if not any(p.is_dir() and p.name.isdigit() for p in seq_root.iterdir()):
        raise FileNotFoundError(
            f"data.root={root}: {seq_root} holds no sequence folder (two-digit names such as "
            f"00); {layout}"
        )


class EgoMotionDataModule(L.LightningDataModule):
    """Train/val/test loaders of egomotion samples from a synthetic world or KITTI.

    Args:
        source: ``"synthetic"`` (generated under ``cache_dir`` on first use) or ``"kitti"``.
        root: KITTI root (``<root>/sequences``, ``<root>/poses``); required for ``"kitti"``.
        preset, synth_seed: synthetic world preset (``tiny``/``default``/``full``) and seed.
        cache_dir: caches (and the synthetic world) go here.
        train_sequences, test_sequences: requested ids; absent ones are skipped with one warning.
            A sequence in both is an error. Test sequences may lack ``poses/NN.txt``.
        val_fraction: share of each training sequence's samples held out for validation.
        val_split: ``"blocks"`` (contiguous, leak-free, :func:`split_blocks`) or ``"random"``
            (the dissertation's per-pair draw, :func:`split_frames`).
        val_blocks: most validation blocks per training sequence (``"blocks"`` only).
        modalities: subset of ``("rgb", "flow", "depth")``. ``["rgb"]`` alone implies
            ``pair_rgb``: the RGB-only arm sees frames t and t+1, its only motion cue.
        batch_size, num_workers, pin_memory, persistent_workers: DataLoader settings.
        flow_method, flow_preset: optical flow of the cache (``dis``/``farneback``/``raft_*``).
        raft_weights: RAFT checkpoint file for ``flow_method=raft_*`` (None: torchvision's).
        image_scale: resample the raw images (and intrinsics, crop, flow, depth) by this factor
            before preprocessing; None keeps the recorded size.
        target_size: ``(W, H)`` the crop must have (a checkpoint's ``image_size``): frames of
            any size are resampled to it; wins over ``image_scale``.
        color_jitter: ColorJitter strengths for training RGB.
        window: samples per item (>1: :class:`SequenceWindowDataset`, tensors ``(T, ...)``).
        pair_rgb: add ``"rgb_next"`` (frame t+1) to samples (DeepVO, RGB-only).
        missing_modality: a sequence lacking depth is ``"skip"``-ped (warning) or an ``"error"``.
        seed: split, shuffling and worker seeds.
        max_frames_per_sequence: cap frames per sequence (quick runs; caches are built capped;
            :meth:`frames_used` tells baselines how many).
        prep_workers: processes for building caches (0/1: in this process).
        depth_invalid: ``"affine"`` or ``"zero"`` (see :mod:`egofusion.data.datasets`).
        progress: show rich progress bars while preprocessing.
        test_degradation: degrade the raw test data before preprocessing (robustness study);
            the test sequences get their own caches, the training statistics stay clean.
        norm_stats: normalisation statistics in the :meth:`NormStats.as_dict` form (from a
            checkpoint); given, the test stage never opens a training sequence.
        train_target_mean, train_target_std: ``(3,)`` training-target statistics (from a
            checkpoint), used instead of the training split's.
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
        val_split: Literal["blocks", "random"] = "blocks",
        val_blocks: int = 3,
        modalities: Sequence[str] = MODALITIES,
        batch_size: int = 12,
        num_workers: int = 2,
        pin_memory: bool = False,
        persistent_workers: bool = False,
        flow_method: str = "dis",
        flow_preset: str = "medium",
        raft_weights: str | None = None,
        image_scale: float | None = None,
        target_size: Sequence[int] | None = None,
        color_jitter: dict[str, float] | None = None,
        window: int = 1,
        pair_rgb: bool = False,
        missing_modality: Literal["skip", "error"] = "skip",
        seed: int = 0,
        max_frames_per_sequence: int | None = None,
        prep_workers: int = 0,
        depth_invalid: Literal["affine", "zero"] = "affine",
        progress: bool = True,
        test_degradation: Degradation | None = None,
        norm_stats: Mapping[str, Any] | None = None,
        train_target_mean: Sequence[float] | None = None,
        train_target_std: Sequence[float] | None = None,
    ) -> None:
        super().__init__()
        # Every check here runs before world generation and preprocessing, and names its key.
        if source not in ("synthetic", "kitti"):
            raise ValueError(f"data.source={source!r}: expected 'synthetic' or 'kitti'")
        if missing_modality not in ("skip", "error"):
            raise ValueError(
                f"data.missing_modality={missing_modality!r}: expected 'skip' or 'error'"
            )
        bad = [m for m in modalities if m not in MODALITIES]
        if bad or not modalities or len(set(modalities)) != len(modalities):
            raise ValueError(
                f"data.modalities={list(modalities)}: expected a non-empty subset of "
                f"{list(MODALITIES)}"
            )
        if window < 1:
            raise ValueError(f"data.window={window}: must be >= 1 (fusion.window follows it)")
        if batch_size < 1:
            raise ValueError(f"data.batch_size={batch_size}: must be >= 1")
        _check_fraction(val_fraction)
        if val_split not in VAL_SPLITS:
            raise ValueError(f"data.val_split={val_split!r}: expected one of {list(VAL_SPLITS)}")
        if val_blocks < 1:
            raise ValueError(f"data.val_blocks={val_blocks}: must be >= 1")
        if max_frames_per_sequence is not None and max_frames_per_sequence < 2:
            raise ValueError(
                f"data.max_frames_per_sequence={max_frames_per_sequence}: need at least 2 "
                "frames (one pair), or null for all"
            )
        if image_scale is not None and not (0 < float(image_scale) <= 8):
            raise ValueError(f"data.image_scale={image_scale}: expected a factor in (0, 8]")
        if source == "synthetic":
            from egofusion.data.synth.presets import PRESETS

            if preset not in PRESETS:
                raise ValueError(
                    f"data.preset={preset!r}: unknown synthetic preset; known: {', '.join(PRESETS)}"
                )
        else:
            _check_kitti_root(root)
        self.train_sequences_requested = list(
            dict.fromkeys(_sequence_id(s) for s in train_sequences)
        )
        self.test_sequences_requested = list(dict.fromkeys(_sequence_id(s) for s in test_sequences))
        both = [s for s in self.train_sequences_requested if s in self.test_sequences_requested]
        if both:
            raise ValueError(
                f"sequence {', '.join(both)} is in both data.train_sequences and "
                "data.test_sequences: a sequence may be used for training (and validation) or "
                "for testing, not both"
            )
        self.source = source
        self.root = root
        self.preset = preset
        self.synth_seed = synth_seed
        self.cache_dir = cache_dir
        self.val_fraction = float(val_fraction)
        self.val_split = val_split
        self.val_blocks = int(val_blocks)
        self.modalities = list(modalities)
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.pin_memory = pin_memory
        self.persistent_workers = persistent_workers
        self.flow_method = flow_method
        self.flow_preset = flow_preset
        self.raft_weights = raft_weights
        self.image_scale = None if image_scale is None else float(image_scale)
        self.target_size = None if target_size is None else tuple(int(v) for v in target_size)
        if self.target_size is not None and (
            len(self.target_size) != 2 or min(self.target_size) < 1
        ):
            raise ValueError(f"data.target_size={target_size}: expected [W, H] > 0 or null")
        self.color_jitter = dict(
            color_jitter
            if color_jitter is not None
            else {"brightness": 0.2, "contrast": 0.2, "saturation": 0.2}
        )
        self.window = window
        # RGB alone carries no motion: the RGB-only arm reads the pair t, t+1 (issue 10).
        self.pair_rgb = bool(pair_rgb) or self.modalities == ["rgb"]
        self.missing_modality = missing_modality
        self.seed = seed
        self.max_frames_per_sequence = max_frames_per_sequence
        self.prep_workers = prep_workers
        self.depth_invalid = depth_invalid
        self.progress = progress
        self.test_degradation = _as_degradation(test_degradation)
        self._given_stats = None if norm_stats is None else NormStats.from_dict(norm_stats)
        self._given_targets = {
            k: None if v is None else np.asarray(v, dtype=np.float64).reshape(3)
            for k, v in (("mean", train_target_mean), ("std", train_target_std))
        }
        self.prep_config  # noqa: B018 - fail here, not after world generation

        self._dataset_root: Path | None = None
        self._presence: tuple[list[str], list[str]] | None = None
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
        """The clean preprocessing of every sequence (training and, undegraded, test)."""
        kw: dict[str, Any] = dict(
            flow="flow" in self.modalities,
            flow_method=self.flow_method,
            flow_preset=self.flow_preset,
            raft_weights=self.raft_weights,
            depth="depth" in self.modalities,
            max_frames=self.max_frames_per_sequence,
        )
        return PrepConfig(**kw, image_scale=self.image_scale, target_size=self.target_size)

    @property
    def test_prep_config(self) -> PrepConfig:
        """The test sequences' preprocessing: :attr:`prep_config` plus ``test_degradation``."""
        if self.test_degradation is None:
            return self.prep_config
        return replace(self.prep_config, degradation=self.test_degradation)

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
        _check_kitti_root(self.root)  # again: the folder may have changed since construction
        return Path(self.root).expanduser()  # type: ignore[arg-type]

    def _present(self) -> tuple[list[str], list[str]]:
        """Requested train and test ids found under the root (one warning for the others)."""
        if self._presence is not None:
            return self._presence
        from egofusion.data.kitti import list_sequences

        root = self.dataset_root
        present = set(list_sequences(root))
        train = [s for s in self.train_sequences_requested if s in present]
        test = [s for s in self.test_sequences_requested if s in present]
        missing = [
            s
            for s in self.train_sequences_requested + self.test_sequences_requested
            if s not in present
        ]
        if missing:
            warnings.warn(
                f"sequences {', '.join(missing)} requested but not in {root} "
                f"(found {', '.join(sorted(present)) or 'none'}); skipping them",
                UserWarning,
                stacklevel=3,
            )
        self._presence = (train, test)
        return self._presence

    def _check_train_poses(self, root: Path, train: list[str]) -> None:
        from egofusion.data.kitti import pose_path

        lacking = [s for s in train if not pose_path(root, s).is_file()]
        if lacking:
            raise ValueError(
                f"data.train_sequences holds {', '.join(lacking)} without ground truth "
                f"({pose_path(root, lacking[0])} not found): training and validation need "
                "poses. Move it to data.test_sequences (predicted, written without metrics) or "
                "add its poses file"
            )

    def _build(self, train: bool, test: bool) -> None:
        """Build or reuse the caches of the present train and/or test sequences."""
        root = self.dataset_root
        train_ids, test_ids = self._present()
        if train:
            self._check_nonempty("train_sequences", train_ids, root, "present")
            self._check_train_poses(root, train_ids)
        if test:
            self._check_nonempty("test_sequences", test_ids, root, "present")
        need_train = [s for s in train_ids if s not in self.entries] if train else []
        need_test = [s for s in test_ids if s not in self.entries] if test else []
        if self.test_prep_config == self.prep_config:
            # One job, so that prep_workers builds all of them in parallel.
            jobs = [(need_train + need_test, self.prep_config)]
        else:
            # Robustness pass: test sequences are re-preprocessed from degraded raw data (flow
            # recomputed from the degraded images); training statistics stay the clean ones.
            jobs = [(need_train, self.prep_config), (need_test, self.test_prep_config)]
        for seq_ids, config in jobs:
            if not seq_ids:
                continue
            self.entries |= build_caches(
                root,
                seq_ids,
                self.cache_dir,
                config,
                missing_modality=self.missing_modality,
                num_workers=self.prep_workers,
                progress=self.progress,
                # Training poses were checked above; test sequences may have none.
                require_poses=False,
            )
        usable = "usable with data.modalities=" + str(self.modalities)
        if train:
            self.train_sequences = [s for s in train_ids if s in self.entries]
            self._check_nonempty("train_sequences", self.train_sequences, root, usable)
        if test:
            self.test_sequences = [s for s in test_ids if s in self.entries]
            self._check_nonempty("test_sequences", self.test_sequences, root, usable)
            short = [s for s in self.test_sequences if self.entries[s].n_pairs < self.window]
            if short:
                raise ValueError(
                    f"test sequence {', '.join(short)} has "
                    f"{self.entries[short[0]].n_frames} frames, fewer than data.window + 1 = "
                    f"{self.window + 1}: lower data.window (fusion.window follows it) or drop "
                    "the sequence from data.test_sequences"
                )

    @staticmethod
    def _check_nonempty(name: str, seqs: list[str], root: Path, what: str) -> None:
        if not seqs:
            raise ValueError(
                f"no sequence of data.{name} is {what} under {root}; set data.{name} to ids "
                "that exist there"
            )

    def prepare_data(self) -> None:
        """Generate the synthetic world if needed and build/refresh the caches (rank 0 only).

        With injected ``norm_stats`` only the test sequences are prepared here (a fit stage
        still builds the training caches in :meth:`setup`).
        """
        self._build(train=self._given_stats is None, test=True)

    # ------------------------------------------------------------------ setup

    def setup(self, stage: str | None = None) -> None:
        """Load the caches (building any that are missing), split, compute stats, build datasets.

        ``stage`` ``"fit"``/``"validate"`` sets up training and validation, ``"test"``/
        ``"predict"`` the test sequences, None both. With ``norm_stats`` (and the target
        statistics) given, the test stage opens no training sequence.
        """
        if stage not in (None, "fit", "validate", "test", "predict"):
            raise ValueError(f"stage={stage!r}: expected fit, validate, test, predict or None")
        if stage in (None, "fit", "validate") and self.train_dataset is None:
            self._setup_fit()
        if stage in (None, "test", "predict") and self.test_dataset is None:
            self._setup_test()

    def _split(self) -> None:
        """Train/val indices of the training sequences (builds their caches if needed)."""
        if "train" in self.splits:
            return
        self._build(train=True, test=False)
        train_idx: list[tuple[str, int]] = []
        val_idx: list[tuple[str, int]] = []
        for s in self.train_sequences:
            n, seed = self.entries[s].n_pairs, _seq_seed(self.seed, s)
            if self.val_split == "blocks":
                tr, va = split_blocks(n, self.val_fraction, seed, self.window, self.val_blocks)
            else:
                tr, va = split_frames(n, self.val_fraction, seed, self.window)
            train_idx += [(s, int(t)) for t in tr]
            val_idx += [(s, int(t)) for t in va]
        self.splits["train"], self.splits["val"] = train_idx, val_idx

    def _norm_stats(self) -> NormStats:
        if self.stats is None:
            if self._given_stats is not None:
                self.stats = self._given_stats
            else:
                self._split()
                self.stats = compute_norm_stats(self.entries, self.splits["train"])
        return self.stats

    def _frames(self, indices: list[tuple[str, int]], augment: bool) -> FrameDataset:
        return FrameDataset(
            self.entries,
            indices,
            modalities=self.modalities,
            norm_stats=self._norm_stats(),
            augment=augment,
            color_jitter=self.color_jitter,
            pair_rgb=self.pair_rgb,
            depth_invalid=self.depth_invalid,
        )

    def _wrap(self, ds: FrameDataset, train_like: bool) -> Dataset:
        if self.window == 1:
            return ds
        if train_like:
            return SequenceWindowDataset(ds, self.window, stride=1)
        return SequenceWindowDataset(ds, self.window, stride=self.window, cover_end=True)

    def _setup_fit(self) -> None:
        self._split()
        train = self._wrap(self._frames(self.splits["train"], True), True)
        val = self._wrap(self._frames(self.splits["val"], False), True)
        empty = [
            n
            for n, ds, need in (
                ("training", train, True),
                ("validation", val, self.val_fraction > 0),
            )
            if need and len(ds) == 0
        ]
        if empty:
            lengths = ", ".join(
                f"{s} ({self.entries[s].n_frames} frames)" for s in self.train_sequences
            )
            unit = f"window of {self.window} frame pairs" if self.window > 1 else "frame pair"
            raise ValueError(
                f"no {unit} left for {' or '.join(empty)}: the training sequences are "
                f"{lengths}, and data.val_split={self.val_split} holds out "
                f"data.val_fraction={self.val_fraction} of each (at least one window). Lower "
                f"data.window (now {self.window}; fusion.window follows it), change "
                "data.val_fraction, or use longer "
                "sequences (data.preset=default, data.max_frames_per_sequence=null)"
            )
        self.train_dataset, self.val_dataset = train, val

    def _setup_test(self) -> None:
        self._norm_stats()  # before the test build: without injected stats it opens training
        self._build(train=False, test=True)
        test_idx = {
            s: [(s, t) for t in range(self.entries[s].n_pairs)] for s in self.test_sequences
        }
        self.splits["test"] = [ix for s in self.test_sequences for ix in test_idx[s]]
        self._test_per_seq = {
            s: self._wrap(self._frames(test_idx[s], False), False) for s in self.test_sequences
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

    def _require(self, name: str) -> Dataset:
        """The dataset ``name``, set up on first use (Lightning calls setup first anyway)."""
        if getattr(self, name) is None:
            self.setup("test" if name == "test_dataset" else "fit")
        return getattr(self, name)

    def train_dataloader(self) -> DataLoader:
        ds = self._require("train_dataset")
        return self._loader(ds, shuffle=True, drop_last=len(ds) > self.batch_size)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self._require("val_dataset"), shuffle=False)

    def test_dataloader(self) -> DataLoader:
        """All test sequences, one after another, each in frame order (never shuffled)."""
        return self._loader(self._require("test_dataset"), shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self.test_dataloader()

    def sequence_dataloader(self, seq: str) -> DataLoader:
        """Frame-ordered loader of one test sequence (as in ``test_dataloader``)."""
        self._require("test_dataset")
        seq = _sequence_id(seq)
        if seq not in self._test_per_seq:
            raise KeyError(f"sequence {seq} is not a test sequence here: {self.test_sequences}")
        return self._loader(self._test_per_seq[seq], shuffle=False)

    # ------------------------------------------------------------------ facts

    def _entry(self, seq: str) -> CacheEntry:
        seq = _sequence_id(seq)
        if seq not in self.entries and seq in self.test_sequences_requested:
            self._build(train=False, test=True)
        if seq not in self.entries:
            raise KeyError(f"sequence {seq} not loaded; loaded: {sorted(self.entries)}")
        return self.entries[seq]

    def has_ground_truth(self, seq: str) -> bool:
        """Whether a loaded sequence came with ``poses/NN.txt`` (KITTI 11-21 do not)."""
        return self._entry(seq).poses is not None

    def test_poses(self, seq: str) -> np.ndarray | None:
        """Ground truth ``(N, 4, 4)`` T_w_cam0 of a loaded sequence, as cached (capped to
        :meth:`frames_used`); None for a sequence without ground truth (no metrics then)."""
        poses = self._entry(seq).poses
        return None if poses is None else np.array(poses)

    def frames_used(self, seq: str) -> int:
        """Frames N of a loaded sequence that the model sees: frames ``0..N-1`` of the raw
        sequence (``max_frames_per_sequence`` caps them). Baselines must use the same N."""
        return self._entry(seq).n_frames

    def shared_raw_frames(self) -> set[tuple[str, int]]:
        """Raw frames ``(sequence, frame)`` read by both a training and a validation item
        (after ``setup("fit")``); empty with ``val_split="blocks"``."""
        train, val = self._require("train_dataset"), self._require("val_dataset")
        return raw_frames(train) & raw_frames(val)  # type: ignore[arg-type]

    def _train_targets(self) -> np.ndarray:
        """``(N, 3)`` targets (dx, dz, dyaw) of the training samples."""
        self._split()
        by_seq: dict[str, list[int]] = {}
        for s, t in self.splits["train"]:
            by_seq.setdefault(s, []).append(t)
        rows = [np.asarray(self.entries[s].targets)[ts] for s, ts in by_seq.items()]
        return np.concatenate(rows)

    @property
    def train_target_mean(self) -> np.ndarray:
        """``(3,)`` mean (dx, dz, dyaw) over the training samples (mean-motion baseline)."""
        given = self._given_targets["mean"]
        return given.copy() if given is not None else self._train_targets().mean(0)

    @property
    def train_target_std(self) -> np.ndarray:
        """``(3,)`` standard deviation of (dx, dz, dyaw) over the training samples."""
        given = self._given_targets["std"]
        return given.copy() if given is not None else self._train_targets().std(0)

    @property
    def norm_stats(self) -> dict[str, Any]:
        """The normalisation statistics in use (``NormStats.as_dict()``), injected or computed."""
        if self.stats is None and self._given_stats is None:
            raise RuntimeError("call setup() first")
        return self._norm_stats().as_dict()

    @property
    def image_size(self) -> tuple[int, int]:
        """Cropped input ``(W, H)`` (tensors are ``(C, H, W)``)."""
        if not self.entries:
            raise RuntimeError("call prepare_data() or setup() first")
        return next(iter(self.entries.values())).image_size

    def checkpoint_metadata(self) -> dict[str, Any]:
        """Everything a checkpoint must carry to rebuild this module's inputs elsewhere.

        The keys in :data:`INPUT_ARGUMENTS` are constructor arguments that fix the inputs
        (normalisation and target statistics, modalities, window, pair_rgb, flow, image scale
        and the crop size as ``target_size``): ``EgoMotionDataModule(..., **{k: meta[k] for k
        in INPUT_ARGUMENTS})`` on other data feeds the model as in training, without opening a
        training sequence. The other keys are records: ``prep`` (the full :class:`PrepConfig`),
        ``image_size`` (the cropped input ``[W, H]``), ``split`` and ``origin``.
        """
        mean, std = self.train_target_mean, self.train_target_std
        crop = list(self.image_size) if self.entries else None
        prep = dataclasses.asdict(self.prep_config)
        prep["degradation"] = None  # the clean preprocessing: degradations are test-time only
        meta = {
            "modalities": list(self.modalities),
            "window": int(self.window),
            "pair_rgb": bool(self.pair_rgb),
            "flow_method": self.flow_method,
            "flow_preset": self.flow_preset,
            "raft_weights": self.raft_weights,
            "image_scale": self.image_scale,
            # The crop the model saw: data of any size is resampled to it (wins over the scale).
            "target_size": crop if crop is not None else self.target_size,
            "depth_invalid": self.depth_invalid,
            "norm_stats": self.norm_stats,
            "train_target_mean": [float(v) for v in mean],
            "train_target_std": [float(v) for v in std],
            "prep": prep,
            "image_size": crop,
            "split": {
                "train_sequences": list(self.train_sequences or self.train_sequences_requested),
                "val_split": self.val_split,
                "val_fraction": self.val_fraction,
                "val_blocks": self.val_blocks,
                "seed": int(self.seed),
            },
            "origin": {
                "source": self.source,
                "root": None if self.root is None else str(self.root),
                "preset": self.preset,
                "synth_seed": int(self.synth_seed),
            },
        }
        assert set(INPUT_ARGUMENTS) <= set(meta)
        return meta

    def describe(self) -> str:
        """One-paragraph summary: source, sequences, samples per split, input size."""
        if not self.splits:
            return f"EgoMotionDataModule(source={self.source}, not set up)"
        w, h = self.image_size
        where = f"{self.source}:{self.preset}" if self.source == "synthetic" else str(self.root)
        lines = [
            f"EgoMotionDataModule {where} modalities={self.modalities} input {w}x{h} "
            f"window={self.window} pair_rgb={self.pair_rgb} batch={self.batch_size} "
            f"val_split={self.val_split}",
        ]
        for k in ("train", "val", "test"):
            if k not in self.splits:
                continue
            v = self.splits[k]
            per = ", ".join(
                f"{s}:{sum(1 for ss, _ in v if ss == s)}" for s in dict.fromkeys(x for x, _ in v)
            )
            lines.append(f"  {k:<5} {len(v)} samples ({per})")
        if self.window > 1:
            sizes = {
                k: len(ds)
                for k, ds in (
                    ("train", self.train_dataset),
                    ("val", self.val_dataset),
                    ("test", self.test_dataset),
                )
                if ds is not None
            }
            lines.append("  windows: " + ", ".join(f"{k} {n}" for k, n in sizes.items()))
        return "\n".join(lines)
