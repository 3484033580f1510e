"""Cache orchestration of the data module: which requested sequences are present, their caches."""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from egofusion.data.cache import CacheEntry, PrepConfig, build_caches
from egofusion.modalities import get_modality

__all__ = [
    "prep_config_for",
    "present_sequences",
    "check_train_poses",
    "check_nonempty",
    "check_test_windows",
    "check_split_sizes",
    "build_sequences",
]

PathLike = str | os.PathLike

# The tiny preset's sequences have 10 frames: a window of 2 pairs leaves training and
# validation windows in each (conf/fusion/deepvo.yaml says the same).
TINY_WINDOW_HINT = (
    ". On data.preset=tiny, data.window=2 fits: "
    "python train.py data.preset=tiny fusion=deepvo data.window=2"
)


def prep_config_for(
    modalities: Sequence[str],
    *,
    flow_method: str,
    flow_preset: str,
    raft_weights: str | None,
    max_frames: int | None,
    image_scale: float | None,
    target_size: tuple[int, int] | None,
) -> PrepConfig:
    """The clean preprocessing that ``modalities`` need (training and, undegraded, test)."""
    # Each requested modality switches on its own preprocessing (its declaration's flag,
    # or by name for the ones computed by a plugin).
    switches: dict[str, bool] = {"flow": False, "depth": False}
    extra: list[str] = []
    for m in map(get_modality, modalities):
        if m.prep_flag is not None:
            switches[m.prep_flag] = True
        elif not m.always:
            extra.append(m.name)
    kw: dict[str, Any] = dict(
        flow_method=flow_method,
        flow_preset=flow_preset,
        raft_weights=raft_weights,
        max_frames=max_frames,
    )
    return PrepConfig(
        **switches,
        **kw,
        extra=tuple(extra),
        image_scale=image_scale,
        target_size=target_size,
    )


def present_sequences(
    root: Path,
    train_requested: Sequence[str],
    test_requested: Sequence[str],
    test_root: Path | None = None,
) -> tuple[list[str], list[str]]:
    """Requested train ids found under ``root`` and test ids under ``test_root`` (None:
    ``root``; data.test_world's own world where it differs); one warning per root for the
    others."""
    if test_root is None or test_root == root:
        return _present_under(root, train_requested, test_requested)
    train, _ = _present_under(root, train_requested, [])
    _, test = _present_under(test_root, [], test_requested)
    return train, test


def _present_under(
    root: Path, train_requested: Sequence[str], test_requested: Sequence[str]
) -> tuple[list[str], list[str]]:
    from egofusion.data.kitti import list_sequences

    present = set(list_sequences(root))
    train = [s for s in train_requested if s in present]
    test = [s for s in test_requested if s in present]
    missing = [s for s in [*train_requested, *test_requested] if s not in present]
    if missing:
        warnings.warn(
            f"sequences {', '.join(missing)} requested but not in {root} "
            f"(found {', '.join(sorted(present)) or 'none'}); skipping them",
            UserWarning,
            stacklevel=5,  # the data module's prepare_data or setup
        )
    return train, test


def check_train_poses(root: Path, train: Sequence[str]) -> None:
    """Raise when a training sequence has no ``poses/NN.txt`` (training needs ground truth)."""
    from egofusion.data.kitti import pose_path

    lacking = [s for s in train if not pose_path(root, s).is_file()]
    if lacking:
        raise ValueError(
            f"data.train_sequences holds {', '.join(lacking)} without ground truth "
            f"({pose_path(root, lacking[0])} not found): training and validation need "
            "poses. Move it to data.test_sequences (predicted, written without metrics) or "
            "add its poses file"
        )


def check_nonempty(name: str, seqs: Sequence[str], root: Path, what: str) -> None:
    """Raise when no sequence of ``data.<name>`` is ``what`` (present, usable) under ``root``."""
    if not seqs:
        raise ValueError(
            f"no sequence of data.{name} is {what} under {root}; set data.{name} to ids "
            "that exist there"
        )


