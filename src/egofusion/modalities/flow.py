"""flow: optical flow t -> t+1 on the Eigen crop, ``(2, h, w)`` float16 pixels in the cache.

Computed by step 3 of the per-frame pipeline (:func:`egofusion.data.frames.flow_step`: DIS,
Farneback or RAFT on the full resampled frames, then cropped). Normalised per axis: min-max with
the training split's min/max, then standardised with the mean/std of the min-maxed training
values; both steps are dataset-wide constants, so the composition is one affine map
``a * u + b`` (``NormStats.flow_affine``).

Augmentation (training only, the ``augment=strong`` arm; none by default):
:func:`flow_augmentation` adds noise to the cached flow. The flow is precomputed once (DIS) from
the clean frames, so an RGB augmentation does not reach it; recomputing it per sample from the
augmented pair would cost a DIS run per training sample in the loader's process and would see
crops where the cache saw full frames (benchmarks/bench_augment.py times it). Flow noise
stands in for the flow errors degraded images cause. :func:`flow_augmentation_batch` applies a
training batch's draws at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from egofusion.modalities.augmentation import (
    check_keys,
    check_p,
    check_range,
    checked_once,
    coin,
    field_generator,
    on_samples,
    per_sample,
    uniform,
)
from egofusion.modalities.base import Modality
from egofusion.modalities.registry import register_modality

__all__ = [
    "FLOW",
    "FLOW_AUGMENT_KEYS",
    "FlowDraw",
    "fit_flow_stats",
    "mean_std",
    "flow_augmentation",
    "flow_augmentation_batch",
]

#: Keys of :func:`flow_augmentation`: step -> its keys.
FLOW_AUGMENT_KEYS: dict[str, tuple[str, ...]] = {"noise": ("p", "std")}


def mean_std(count: float, s: float, ss: float) -> tuple[float, float]:
    """Mean and standard deviation from a count, a sum and a sum of squares."""
    if count <= 0:
        return 0.0, 1.0
    mean = s / count
    var = max(ss / count - mean * mean, 0.0)
    return mean, math.sqrt(var)


def fit_flow_stats(rows: np.ndarray, image_size: tuple[int, int]) -> dict[str, Any]:
    """``(K, 2, 5)`` per-pair, per-axis statistics -> ``NormStats`` flow fields."""
    f = rows  # (K, 2, 5): count, sum, sumsq, min, max
    lo, hi = f[:, :, 3].min(0), f[:, :, 4].max(0)
    mm_mean, mm_std = [], []
    for a in range(2):
        mean, std = mean_std(f[:, a, 0].sum(), f[:, a, 1].sum(), f[:, a, 2].sum())
        rng = hi[a] - lo[a] if hi[a] > lo[a] else 1.0
        mm_mean.append((mean - lo[a]) / rng)
        mm_std.append(std / rng)
    return dict(
        flow_min=tuple(float(v) for v in lo),
        flow_max=tuple(float(v) for v in hi),
        flow_mean_mm=tuple(float(v) for v in mm_mean),
        flow_std_mm=tuple(float(v) for v in mm_std),
    )


def _normalizer(norm_stats: Any, **options: Any) -> Callable[[Any], Any]:
    import torch

    a, b = (torch.from_numpy(v).view(2, 1, 1) for v in norm_stats.flow_affine)
    return lambda f: f * a + b


@dataclass(frozen=True, eq=False)
class FlowDraw:
    """One :func:`flow_augmentation` draw: the noise std and its generator (None: no noise)."""

    std: float | None = None
    gen: Any = None

    def field(self, shape: tuple[int, ...], dtype: Any) -> Any:
        """The next noise field of ``shape`` (one application's)."""
        import torch

        return torch.randn(shape, generator=self.gen, dtype=dtype)

    def __call__(self, f: Any) -> Any:  # (k, 2, h, w) pixels
        if self.gen is None:
            return f
        return f + self.std * self.field(tuple(f.shape), f.dtype)


def flow_augmentation(params: Mapping[str, Any]) -> FlowDraw:
    """One flow draw (torch RNG), a function of ``(k, 2, h, w)`` flow in pixels.

    ``params`` (the ``augment=`` arm's ``flow``; ``{}`` draws nothing and changes nothing):
    ``noise: {p, std}``: with chance ``p``, additive Gaussian noise of standard deviation
    ``std`` pixels (uniform in its range, one value for the draw), independent per pixel and
    axis, a new field per pair of a window. No scaling or shifting of the flow as a whole: that
    would change the motion the target says. :func:`flow_augmentation_batch` applies the draws
    of a batch at once.
    """
    noise = checked_once("augment.flow", params, _checked)
    if noise is None:
        return FlowDraw()
    p, (lo, hi) = noise
    if p == 0 or not coin(p):
        return FlowDraw()
    std = uniform(lo, hi)
    return FlowDraw(std, field_generator())


def _checked(params: Mapping[str, Any]) -> tuple[float, tuple[float, float]] | None:
    """``params`` checked: the noise step's ``(p, (low, high))``, or None without one."""
    check_keys("augment.flow", params, FLOW_AUGMENT_KEYS)
    node = params.get("noise")
    if node is None:
        return None
    if not isinstance(node, Mapping):
        raise ValueError(f"augment.flow.noise={node!r}: expected a mapping of [p, std]")
    check_keys("augment.flow.noise", node, FLOW_AUGMENT_KEYS["noise"])
    p = check_p("augment.flow.noise.p", node.get("p", 1.0))
    return p, check_range("augment.flow.noise.std", node.get("std", [0.0, 0.0]), 0.0, 1e3)


def flow_augmentation_batch(draws: Sequence[FlowDraw], f: Any) -> Any:
    """The :func:`flow_augmentation` draws of a batch, one a sample, applied to
    ``f (B, T, k, 2, h, w)`` pixels at once, bitwise as ``draws[b](f[b, t])`` for
    ``t = 0 .. T-1`` (the fields from each draw's generator in the same order and shapes)."""
    import torch

    rows = [b for b, dr in enumerate(draws) if dr.gen is not None]

    def apply(x):  # (n, T, k, 2, h, w)
        shape = tuple(x.shape[2:])
        fields = [torch.stack([draws[b].field(shape, x.dtype) for _ in range(x.shape[1])])
                  for b in rows]  # fmt: skip
        return x + per_sample([draws[b].std for b in rows], x) * torch.stack(fields)

    return on_samples(f, rows, apply)


FLOW = register_modality(
    Modality(
        name="flow",
        channels=2,
        kind="image",
        rows="pair",
        step="flow",
        prep_flag="flow",
        dtype="float16",
        stats_shape=(2, 5),
        fit_stats=fit_flow_stats,
        flat_stats=True,
        normalizer=_normalizer,
        augmentation=flow_augmentation,
        augmentation_batch=flow_augmentation_batch,
        encoder_family="cnn2d",
        group="flow_depth",
    )
)
