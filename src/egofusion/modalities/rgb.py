"""rgb: the Eigen-cropped ``image_2`` frame, ``(3, h, w)`` uint8 in the cache (dissertation §3.2).

Read by step 1-2 of the per-frame pipeline (:func:`egofusion.data.frames.image_step`). Served
as ``/255``, then (training only) one :func:`photometric` draw (the ``augment=`` arm's rgb
parameters; by default the dissertation's ColorJitter, brightness, contrast, saturation 0.2),
then ImageNet mean/std. Alone it carries no motion, so it is then served as the pair (frame t
as ``rgb``, frame t+1 as ``rgb_next``), both under the same draw. A draw
(:class:`PhotometricDraw`) applies to one sample; :func:`photometric_batch` applies a training
batch's draws at once.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from egofusion.modalities.augmentation import (
    DISSERTATION_JITTER,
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
from egofusion.modalities.registry import register_modality

__all__ = [
    "RGB",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "DEFAULT_JITTER",
    "PHOTOMETRIC_KEYS",
    "JitterDraw",
    "PhotometricDraw",
    "color_jitter",
    "photometric",
    "photometric_batch",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DEFAULT_JITTER = dict(DISSERTATION_JITTER)
_JITTER_KEYS = ("brightness", "contrast", "saturation")
# Each optional step and its keys: ``p`` the chance a sample gets it, ranges ``[low, high]``.
_STEPS: dict[str, tuple[str, ...]] = {
    "gamma_gain": ("p", "gamma", "brightness", "gain"),  # Visual-Selective VIO's colour block
    "grayscale": ("p",),
    "invert": ("p",),
    "blur": ("p", "sigma"),  # Gaussian, sigma in pixels of the cached crop
    "noise": ("p", "std"),  # additive Gaussian, std on the [0, 1] scale (std * 255 grey levels)
}
#: Every key :func:`photometric` takes.
PHOTOMETRIC_KEYS: tuple[str, ...] = (*_JITTER_KEYS, *_STEPS)


@functools.lru_cache(maxsize=64)
def _jitter_ranges(values: tuple[Any, ...]) -> tuple[Any, Any, Any]:
    """torchvision's checked ``[min, max]`` factor ranges (None: off) of brightness, contrast and
    saturation strengths (a number or a pair each), built once per parameter set."""
    from torchvision.transforms import ColorJitter

    b, c, s = (list(v) if isinstance(v, tuple) else v for v in values)
    cj = ColorJitter(brightness=b, contrast=c, saturation=s)
    return cj.brightness, cj.contrast, cj.saturation


def _hashable(value: Any) -> Any:
    """A strength or a ``[min, max]`` range (any sequence) as a cache key."""
    return tuple(value) if isinstance(value, Sequence) and not isinstance(value, str) else value


@dataclass(frozen=True, eq=False)
class JitterDraw:
    """One ColorJitter draw: torchvision's random order (``order``: ids 0 brightness, 1 contrast,
    2 saturation, 3 hue, which is never drawn) and the three factors (None: off)."""

    order: tuple[int, ...]
    brightness: float | None
    contrast: float | None
    saturation: float | None

    def factor(self, fn_id: int) -> float | None:
        return (self.brightness, self.contrast, self.saturation, None)[fn_id]

    def __call__(self, x: Any) -> Any:  # (..., 3, H, W) float in [0, 1]
        import torchvision.transforms.functional as TF

        for fn_id in self.order:
            if fn_id == 0 and self.brightness is not None:
                x = TF.adjust_brightness(x, self.brightness)
            elif fn_id == 1 and self.contrast is not None:
                x = TF.adjust_contrast(x, self.contrast)
            elif fn_id == 2 and self.saturation is not None:
                x = TF.adjust_saturation(x, self.saturation)
        return x


def color_jitter(params: Mapping[str, float]) -> JitterDraw:
    """Draw one ColorJitter parameter set (torch RNG): a function applying it to one sample.

    Uses torchvision's ``ColorJitter.get_params`` so the ranges and the random order of the
    three adjustments are torchvision's; applying one draw to RGB, RGB_next and every frame of a
    window keeps them photometrically consistent (what the motion cue needs).
    """
    from torchvision.transforms import ColorJitter

    key = tuple(_hashable(params.get(k, 0.0)) for k in _JITTER_KEYS)
    order, b, c, s, _ = ColorJitter.get_params(*_jitter_ranges(key), None)
    return JitterDraw(tuple(order.tolist()), b, c, s)


def _limits(step: str, key: str) -> tuple[float, list[float]]:
    """A range's upper bound and default: noise std in [0, 1] (default off), factors >= 0."""
    return (1.0, [0.0, 0.0]) if step == "noise" else (float("inf"), [1.0, 1.0])


