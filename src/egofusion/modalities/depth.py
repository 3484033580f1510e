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
:func:`depth_augmentation_batch` applies a training batch's draws at once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from egofusion.modalities.augmentation import (
    check_keys,
    checked_once,
    checked_steps,
    coin,
    field_generator,
    on_samples,
    per_sample,
    uniform,
)
from egofusion.modalities.base import Modality
from egofusion.modalities.flow import mean_std
from egofusion.modalities.registry import register_modality

__all__ = [
    "DEPTH",
    "DEPTH_INVALID",
    "DEPTH_AUGMENT_KEYS",
    "DepthDraw",
    "fit_depth_stats",
    "depth_augmentation",
    "depth_augmentation_batch",
]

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


def _checked(params: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The steps of ``params``, checked: name -> {p, ranges}; absent or p 0: none."""
    check_keys("augment.depth", params, DEPTH_AUGMENT_KEYS)
    return checked_steps(
        "augment.depth",
        params,
        DEPTH_AUGMENT_KEYS,
        lambda step, key: (1.0 if key == "share" else 1e3, [0.0, 0.0]),
    )


@dataclass(frozen=True, eq=False)
class DepthDraw:
    """One :func:`depth_augmentation` draw: the dropout share and the noise ``(std, per_metre)``
    it took (None: not taken), and the generator of its masks and fields (None: nothing drawn)."""

    dropout: float | None = None
    noise: tuple[float, float] | None = None
    gen: Any = None

    def fields(self, shape: tuple[int, ...], dtype: Any) -> tuple[Any, Any]:
        """The next ``(uniform, normal)`` fields of ``shape`` (None where a step is not taken):
        one application's, the dropout field first (the uniform one in float32, as it always
        was drawn)."""
        import torch

        u = None if self.dropout is None else torch.rand(shape, generator=self.gen)
        n = None if self.noise is None else torch.randn(shape, generator=self.gen, dtype=dtype)
        return u, n

    def __call__(self, d: Any) -> Any:  # (k, 1, h, w) metres
        import torch

        if self.gen is None:
            return d
        u, n = self.fields(tuple(d.shape), d.dtype)
        valid = d > 0
        if u is not None:
            valid = valid & (u >= self.dropout)
        if n is not None:
            std, per_metre = self.noise
            sigma = std + per_metre * d
            d = (d + sigma * n).clamp(min=_MIN_RANGE)
        return torch.where(valid, d, torch.zeros_like(d))


def depth_augmentation(params: Mapping[str, Any]) -> DepthDraw:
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
    :func:`depth_augmentation_batch` applies the draws of a batch at once.
    """
    steps = checked_once("augment.depth", params, _checked)
    drawn: dict[str, Any] = {}
    for name, step in steps.items():
        if coin(step["p"]):
            drawn[name] = [uniform(*step[k]) for k in DEPTH_AUGMENT_KEYS[name][1:]]
    if not drawn:
        return DepthDraw()
    (share,) = drawn.get("dropout", [None])
    noise = tuple(drawn["noise"]) if "noise" in drawn else None
    return DepthDraw(dropout=share, noise=noise, gen=field_generator())


def depth_augmentation_batch(draws: Sequence[DepthDraw], d: Any) -> Any:
    """The :func:`depth_augmentation` draws of a batch, one a sample, applied to
    ``d (B, T, k, 1, h, w)`` metres at once, bitwise as ``draws[b](d[b, t])`` for
    ``t = 0 .. T-1``: each draw's fields come from its generator in the same order and shapes,
    shares and stds become ``(n, 1, ...)`` tensors of the same float32 values."""
    import torch

    rows = [b for b, dr in enumerate(draws) if dr.gen is not None]
    if not rows:
        return d
    sub = [draws[b] for b in rows]

    def apply(x):  # (n, T, k, 1, h, w)
        shape = tuple(x.shape[2:])
        u_rows, n_rows = [], []
        for dr in sub:
            u_t, n_t = [], []
            for _ in range(x.shape[1]):
                u, n = dr.fields(shape, x.dtype)
                u_t.append(torch.zeros(shape) if u is None else u)  # 0 >= share 0: kept
                n_t.append(torch.zeros(shape, dtype=x.dtype) if n is None else n)
            u_rows.append(torch.stack(u_t))
            n_rows.append(torch.stack(n_t))
        valid = (x > 0) & (torch.stack(u_rows) >= per_sample([dr.dropout or 0.0 for dr in sub], x))
        noisy = [b for b, dr in enumerate(sub) if dr.noise is not None]
        if noisy:
            std = per_sample([dr.noise[0] if dr.noise else 0.0 for dr in sub], x)
            per_metre = per_sample([dr.noise[1] if dr.noise else 0.0 for dr in sub], x)
            sigma = std + per_metre * x
            moved = (x + sigma * torch.stack(n_rows)).clamp(min=_MIN_RANGE)
            has = torch.zeros(len(sub), dtype=torch.bool)
            has[noisy] = True
            x = torch.where(has.view(-1, *(1,) * (x.ndim - 1)), moved, x)
        return torch.where(valid, x, torch.zeros_like(x))

    return on_samples(d, rows, apply)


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
        augmentation_batch=depth_augmentation_batch,
        encoder_family="cnn2d",
        group="flow_depth",
    )
)
