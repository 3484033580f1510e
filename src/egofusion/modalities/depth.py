"""depth: LiDAR depth of frame t on the Eigen crop, ``(1, h, w)`` float16 metres, 0 = no return.

Computed by step 4 of the per-frame pipeline (:func:`egofusion.data.frames.depth_step`: the scan
projected with the scaled, crop-shifted P2 and a z-buffer); needs ``velodyne/`` (KITTI 03 has
none). Normalised over valid (non-zero) training pixels: min-max, then standardised with the
mean/std of the min-maxed values, one affine map (``NormStats.depth_affine``).
``depth_invalid="affine"`` (default) maps every pixel with it, so "no return" lands at
``NormStats.depth_invalid_value``, below every valid return; ``"zero"`` sets no-return pixels
to 0 after standardising (the mean valid depth, where they cannot be told from returns).

Augmentation (training only, the ``augment=strong`` arm; none by default):
:func:`depth_augmentation` drops a share of the valid returns and adds range noise, on metres
before normalisation; a pixel without a return stays without one.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from egofusion.modalities.augmentation import (
    check_keys,
    checked_steps,
    coin,
    field_generator,
    uniform,
)
from egofusion.modalities.base import Modality
from egofusion.modalities.flow import mean_std
from egofusion.modalities.registry import register_modality

__all__ = ["DEPTH", "DEPTH_INVALID", "DEPTH_AUGMENT_KEYS", "fit_depth_stats", "depth_augmentation"]

DEPTH_INVALID = ("affine", "zero")
#: Keys of :func:`depth_augmentation`: step -> its keys.
DEPTH_AUGMENT_KEYS: dict[str, tuple[str, ...]] = {
    "dropout": ("p", "share"),
    "noise": ("p", "std", "per_metre"),
}
#: The nearest a noisy return may come (m): noise never turns a return into "no return" (0).
_MIN_RANGE = 0.01


def fit_depth_stats(rows: np.ndarray, image_size: tuple[int, int]) -> dict[str, Any]:
    """``(K, 5)`` per-frame statistics over valid pixels -> ``NormStats`` depth fields."""
    d = rows  # (K, 5)
    count = d[:, 0].sum()
    if count <= 0:
        return {}
    lo, hi = float(d[:, 3].min()), float(d[:, 4].max())
    mean, std = mean_std(count, d[:, 1].sum(), d[:, 2].sum())
    rng = hi - lo if hi > lo else 1.0
    w, h = image_size
    return dict(
        depth_min=lo,
        depth_max=hi,
        depth_mean_mm=(mean - lo) / rng,
        depth_std_mm=std / rng,
        depth_valid_fraction=float(count / (len(d) * w * h)),
    )


def _normalizer(norm_stats: Any, depth_invalid: str = "affine", **options: Any) -> Callable:
    import torch

    if depth_invalid not in DEPTH_INVALID:
        raise ValueError(f"depth_invalid={depth_invalid!r}: expected 'affine' or 'zero'")
    a, b = norm_stats.depth_affine

    def normalize(d):
        z = d * a + b
        if depth_invalid == "zero":
            z = torch.where(d > 0, z, torch.zeros_like(z))
        return z

    return normalize


def depth_augmentation(params: Mapping[str, Any]) -> Callable[[Any], Any]:
    """One depth draw (torch RNG), a function of ``(k, 1, h, w)`` metres, 0 = no return.

    ``params`` (the ``augment=`` arm's ``depth``; ``{}`` draws nothing and changes nothing):

    - ``dropout: {p, share}``: with chance ``p``, each valid return is dropped (set to 0, "no
      return") with probability ``share`` (uniform in its range, one value for the draw): fewer
      beams, absorbed or specular returns, a sparser sensor than the one trained on.
    - ``noise: {p, std, per_metre}``: with chance ``p``, Gaussian noise of standard deviation
      ``std + per_metre * d`` metres on every kept return at depth ``d`` (both uniform in their
      ranges): ``std`` covers the robustness study's ``depth_noise`` (a constant std along the
      ray), ``per_metre`` the error that grows with range (beam divergence and mixed edge
      returns widen the footprint linearly with range). Returns stay at least 1 cm away.

    Pixels without a return are never touched, so dropout and noise invent no return. Masks and
    noise come from one generator per draw: each frame of a window gets its own field.
    """
    check_keys("augment.depth", params, DEPTH_AUGMENT_KEYS)
    steps = checked_steps(
        "augment.depth",
        params,
        DEPTH_AUGMENT_KEYS,
        lambda step, key: (1.0 if key == "share" else 1e3, [0.0, 0.0]),
    )
    drawn: dict[str, Any] = {}
    for name, step in steps.items():
        if coin(step["p"]):
            drawn[name] = [uniform(*step[k]) for k in DEPTH_AUGMENT_KEYS[name][1:]]
    if not drawn:
        return lambda d: d
    gen = field_generator()

    def apply(d):  # (k, 1, h, w) metres
        import torch

        valid = d > 0
        if "dropout" in drawn:
            (share,) = drawn["dropout"]
            keep = torch.rand(d.shape, generator=gen) >= share
            valid = valid & keep
        if "noise" in drawn:
            std, per_metre = drawn["noise"]
            sigma = std + per_metre * d
            noisy = d + sigma * torch.randn(d.shape, generator=gen, dtype=d.dtype)
            d = noisy.clamp(min=_MIN_RANGE)
        return torch.where(valid, d, torch.zeros_like(d))

    return apply


DEPTH = register_modality(
    Modality(
        name="depth",
        channels=1,
        kind="image",
        rows="frame",
        step="depth",
        prep_flag="depth",
        available=lambda seq: bool(seq.has_velodyne),
        requires="velodyne/ folder",
        source_files=lambda seq, n: [] if seq.scan_paths is None else list(seq.scan_paths[:n]),
        dtype="float16",
        stats_shape=(5,),
        fit_stats=fit_depth_stats,
        flat_stats=True,
        normalizer=_normalizer,
        augmentation=depth_augmentation,
        encoder_family="cnn2d",
        group="flow_depth",
    )
)