def _checked(params: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """``params`` checked: the ColorJitter strengths given, and the optional steps (name ->
    {p, ranges}; absent or p 0: none)."""
    check_keys("augment.rgb", params, PHOTOMETRIC_KEYS)
    steps = checked_steps("augment.rgb", params, _STEPS, _limits)
    return {k: params[k] for k in _JITTER_KEYS if params.get(k) is not None}, steps


def _blur_size(sigma: float, hw: tuple[int, int]) -> int:
    """Kernel size ``2 ceil(3 sigma) + 1``, at most the largest odd size whose reflect padding
    stays inside the image; below 3 (or sigma 0) there is no blur."""
    if sigma <= 0:
        return 0
    return min(2 * math.ceil(3.0 * sigma) + 1, 2 * (min(hw) // 2) - 1)


@dataclass(frozen=True, eq=False)
class PhotometricDraw:
    """One :func:`photometric` draw: the ColorJitter, then the optional steps the draw took
    (None or False: not taken). ``noise`` holds the std and the generator of its fields."""

    jitter: JitterDraw
    gamma_gain: tuple[float, float, tuple[float, float, float]] | None = None
    grayscale: bool = False
    invert: bool = False
    blur: float | None = None
    noise: tuple[float, Any] | None = None

    def __call__(self, x: Any) -> Any:  # (k, 3, h, w) float in [0, 1]
        import torch
        import torchvision.transforms.v2.functional as F

        x = self.jitter(x)
        if self.gamma_gain is not None:
            gamma, bright, gains = self.gamma_gain
            x = F.adjust_gamma(x, gamma)
            x = F.adjust_brightness(x, bright)
            x = (x * torch.tensor(gains, dtype=x.dtype).view(3, 1, 1)).clamp_(0.0, 1.0)
        if self.grayscale:
            x = F.rgb_to_grayscale(x, num_output_channels=3)
        if self.invert:
            x = F.invert(x)
        if self.blur is not None:
            size = _blur_size(self.blur, x.shape[-2:])
            if size >= 3:  # reflect padding needs the half-kernel inside the image
                sigma = [self.blur, self.blur]
                x = F.gaussian_blur(x, [size, size], sigma).clamp_(0.0, 1.0)
        if self.noise is not None:
            std, gen = self.noise
            noise = torch.randn(x.shape, generator=gen, dtype=x.dtype)
            x = (x + std * noise).clamp_(0.0, 1.0)
        return x


def photometric(params: Mapping[str, Any]) -> PhotometricDraw:
    """One photometric draw for RGB (torch RNG), a function of ``(k, 3, h, w)`` in ``[0, 1]``.

    ``params`` (the ``augment=`` arm's ``rgb``), in the order applied:

    - ``brightness``, ``contrast``, ``saturation``: torchvision's ColorJitter
      (:func:`color_jitter`; a strength ``s`` or a ``[min, max]`` factor range). No hue:
      DPVO's hue jitter costs an RGB -> HSV round trip per frame, and no degradation of
      Table 4.3 shifts hue.
    - ``gamma_gain: {p, gamma, brightness, gain}``: with chance ``p``, ``x ** gamma``, times
      ``brightness``, times a gain per channel, each uniform in its range (Visual-Selective VIO's
      colour augmentation, after Monodepth's).
    - ``grayscale: {p}``, ``invert: {p}``: luma to all three channels; ``1 - x`` (DPVO).
    - ``blur: {p, sigma}``: Gaussian blur, sigma in pixels, kernel ``2 ceil(3 sigma) + 1``.
    - ``noise: {p, std}``: additive Gaussian noise of one std for the draw, an independent
      field per frame (as evaluation/degrade.py's noise), then clipped to ``[0, 1]``.

    The ColorJitter is drawn first and exactly as :func:`color_jitter` draws it, and a step that
    ``params`` leaves out draws nothing: the ``dissertation`` arm's draws (and so its runs) are
    the ones before the other steps existed. Every step is one draw for the sample, shared by
    frames t and t+1 and by every sample of a window (noise: its strength).
    :func:`photometric_batch` applies the draws of a batch at once.
    """
    jitter, steps = checked_once("augment.rgb", params, _checked)
    base = color_jitter(jitter)  # the dissertation's draw, first and unchanged
    drawn: dict[str, Any] = {}
    for name, step in steps.items():
        if not coin(step["p"]):
            continue
        if name == "gamma_gain":
            lo, hi = step["gain"]
            gains = tuple(uniform(lo, hi) for _ in range(3))
            drawn[name] = (uniform(*step["gamma"]), uniform(*step["brightness"]), gains)
        elif name == "blur":
            drawn[name] = uniform(*step["sigma"])
        elif name == "noise":
            drawn[name] = (uniform(*step["std"]), field_generator())
        else:
            drawn[name] = True
    return PhotometricDraw(base, **drawn)


# --------------------------------------------------------------------------- batched apply


def _jitter_batch(draws: Sequence[JitterDraw], x: Any) -> Any:
    """Each draw's ColorJitter on its sample of ``x (n, ..., 3, h, w)``, a new tensor.

    torchvision's three adjustments are one blend, ``clamp(f x + (1 - f) y, 0, 1)``, with
    ``y`` zero (brightness), the mean of the frame's grey image (contrast) or the grey image
    (saturation). So each of the three positions of the random order (hue, never drawn,
    dropped) is one blend for the whole batch, each sample with its own adjustment there, ``f``
    and ``y``; a sample whose adjustment is off gets ``f = 1``, which gives ``x`` back exactly.
    Elementwise these are torchvision's float32 operations in torchvision's order (``1 - f``
    formed in double and rounded to float32, as the scalar product rounds it; the contrast mean
    reduces each frame's ``(1, h, w)`` grey image, as for one sample; the terms added for the
    other adjustment are exact zeros), so the result is bitwise the per-sample one.
    """
    import torch
    import torchvision.transforms.functional as TF

    orders = [[fn_id for fn_id in d.order if fn_id != 3] for d in draws]
    y = x
    for pos in range(3):
        ops = [o[pos] for o in orders]
        factors = [d.factor(op) for d, op in zip(draws, ops, strict=True)]
        factors = [1.0 if f is None else f for f in factors]
        if all(f == 1.0 for f in factors):
            continue
        # (1 - f) for the samples blending with the grey image, for those blending with its
        # mean, 0 elsewhere: one of the two terms of ``other`` is an exact zero for a sample.
        grey_g = [1.0 - f if op == 2 else 0.0 for op, f in zip(ops, factors, strict=True)]
        mean_g = [1.0 - f if op == 1 else 0.0 for op, f in zip(ops, factors, strict=True)]
        other = None
        if any(grey_g) or any(mean_g):
            grey = TF.rgb_to_grayscale(y)  # (n, ..., 1, h, w)
            other = per_sample(grey_g, grey) * grey
            if any(mean_g):
                mean = torch.mean(grey, dim=(-3, -2, -1), keepdim=True)
                other = other + per_sample(mean_g, mean) * mean
        f = per_sample(factors, y)
        y = y * f if y is x else y.mul_(f)
        if other is not None:
            y.add_(other)
        y.clamp_(0.0, 1.0)
    return y


def _blur_batch(x: Any, sigmas: list[float]) -> Any:
    """Gaussian blur of ``x (n, ..., 3, h, w)`` with one sigma a sample, as a separable grouped
    convolution: each sample's 1-D kernel (torchvision's ``exp(-d^2 / 2 sigma^2)``, normalised,
    ``2 ceil(3 sigma) + 1`` taps) zero-padded to the widest, along the width and then the
    height, each after reflect padding of that axis by the widest half (a sample's taps reach
    only its own half, where reflect padding is the same; reflect padding and the Gaussian both
    separate by axis, so this is torchvision's 2-D padding and kernel)."""
    import torch
    import torch.nn.functional as nnf

    h, w = x.shape[-2:]
    halves = [_blur_size(s, (h, w)) // 2 for s in sigmas]
    half = max(halves)
    d = torch.arange(-half, half + 1, dtype=x.dtype)  # (K,) tap offsets in pixels
    taps = torch.exp(-0.5 * (d / torch.tensor(sigmas, dtype=x.dtype).view(-1, 1)) ** 2)
    taps = torch.where(d.abs() <= torch.tensor(halves).view(-1, 1), taps, 0.0)  # (n, K)
    taps = taps / taps.sum(1, keepdim=True)
    groups = x.numel() // (h * w)  # n * T * k * 3 planes, each with its sample's kernel
    kernel = taps.repeat_interleave(groups // len(sigmas), 0)  # (groups, K)
    y = nnf.pad(x.reshape(1, groups, h, w), (half, half, 0, 0), mode="reflect")
    y = nnf.conv2d(y, kernel.view(groups, 1, 1, -1), groups=groups)  # along the width
    y = nnf.pad(y, (0, 0, half, half), mode="reflect")
    y = nnf.conv2d(y, kernel.view(groups, 1, -1, 1), groups=groups)  # along the height
    return y.reshape(x.shape).clamp_(0.0, 1.0)


def photometric_batch(draws: Sequence[Any], x: Any) -> Any:
    """The :func:`photometric` (or :func:`color_jitter`) draws of a batch, one a sample, applied
    to ``x (B, T, k, 3, h, w)`` in ``[0, 1]`` at once: draw ``b`` on every ``x[b, t]`` as
    ``draws[b](x[b, t])`` for ``t = 0 .. T-1`` would apply it.

    Bitwise the per-sample result for every step but the blur: factors become ``(B, 1, ...)``
    tensors of the same float32 values, a step taken by some samples runs on those samples
    (:func:`~egofusion.modalities.augmentation.on_samples`), and noise fields come from each
    draw's generator in the same order and shapes (one ``(k, 3, h, w)`` field per ``t``). The
    blur is one separable convolution for the batch where torchvision convolves each sample
    with the 2-D kernel: equal to float32 rounding (about 1e-7).
    """
    import torch
    import torchvision.transforms.v2.functional as F

    full = [d if isinstance(d, PhotometricDraw) else PhotometricDraw(d) for d in draws]
    y = _jitter_batch([d.jitter for d in full], x)
    hw = tuple(x.shape[-2:])
    steps = {
        "gamma_gain": [b for b, d in enumerate(full) if d.gamma_gain is not None],
        "grayscale": [b for b, d in enumerate(full) if d.grayscale],
        "invert": [b for b, d in enumerate(full) if d.invert],
        "blur": [
            b for b, d in enumerate(full) if d.blur is not None and _blur_size(d.blur, hw) >= 3
        ],
        "noise": [b for b, d in enumerate(full) if d.noise is not None],
    }
    if y is x and any(steps.values()):
        y = x.clone()  # the steps write into their samples: never into the caller's tensor

    def gamma_gain(xs):
        gg = [full[b].gamma_gain for b in steps["gamma_gain"]]
        # pow with each draw's float gamma on each (k, 3, h, w), as the draw applies it: pow
        # is not correctly rounded, and a tensor exponent (or another split across threads)
        # takes other vector paths, which differ in the last bit
        xs = torch.stack(
            [
                torch.stack([row.pow(g[0]) for row in sample])
                for g, sample in zip(gg, xs, strict=True)
            ]
        )
        xs = (xs * per_sample([g[1] for g in gg], xs)).clamp_(0.0, 1.0)
        gains = torch.tensor([g[2] for g in gg], dtype=xs.dtype)  # (n, 3)
        return (xs * gains.view(len(gg), *(1,) * (xs.ndim - 4), 3, 1, 1)).clamp_(0.0, 1.0)

    def noise(xs):
        row = xs.shape[2:]  # (k, 3, h, w): one field for each t, as draw(x[b, t]) draws it
        gens = [full[b].noise[1] for b in steps["noise"]]
        fields = [
            torch.stack([torch.randn(row, generator=g, dtype=xs.dtype) for _ in range(xs.shape[1])])
            for g in gens
        ]
        std = per_sample([full[b].noise[0] for b in steps["noise"]], xs)
        return (xs + std * torch.stack(fields)).clamp_(0.0, 1.0)

    apply = {
        "gamma_gain": gamma_gain,
        # torchvision expands the grey plane to three channels: a copy, for the writes after it
        "grayscale": lambda xs: F.rgb_to_grayscale(xs, num_output_channels=3).contiguous(),
        "invert": F.invert,
        "blur": lambda xs: _blur_batch(xs, [full[b].blur for b in steps["blur"]]),
        "noise": noise,
    }
    for name, rows in steps.items():  # the order of PhotometricDraw.__call__
        y = on_samples(y, rows, apply[name], inplace=True)
    return y


def _to_unit(raw: Any) -> Any:
    import numpy as np
    import torch

    return torch.from_numpy(np.array(raw)).float().div_(255.0)  # (k, 3, h, w) in [0, 1]


def _normalizer(norm_stats: Any, **options: Any) -> Callable[[Any], Any]:
    import torch

    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return lambda x: (x - mean) / std


RGB = register_modality(
    Modality(
        name="rgb",
        channels=3,
        kind="image",
        rows="frame",
        step="image",
        always=True,
        dtype="uint8",
        to_tensor=_to_unit,
        normalizer=_normalizer,
        augmentation=photometric,
        augmentation_batch=photometric_batch,
        augmentation_params=DEFAULT_JITTER,
        encoder_family="cnn2d",
        group="rgb",
        next_name="rgb_next",
    )
)
