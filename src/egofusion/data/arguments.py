"""Checks of the data module's constructor arguments, run before any data is generated or read."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from egofusion.constants import MODALITIES
from egofusion.data.degradation import Degradation
from egofusion.data.splits import VAL_SPLITS, check_fraction
from egofusion.modalities import get_modality
from egofusion.modalities.augmentation import resolve_augment

__all__ = [
    "SYNTHETIC_WORLDS",
    "as_degradation",
    "check_arguments",
    "check_kitti_root",
    "check_window_stride",
    "check_worlds",
    "implied_pair_rgb",
    "requested_sequences",
    "sequence_id",
    "training_augment",
]

#: The synthetic worlds ``data.world`` and ``data.test_world`` name (synth/randomize.py WORLDS).
SYNTHETIC_WORLDS = ("default", "randomized")


def sequence_id(seq: str | int) -> str:
    """KITTI's two-digit id: the command line turns ``[9,10]`` into ints, ``"09"`` stays."""
    text = str(seq)
    return f"{int(text):02d}" if text.isdigit() else text


def requested_sequences(
    train_sequences: Sequence[str | int], test_sequences: Sequence[str | int]
) -> tuple[list[str], list[str]]:
    """The requested train and test ids, two-digit and deduplicated in order; a sequence in
    both is an error."""
    train = list(dict.fromkeys(sequence_id(s) for s in train_sequences))
    test = list(dict.fromkeys(sequence_id(s) for s in test_sequences))
    both = [s for s in train if s in test]
    if both:
        raise ValueError(
            f"sequence {', '.join(both)} is in both data.train_sequences and "
            "data.test_sequences: a sequence may be used for training (and validation) or "
            "for testing, not both"
        )
    return train, test


def check_worlds(source: str, world: str, test_world: str | None) -> tuple[str, str]:
    """``(world, test_world)``, ``test_world`` None -> ``world``; an unknown name is an error
    naming the key (checked before any world is generated)."""
    test_world = world if test_world is None else test_world
    for key, value in (("data.world", world), ("data.test_world", test_world)):
        if value not in SYNTHETIC_WORLDS:
            raise ValueError(
                f"{key}={value!r}: expected one of {', '.join(SYNTHETIC_WORLDS)} (the synthetic "
                "world: default, or randomized with a drawn look per sequence; docs/DATA.md, "
                "'Randomized world')"
            )
    if source != "synthetic" and (world, test_world) != ("default", "default"):
        raise ValueError(
            f"data.world={world!r}, data.test_world={test_world!r}: only data.source=synthetic "
            "has other worlds; leave both at default for data.source=" + repr(source)
        )
    return str(world), str(test_world)


def training_augment(
    augment: Mapping[str, Any] | None, color_jitter: Mapping[str, float] | None
) -> dict[str, Any]:
    """The training augmentation arm in its normal form (what the training split gets, and
    what is recorded); ``color_jitter``, the deprecated alias of ``augment.rgb``, warns."""
    if color_jitter is not None:
        warnings.warn(
            "data.color_jitter is deprecated: use the augment= group (augment.rgb holds the "
            "ColorJitter strengths; conf/augment/, docs/CONFIGURATION.md#augmentation)",
            DeprecationWarning,
            stacklevel=3,  # the data module's caller
        )
    return resolve_augment(augment, color_jitter)


def implied_pair_rgb(modalities: Sequence[str], pair_rgb: bool) -> bool:
    """``data.pair_rgb``, or implied: RGB alone carries no motion, so the RGB-only arm reads
    the pair t, t+1 (issue 10); so does any lone image modality that declares a next frame."""
    alone = get_modality(modalities[0]) if len(modalities) == 1 else None
    return bool(pair_rgb) or (alone is not None and alone.next_name is not None)


def check_window_stride(window_stride: int | None) -> int:
    """``data.window_stride`` as an int (None: 1, a training window at every pair)."""
    if window_stride is not None and int(window_stride) < 1:
        raise ValueError(f"data.window_stride={window_stride}: must be >= 1 (or null: 1)")
    return 1 if window_stride is None else int(window_stride)


def as_degradation(value: Any) -> Degradation | None:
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


def check_kitti_root(root: str | None) -> None:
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


def check_arguments(
    *,
    source: str,
    root: str | None,
    preset: str | None,
    missing_modality: str,
    modalities: Sequence[str],
    window: int,
    batch_size: int,
    val_fraction: float,
    val_split: str,
    val_blocks: int,
    max_frames_per_sequence: int | None,
    image_scale: float | None,
    target_size: Sequence[int] | None,
) -> None:
    """Raise, naming the ``data.`` key, on any argument of
    :class:`~egofusion.data.datamodule.EgoMotionDataModule` that cannot work."""
    if source not in ("synthetic", "kitti"):
        raise ValueError(f"data.source={source!r}: expected 'synthetic' or 'kitti'")
    if missing_modality not in ("skip", "error"):
        raise ValueError(f"data.missing_modality={missing_modality!r}: expected 'skip' or 'error'")
    bad = [m for m in modalities if m not in MODALITIES]
    if bad or not modalities or len(set(modalities)) != len(modalities):
        raise ValueError(
            f"data.modalities={list(modalities)}: expected a non-empty subset of the registered "
            f"modalities {list(MODALITIES)} (a modality of your own: data.modality_plugins, "
            "docs/EXTENDING.md)"
        )
    if window < 1:
        raise ValueError(f"data.window={window}: must be >= 1 (fusion.window follows it)")
    if batch_size < 1:
        raise ValueError(f"data.batch_size={batch_size}: must be >= 1")
    check_fraction(val_fraction)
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
        check_kitti_root(root)
    if target_size is not None:
        ts = tuple(int(v) for v in target_size)
        if len(ts) != 2 or min(ts) < 1:
            raise ValueError(f"data.target_size={target_size}: expected [W, H] > 0 or null")
