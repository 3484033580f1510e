"""Lightning data module: dataset root -> caches -> train/val/test datasets and loaders.

The last data stage before the models. ``prepare_data`` generates the synthetic world (on first
use, under ``cache_dir``) or checks the KITTI root, then builds or reuses the per-sequence caches
(:mod:`egofusion.data.cache`). ``setup`` memory-maps the caches, splits each training sequence's
frames into train/val, computes the normalisation statistics from the training frames only (or
takes them from a checkpoint, :meth:`EgoMotionDataModule.checkpoint_metadata`) and builds the
datasets (:mod:`egofusion.data.datasets`).

Split (dissertation §3.2): train sequences 00-08 without 03 (no LiDAR), test 09 and 10; a
sequence may sit in one of them only. Validation comes from the training sequences,
``val_split="blocks"`` (default, leak-free) or ``"random"`` (the dissertation's), as
:mod:`egofusion.data.splits` describes.

Test samples keep frame order, sequence by sequence (for trajectory integration); with
``window > 1`` test windows are non-overlapping plus one last window ending at the sequence end.
Test sequences may lack ground truth (KITTI 11-21): they are predicted, not scored
(:meth:`EgoMotionDataModule.has_ground_truth`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import lightning as L
import numpy as np
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from egofusion.constants import DEFAULT_MODALITIES
from egofusion.data.arguments import (
    SYNTHETIC_WORLDS,
    as_degradation,
    check_arguments,
    check_window_stride,
    check_worlds,
    implied_pair_rgb,
    requested_sequences,
    sequence_id,
    training_augment,
)
from egofusion.data.cache import CacheEntry, PrepConfig
from egofusion.data.datasets import (
    FrameDataset,
    NormStats,
    SequenceWindowDataset,
    compute_norm_stats,
    raw_frames,
)
from egofusion.data.degradation import Degradation
from egofusion.data.loaders import seeded_loader
from egofusion.data.records import (
    INPUT_ARGUMENTS,
    checkpoint_metadata,
    describe,
    given_inputs,
    split_targets,
)
from egofusion.data.sequence_caches import (
    build_sequences,
    check_split_sizes,
    prep_config_for,
    present_sequences,
)
from egofusion.data.splits import VAL_SPLITS, split_blocks, split_frames, split_sequences
from egofusion.data.worlds import shares_root, world_root
from egofusion.modalities import available_modalities, get_modality, load_plugins
from egofusion.modalities.augmentation import modality_params

__all__ = [
    "EgoMotionDataModule",
    "split_frames",
    "split_blocks",
    "VAL_SPLITS",
    "INPUT_ARGUMENTS",
    "SYNTHETIC_WORLDS",
]

DEFAULT_TRAIN = ["00", "01", "02", "04", "05", "06", "07", "08"]
DEFAULT_TEST = ["09", "10"]


class EgoMotionDataModule(L.LightningDataModule):
    """Train/val/test loaders of egomotion samples from a synthetic world or KITTI.

    Args:
        source: ``"synthetic"`` (generated under ``cache_dir`` on first use) or ``"kitti"``.
        root: KITTI root (``<root>/sequences``, ``<root>/poses``); required for ``"kitti"``.
        preset, synth_seed: synthetic world preset (``tiny``/``default``/``full``) and seed.
        world: the synthetic world trained on: ``"default"`` or ``"randomized"`` (a drawn look
            per sequence, :mod:`egofusion.data.synth.randomize`; its own folder and caches).
        test_world: the synthetic world of the test sequences; default ``"default"``, so a
            model trained on the randomized world is tested on the default world's look,
            which it never saw (domain randomisation's question); None: the same as ``world``.
        cache_dir: caches (and the synthetic world) go here.
        train_sequences, test_sequences: requested ids; absent ones are skipped with one warning.
            A sequence in both is an error. Test sequences may lack ``poses/NN.txt``.
        val_fraction: share of each training sequence's samples held out for validation.
        val_split: ``"blocks"`` (contiguous, leak-free, :func:`split_blocks`) or ``"random"``
            (the dissertation's per-pair draw, :func:`split_frames`).
        val_blocks: most validation blocks per training sequence (``"blocks"`` only).
        modalities: registered modalities (:mod:`egofusion.modalities`): any non-empty
            subset of rgb, flow, depth and the plugins'. ``["rgb"]`` alone implies
            ``pair_rgb``: the RGB-only arm sees frames t and t+1, its only motion cue.
        modality_plugins: modules (``pkg.mod``) or ``.py`` files that register further
            modalities; imported first, so ``modalities`` may name theirs.
        batch_size, num_workers, pin_memory, persistent_workers: DataLoader settings.
        flow_method, flow_preset: optical flow of the cache (``dis``/``farneback``/``raft_*``).
        raft_weights: RAFT checkpoint file for ``flow_method=raft_*`` (None: torchvision's).
        image_scale: resample the raw images (and intrinsics, crop, flow, depth) by this factor
            before preprocessing; None keeps the recorded size.
        target_size: ``(W, H)`` the crop must have (a checkpoint's ``image_size``): frames of
            any size are resampled to it; wins over ``image_scale``.
        augment: the training augmentation, an ``augment=`` arm (``conf/augment/``:
            ``{name, unlisted, <modality>: params | null}``,
            :mod:`egofusion.modalities.augmentation`); None: the ``dissertation`` arm
            (ColorJitter 0.2 on RGB). Training split only; validation and test never see it.
        color_jitter: deprecated alias of ``augment["rgb"]`` (ColorJitter strengths); where it
            changes the arm's rgb, the arm is recorded as ``custom``.
        window: samples per item (>1: :class:`SequenceWindowDataset`, tensors ``(T, ...)``).
        window_stride: frames between the starts of training windows (None: 1, a window at
            every pair, as DeepVO trains; ``window``: each pair once per epoch, the per-pair
            model's epoch). Validation and test windows are consecutive (stride ``window``).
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
        world: str = "default",
        test_world: str | None = "default",
        cache_dir: str = ".egofusion_cache",
        train_sequences: Sequence[str] = tuple(DEFAULT_TRAIN),
        test_sequences: Sequence[str] = tuple(DEFAULT_TEST),
        val_fraction: float = 0.15,
        val_split: Literal["blocks", "random"] = "blocks",
        val_blocks: int = 3,
        modalities: Sequence[str] = DEFAULT_MODALITIES,
        modality_plugins: Sequence[str] = (),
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
        augment: Mapping[str, Any] | None = None,
        window: int = 1,
        window_stride: int | None = None,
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
        self.modality_plugins = [str(p) for p in modality_plugins]
        load_plugins(self.modality_plugins)  # before the checks: they may name its modalities
        # Every check runs before world generation and preprocessing, and names its key.
        check_arguments(
            source=source,
            root=root,
            preset=preset,
            missing_modality=missing_modality,
            modalities=modalities,
            window=window,
            batch_size=batch_size,
            val_fraction=val_fraction,
            val_split=val_split,
            val_blocks=val_blocks,
            max_frames_per_sequence=max_frames_per_sequence,
            image_scale=image_scale,
            target_size=target_size,
        )
        self.train_sequences_requested, self.test_sequences_requested = requested_sequences(
            train_sequences, test_sequences
        )
        self.source = source
        self.root = root
        self.preset = preset
        self.synth_seed = synth_seed
        self.world, self.test_world = check_worlds(source, world, test_world)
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
        self.augment = training_augment(augment, color_jitter)  # warns on color_jitter
        self.color_jitter = self.augment.get("rgb")
        self.window = window
        self.window_stride = check_window_stride(window_stride)
        self.pair_rgb = implied_pair_rgb(self.modalities, pair_rgb)
        self.missing_modality = missing_modality
        self.seed = seed
        self.max_frames_per_sequence = max_frames_per_sequence
        self.prep_workers = prep_workers
        self.depth_invalid = depth_invalid
        self.progress = progress
        self.test_degradation = as_degradation(test_degradation)
        self._given_stats, self._given_targets = given_inputs(
            norm_stats, train_target_mean, train_target_std
        )
        self.prep_config  # noqa: B018 - fail here, not after world generation

        self._dataset_root: Path | None = None
        self._test_root: Path | None = None
        self._presence: tuple[list[str], list[str]] | None = None
        self.entries: dict[str, CacheEntry] = {}
        self.train_sequences: list[str] = []
        self.test_sequences: list[str] = []
        self.splits: dict[str, list[tuple[str, int]]] = {}
        self.stats: NormStats | None = None
        self.train_dataset: Dataset | None = None
        # The training loader's shuffling generator: its state travels in last.ckpt.
        self._train_loader: DataLoader | None = None
        self._train_generator_state: Any = None
        self.val_dataset: Dataset | None = None
        self.test_dataset: Dataset | None = None
        self._test_per_seq: dict[str, Dataset] = {}

    # ------------------------------------------------------------------ preparation

    @property
    def prep_config(self) -> PrepConfig:
        """The clean preprocessing of every sequence (training and, undegraded, test)."""
        return prep_config_for(
            self.modalities,
            flow_method=self.flow_method,
            flow_preset=self.flow_preset,
            raft_weights=self.raft_weights,
            max_frames=self.max_frames_per_sequence,
            image_scale=self.image_scale,
            target_size=self.target_size,  # type: ignore[arg-type]
        )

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
            self._dataset_root = self._world_root(self.world)
        return self._dataset_root

    @property
    def test_root(self) -> Path:
        """The KITTI-layout root of the test sequences: :attr:`dataset_root`, or the synthetic
        world ``test_world`` where it differs from ``world`` (generated on first access)."""
        if self._test_root is None:
            same = shares_root(self.source, self.world, self.test_world)
            self._test_root = self.dataset_root if same else self._world_root(self.test_world)
        return self._test_root

    def _world_root(self, world: str) -> Path:
        """The root of ``world`` (:func:`egofusion.data.worlds.world_root`)."""
        return world_root(
            source=self.source,
            root=self.root,
            preset=self.preset,
            synth_seed=self.synth_seed,
            world=world,
            cache_dir=self.cache_dir,
            progress=self.progress,
        )

    def _present(self) -> tuple[list[str], list[str]]:
        """Requested train and test ids found under their roots (one warning for the others)."""
        if self._presence is None:
            self._presence = present_sequences(
                self.dataset_root,
                self.train_sequences_requested,
                self.test_sequences_requested,
                test_root=self.test_root,
            )
        return self._presence

    def _build(self, train: bool, test: bool) -> None:
        """Build or reuse the caches of the present train and/or test sequences."""
        root, test_root = self.dataset_root, self.test_root
        train_ids, test_ids = self._present()
        train_usable, test_usable = build_sequences(
            root,
            test_root,
            train_ids if train else None,
            test_ids if test else None,
            self.entries,  # updated in place
            self.cache_dir,
            self.prep_config,
            self.test_prep_config,
            missing_modality=self.missing_modality,
            num_workers=self.prep_workers,
            progress=self.progress,
            modalities=self.modalities,
            window=self.window,
        )
        if train_usable is not None:
            self.train_sequences = train_usable
        if test_usable is not None:
            self.test_sequences = test_usable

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
        self.splits["train"], self.splits["val"] = split_sequences(
            {s: self.entries[s].n_pairs for s in self.train_sequences},
            seed=self.seed,
            val_split=self.val_split,
            val_fraction=self.val_fraction,
            window=self.window,
            val_blocks=self.val_blocks,
        )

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
            augmentation_params=self.augmentation_params() if augment else None,
            pair_rgb=self.pair_rgb,
            depth_invalid=self.depth_invalid,
        )

    def augmentation_params(self) -> dict[str, dict[str, Any] | None]:
        """Every registered modality's augmentation parameters under :attr:`augment` (None:
        not augmented); plugins included, so they draw as their declarations say."""
        return {
            name: modality_params(self.augment, name, get_modality(name).augmentation_params)
            for name in available_modalities()
        }

    def _wrap(self, ds: FrameDataset, train_like: bool) -> Dataset:
        if self.window == 1:
            return ds
        if train_like:
            return SequenceWindowDataset(ds, self.window, stride=self.window_stride)
        # Validation and test: consecutive windows, plus one ending at each run's end, so every
        # pair is predicted (the module weights a pair in two windows by 1/2, window_pair_counts).
        return SequenceWindowDataset(ds, self.window, stride=self.window, cover_end=True)

    def _setup_fit(self) -> None:
        self._split()
        train = self._wrap(self._frames(self.splits["train"], True), True)
        val = self._wrap(self._frames(self.splits["val"], False), False)
        check_split_sizes(
            len(train),
            len(val),
            self.entries,
            self.train_sequences,
            window=self.window,
            val_split=self.val_split,
            val_fraction=self.val_fraction,
            preset=self.preset,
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
        return seeded_loader(
            ds,
            batch_size=self.batch_size,
            shuffle=shuffle,
            drop_last=drop_last,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers,
            seed=self.seed,
        )

    def _require(self, name: str) -> Dataset:
        """The dataset ``name``, set up on first use (Lightning calls setup first anyway)."""
        if getattr(self, name) is None:
            self.setup("test" if name == "test_dataset" else "fit")
        return getattr(self, name)

    def train_dataloader(self) -> DataLoader:
        ds = self._require("train_dataset")
        loader = self._loader(ds, shuffle=True, drop_last=len(ds) > self.batch_size)
        if self._train_generator_state is not None:  # a resumed fit: the next epoch's order
            loader.generator.set_state(self._train_generator_state)
            self._train_generator_state = None
        self._train_loader = loader
        return loader

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint carries of the data module (Lightning's hook): the training
        loader's shuffling generator, so that a resumed fit shuffles its next epoch as the
        uninterrupted run does (its workers are seeded from the same generator)."""
        loader = self._train_loader
        return {} if loader is None else {"train_generator": loader.generator.get_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._train_generator_state = state_dict.get("train_generator")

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
        seq = sequence_id(seq)
        if seq not in self._test_per_seq:
            raise KeyError(f"sequence {seq} is not a test sequence here: {self.test_sequences}")
        return self._loader(self._test_per_seq[seq], shuffle=False)

    # ------------------------------------------------------------------ facts

    def _entry(self, seq: str) -> CacheEntry:
        seq = sequence_id(seq)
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
        return split_targets(self.entries, self.splits["train"])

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
        """Everything a checkpoint must carry to rebuild this module's inputs elsewhere
        (:func:`egofusion.data.records.checkpoint_metadata`); the keys in
        :data:`INPUT_ARGUMENTS` are constructor arguments."""
        return checkpoint_metadata(self)

    def describe(self) -> str:
        """One-paragraph summary: source, sequences, samples per split, input size."""
        return describe(self)
