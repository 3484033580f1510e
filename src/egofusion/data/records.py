"""What a data module records of itself: checkpoint metadata (to rebuild inputs), the inputs
a checkpoint gives back (normalisation and target statistics), and a summary."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from egofusion.data.datasets import NormStats

__all__ = ["INPUT_ARGUMENTS", "checkpoint_metadata", "describe", "given_inputs", "split_targets"]

#: Constructor arguments that fix the model's inputs; :func:`checkpoint_metadata` records them.
INPUT_ARGUMENTS = (
    "modalities",
    "modality_plugins",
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


def given_inputs(
    norm_stats: Mapping[str, Any] | None,
    train_target_mean: Sequence[float] | None,
    train_target_std: Sequence[float] | None,
) -> tuple[NormStats | None, dict[str, np.ndarray | None]]:
    """The statistics a checkpoint gives the data module (None where not given): the
    :class:`NormStats` and ``{"mean", "std"}`` of the training targets, each ``(3,)``."""
    stats = None if norm_stats is None else NormStats.from_dict(norm_stats)
    targets = {
        k: None if v is None else np.asarray(v, dtype=np.float64).reshape(3)
        for k, v in (("mean", train_target_mean), ("std", train_target_std))
    }
    return stats, targets


def split_targets(entries: Mapping[str, Any], indices: Sequence[tuple[str, int]]) -> np.ndarray:
    """``(N, 3)`` targets (dx, dz, dyaw) of the samples ``indices`` (``(sequence, pair)``)
    of the cache ``entries``, grouped by sequence in order of first appearance."""
    by_seq: dict[str, list[int]] = {}
    for s, t in indices:
        by_seq.setdefault(s, []).append(t)
    rows = [np.asarray(entries[s].targets)[ts] for s, ts in by_seq.items()]
    return np.concatenate(rows)


def checkpoint_metadata(dm: Any) -> dict[str, Any]:
    """Everything a checkpoint must carry to rebuild the inputs of ``dm`` (a set-up
    :class:`~egofusion.data.datamodule.EgoMotionDataModule`) elsewhere.

    The keys in :data:`INPUT_ARGUMENTS` are constructor arguments that fix the inputs
    (normalisation and target statistics, modalities, window, pair_rgb, flow, image scale
    and the crop size as ``target_size``): ``EgoMotionDataModule(..., **{k: meta[k] for k
    in INPUT_ARGUMENTS})`` on other data feeds the model as in training, without opening a
    training sequence. The other keys are records: ``prep`` (the full :class:`PrepConfig`),
    ``image_size`` (the cropped input ``[W, H]``), ``split`` and ``origin``.
    """
    mean, std = dm.train_target_mean, dm.train_target_std
    crop = list(dm.image_size) if dm.entries else None
    prep = dataclasses.asdict(dm.prep_config)
    prep["degradation"] = None  # the clean preprocessing: degradations are test-time only
    if not prep["extra"]:  # rgb, flow and depth only: the record they always had
        del prep["extra"]
    meta = {
        "modalities": list(dm.modalities),
        "modality_plugins": list(dm.modality_plugins),
        "window": int(dm.window),
        "pair_rgb": bool(dm.pair_rgb),
        "flow_method": dm.flow_method,
        "flow_preset": dm.flow_preset,
        "raft_weights": dm.raft_weights,
        "image_scale": dm.image_scale,
        # The crop the model saw: data of any size is resampled to it (wins over the scale).
        "target_size": crop if crop is not None else dm.target_size,
        "depth_invalid": dm.depth_invalid,
        "norm_stats": dm.norm_stats,
        "train_target_mean": [float(v) for v in mean],
        "train_target_std": [float(v) for v in std],
        "prep": prep,
        "image_size": crop,
        "split": {
            "train_sequences": list(dm.train_sequences or dm.train_sequences_requested),
            "val_split": dm.val_split,
            "val_fraction": dm.val_fraction,
            "val_blocks": dm.val_blocks,
            "seed": int(dm.seed),
        },
        "origin": {
            "source": dm.source,
            "root": None if dm.root is None else str(dm.root),
            "preset": dm.preset,
            "synth_seed": int(dm.synth_seed),
        },
    }
    assert set(INPUT_ARGUMENTS) <= set(meta)
    return meta


def describe(dm: Any) -> str:
    """One-paragraph summary of ``dm``: source, sequences, samples per split, input size."""
    if not dm.splits:
        return f"EgoMotionDataModule(source={dm.source}, not set up)"
    w, h = dm.image_size
    where = f"{dm.source}:{dm.preset}" if dm.source == "synthetic" else str(dm.root)
    worlds = (getattr(dm, "world", "default"), getattr(dm, "test_world", "default"))
    if dm.source == "synthetic" and worlds != ("default", "default"):  # data.world, test_world
        where += f" world={worlds[0]} test_world={worlds[1]}"
    lines = [
        f"EgoMotionDataModule {where} modalities={dm.modalities} input {w}x{h} "
        f"window={dm.window} pair_rgb={dm.pair_rgb} batch={dm.batch_size} "
        f"val_split={dm.val_split}",
    ]
    for k in ("train", "val", "test"):
        if k not in dm.splits:
            continue
        v = dm.splits[k]
        per = ", ".join(
            f"{s}:{sum(1 for ss, _ in v if ss == s)}" for s in dict.fromkeys(x for x, _ in v)
        )
        lines.append(f"  {k:<5} {len(v)} samples ({per})")
    if dm.window > 1:
        sizes = {
            k: len(ds)
            for k, ds in (
                ("train", dm.train_dataset),
                ("val", dm.val_dataset),
                ("test", dm.test_dataset),
            )
            if ds is not None
        }
        lines.append("  windows: " + ", ".join(f"{k} {n}" for k, n in sizes.items()))
    return "\n".join(lines)
