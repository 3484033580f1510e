"""What a modality is: one declaration of how an input is made, stored, normalised and encoded.

A :class:`Modality` is everything the rest of egofusion needs to know about one input: the data
module builds its cache, the dataset normalises and augments it, and the fusion stages count its
channels, check its shape and pick its encoder family from it. Declarations live in a
name -> declaration registry (:mod:`egofusion.modalities.registry`); rgb, flow and depth
(``rgb.py``, ``flow.py``, ``depth.py``) are its first three.

Shapes, per cached row (one row per frame, or per pair t -> t+1 for ``per="pair"``):

- ``kind="image"``: ``(C, h, w)`` on the Eigen crop; a batch holds ``(B, C, H, W)``.
- ``kind="sequence"``: ``(T, C)``, e.g. the IMU samples between frames t and t+1; a batch holds
  ``(B, T, C)``. ``T`` is the declaration's ``length``.

A layer below both ``data/`` and ``models/``, which read it: it imports nothing of either
(a declaration names its per-frame step, :mod:`egofusion.data.frames`, by name). Pure Python at
import (numpy and torch only inside the functions a declaration carries), so
``egofusion.constants`` can name the registered modalities without importing torch.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["Modality", "KINDS", "ENCODER_FAMILIES", "ROWS"]

#: Shape kinds a modality can serve, and the encoder families that take each.
KINDS: tuple[str, ...] = ("image", "sequence")
ENCODER_FAMILIES: dict[str, tuple[str, ...]] = {
    "image": ("cnn2d",),  # models/encoders.py: resnet*, small_cnn, test_tiny
    "sequence": ("cnn1d", "lstm"),  # over (B, T, C): a 1-D CNN or a (bidirectional) LSTM
}
#: Rows of a cached array: one per frame (N) or one per frame pair t -> t+1 (N-1).
ROWS: tuple[str, ...] = ("frame", "pair")

# compute(frames: SequenceFrames, t: int) -> (row, stats or None): row t of the cached array
# (frame t, or the pair t -> t+1), stats of shape `stats_shape` (count, sum, sumsq, min, max).
ComputeFn = Callable[[Any, int], tuple[Any, Any]]
# normalizer(norm_stats: NormStats, **options) -> f((k, *row) float32 tensor) -> same shape.
NormalizerFactory = Callable[..., Callable[[Any], Any]]
# fit_stats(rows (K, *stats_shape) float64, image_size (w, h)) -> JSON-able statistics.
FitStatsFn = Callable[[Any, tuple[int, int]], dict[str, Any]]
# augmentation(params) -> one random draw, a function of (k, *row) float tensors.
AugmentationFactory = Callable[[Mapping[str, float]], Callable[[Any], Any]]
# augmentation_batch(draws, x (B, T, k, *row)) -> same shape: draws[b] applied to x[b, t] for each t.
BatchAugmentation = Callable[[Sequence[Any], Any], Any]


def _float32(raw: Any) -> Any:
    import numpy as np
    import torch

    return torch.from_numpy(np.array(raw, dtype=np.float32))  # a copy: the cache is read-only


@dataclass(frozen=True)
class Modality:
    """One input modality, declared once.

    Identity and shape:
        name: batch key and cache array name (``<name>.npy``).
        channels: C of a row (``(C, h, w)`` image or ``(T, C)`` sequence).
        kind: ``"image"`` or ``"sequence"`` (:data:`KINDS`).
        length: T of a sequence row (None for images).
        rows: ``"frame"`` (N rows) or ``"pair"`` (N-1 rows, the pair t -> t+1).

    Reading and computing (for a frame pair of a KITTI-layout sequence):
        step: the :class:`~egofusion.data.frames.SequenceFrames` step the cache's streamed,
            threaded build runs for it (``"image"``, ``"flow"``, ``"depth"``: the first three);
        compute: or, for any other modality, ``compute(frames, t) -> (row, stats | None)``, run
            frame by frame after the streamed steps.
        prep_flag: the :class:`~egofusion.data.frames.PrepConfig` switch that turns it on
            (``"flow"``, ``"depth"``); None with ``always`` for rgb; plugins are switched on by
            name (``PrepConfig.extra``).
        available: ``available(seq) -> bool``: whether a sequence can give it (depth needs
            ``velodyne/``); ``requires`` names what is missing in the message.
        source_files: ``source_files(seq, n) -> paths`` it reads beyond images and calibration,
            so that their size and mtime enter the cache key.
        key: JSON-able parameters that decide its bytes (a version, say); they enter the cache
            key of any cache holding it (not for the first three, whose keys predate it).

    Caching:
        dtype: numpy dtype of the memory-mapped ``<name>.npy``.
        stats_shape: per-row statistics ``<name>_stats.npy`` (last axis: count, sum, sumsq,
            min, max) for the training-split normalisation; None: none.

    Normalisation (statistics from the training split only, stored in the checkpoint):
        fit_stats: combines the training rows' statistics into JSON-able constants.
        flat_stats: the constants are top-level fields of ``NormStats`` (flow and depth, as
            checkpoints have always held them); otherwise they live in ``NormStats.extra[name]``.
        to_tensor: cached rows -> float tensor (rgb: ``/255``); default a float32 cast.
        normalizer: ``normalizer(norm_stats, **options)`` -> the map applied after augmentation.

    Augmentation (training split only):
        augmentation: ``augmentation(params)`` draws one random transform for one sample (torch
            RNG), a function of the sample's ``(k, *row)`` rows applied to every row of it
            (frames t and t+1) and to every sample of a window, one call each, in order.
        augmentation_batch: optional, ``augmentation_batch(draws, x)``: the draws of a batch,
            one a sample (what ``augmentation`` returned), applied at once to ``x`` of shape
            ``(B, T, k, *row)`` (T: the samples of a window, 1 outside windows; k: the rows of
            a sample), returning the same shape. Its contract: the result equals
            ``draws[b](x[b, t])`` for every ``b`` and ``t = 0 .. T-1`` in turn (a draw holding
            a generator is advanced in that order), to float32 rounding; it draws nothing from
            the torch RNG. The training dataset draws per sample in the loader, then applies
            each batch's draws with it; a modality without it gets ``draws[b]`` per sample
            while the batch is drawn (so a draw made on first use, such as imu's, keeps its
            place in the random stream).
        augmentation_params: default ``params``.

    Encoding:
        encoder_family: one of :data:`ENCODER_FAMILIES` for its kind.
        encoder: a registered encoder name used for its branches when the model's encoder is of
            another family (a sequence modality next to images); None: the model's encoder.
        group: branch of the ``"paper"`` grouping (flow and depth share ``"flow_depth"``);
            None: a branch of its own.
        next_name: a ``rows="frame"`` image that alone carries no motion is served as the pair
            (t, t+1); frame t+1 under this key (rgb: ``"rgb_next"``).
    """

    name: str
    channels: int
    kind: Literal["image", "sequence"] = "image"
    length: int | None = None
    rows: Literal["frame", "pair"] = "frame"
    step: str | None = None
    compute: ComputeFn | None = None
    prep_flag: str | None = None
    always: bool = False
    available: Callable[[Any], bool] | None = None
    requires: str = ""
    source_files: Callable[[Any, int], list[Any]] | None = None
    key: Mapping[str, Any] = field(default_factory=dict)
    dtype: str = "float16"
    stats_shape: tuple[int, ...] | None = None
    fit_stats: FitStatsFn | None = None
    flat_stats: bool = False
    to_tensor: Callable[[Any], Any] = _float32
    normalizer: NormalizerFactory | None = None
    augmentation: AugmentationFactory | None = None
    augmentation_batch: BatchAugmentation | None = None
    augmentation_params: Mapping[str, float] = field(default_factory=dict)
    encoder_family: str = "cnn2d"
    encoder: str | None = None
    group: str | None = None
    next_name: str | None = None

    def __post_init__(self) -> None:
        where = f"modality {self.name!r}"
        if not self.name.isidentifier():
            raise ValueError(f"{where}: the name must be a Python identifier (a batch key)")
        if self.kind not in KINDS:
            raise ValueError(f"{where}: kind={self.kind!r}, expected one of {KINDS}")
        if self.rows not in ROWS:
            raise ValueError(f"{where}: rows={self.rows!r}, expected one of {ROWS}")
        if int(self.channels) < 1:
            raise ValueError(f"{where}: channels={self.channels}, expected >= 1")
        if self.kind == "sequence" and (self.length is None or self.length < 1):
            raise ValueError(f"{where}: a sequence modality declares its length T >= 1")
        if self.encoder_family not in ENCODER_FAMILIES[self.kind]:
            raise ValueError(
                f"{where}: encoder_family={self.encoder_family!r} does not take {self.kind} "
                f"inputs; expected one of {ENCODER_FAMILIES[self.kind]}"
            )
        if (self.step is None) == (self.compute is None):
            raise ValueError(f"{where}: declare exactly one of step (built-in) or compute")
        if (self.stats_shape is None) != (self.fit_stats is None):
            raise ValueError(f"{where}: stats_shape and fit_stats go together")
        if self.augmentation_batch is not None and self.augmentation is None:
            raise ValueError(
                f"{where}: augmentation_batch applies augmentation's draws; declare both"
            )
        if self.next_name is not None and (self.kind != "image" or self.rows != "frame"):
            raise ValueError(f"{where}: next_name is for per-frame images only")
        object.__setattr__(self, "key", dict(self.key))
        object.__setattr__(self, "augmentation_params", dict(self.augmentation_params))

    def row_shape(self, crop_hw: tuple[int, int]) -> tuple[int, ...]:
        """Shape of one cached row: ``(C, h, w)`` for images on a crop of ``crop_hw``, ``(T, C)``."""
        if self.kind == "image":
            return (self.channels, *crop_hw)
        return (self.length, self.channels)

    def n_rows(self, n_frames: int) -> int:
        """Rows of the cached array of a sequence of ``n_frames`` frames."""
        return n_frames if self.rows == "frame" else n_frames - 1

    @property
    def stats_name(self) -> str | None:
        """The cache array of the per-row statistics, or None."""
        return None if self.stats_shape is None else f"{self.name}_stats"

    def enabled(self, config: Any) -> bool:
        """Whether a :class:`~egofusion.data.frames.PrepConfig` computes it."""
        if self.always:
            return True
        if self.prep_flag is not None:
            return bool(getattr(config, self.prep_flag))
        return self.name in tuple(getattr(config, "extra", ()))

    def batch_shape(self) -> str:
        """The batch contract as text, e.g. ``(B, 2, H, W)`` or ``(B, 11, 6)``."""
        if self.kind == "image":
            return f"(B, {self.channels}, H, W)"
        return f"(B, {self.length}, {self.channels})"