def check_test_windows(entries: Mapping[str, CacheEntry], test: Sequence[str], window: int) -> None:
    """Raise when a test sequence is shorter than one window of ``window`` pairs."""
    short = [s for s in test if entries[s].n_pairs < window]
    if short:
        raise ValueError(
            f"test sequence {', '.join(short)} has "
            f"{entries[short[0]].n_frames} frames, fewer than data.window + 1 = "
            f"{window + 1}: lower data.window (fusion.window follows it) or drop "
            "the sequence from data.test_sequences"
        )


def check_split_sizes(
    n_train: int,
    n_val: int,
    entries: Mapping[str, CacheEntry],
    train: Sequence[str],
    *,
    window: int,
    val_split: str,
    val_fraction: float,
    preset: str | None,
) -> None:
    """Raise when the training split (or, with ``val_fraction > 0``, the validation split) of
    the training sequences ``train`` holds no item: ``n_train``/``n_val`` items of
    ``window`` pairs."""
    empty = [
        n
        for n, size, need in (("training", n_train, True), ("validation", n_val, val_fraction > 0))
        if need and size == 0
    ]
    if not empty:
        return
    lengths = ", ".join(f"{s} ({entries[s].n_frames} frames)" for s in train)
    unit = f"window of {window} frame pairs" if window > 1 else "frame pair"
    raise ValueError(
        f"no {unit} left for {' or '.join(empty)}: the training sequences are "
        f"{lengths}, and data.val_split={val_split} holds out "
        f"data.val_fraction={val_fraction} of each (at least one window). Lower "
        f"data.window (now {window}; fusion.window follows it), change "
        "data.val_fraction, or use longer "
        "sequences (data.preset=default, data.max_frames_per_sequence=null)"
        + (TINY_WINDOW_HINT if preset == "tiny" and window > 2 else "")
    )


def build_sequences(
    root: Path,
    test_root: Path,
    train_ids: Sequence[str] | None,
    test_ids: Sequence[str] | None,
    entries: dict[str, CacheEntry],
    cache_dir: PathLike,
    prep_config: PrepConfig,
    test_prep_config: PrepConfig,
    *,
    missing_modality: str,
    num_workers: int,
    progress: bool,
    modalities: Sequence[str],
    window: int,
) -> tuple[list[str] | None, list[str] | None]:
    """Build or reuse, into ``entries``, the caches of the present training ids ``train_ids``
    (under ``root``) and test ids ``test_ids`` (under ``test_root``); None: not asked for.

    Training sequences get ``prep_config``; test sequences ``test_prep_config`` (the clean one
    plus a degradation in the robustness study). Returns the usable training and test ids
    (None where not asked for; skipped sequences are absent); raises, naming the key, where
    none is present or usable, a training sequence lacks poses or a test sequence is shorter
    than a window.
    """
    if train_ids is not None:
        check_nonempty("train_sequences", train_ids, root, "present")
        check_train_poses(root, train_ids)
    if test_ids is not None:
        check_nonempty("test_sequences", test_ids, test_root, "present")
    need_train = [s for s in train_ids or [] if s not in entries]
    need_test = [s for s in test_ids or [] if s not in entries]
    if test_root == root and test_prep_config == prep_config:
        # One job, so that num_workers builds all of them in parallel.
        jobs = [(root, need_train + need_test, prep_config)]
    else:
        # Each world's sequences from their own root (data.test_world); in the robustness
        # pass the test sequences are re-preprocessed from degraded raw data (flow recomputed
        # from the degraded images), and the training statistics stay the clean ones.
        jobs = [(root, need_train, prep_config), (test_root, need_test, test_prep_config)]
    for job_root, seq_ids, config in jobs:
        if not seq_ids:
            continue
        entries |= build_caches(
            job_root,
            seq_ids,
            cache_dir,
            config,
            missing_modality=missing_modality,
            num_workers=num_workers,
            progress=progress,
            # Training poses are checked before (check_train_poses); test ones may have none.
            require_poses=False,
        )
    usable = "usable with data.modalities=" + str(modalities)
    train_usable = test_usable = None
    if train_ids is not None:
        train_usable = [s for s in train_ids if s in entries]
        check_nonempty("train_sequences", train_usable, root, usable)
    if test_ids is not None:
        test_usable = [s for s in test_ids if s in entries]
        check_nonempty("test_sequences", test_usable, test_root, usable)
        check_test_windows(entries, test_usable, window)
    return train_usable, test_usable
