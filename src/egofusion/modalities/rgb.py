"""rgb: the Eigen-cropped ``image_2`` frame, ``(3, h, w)`` uint8 in the cache (dissertation §3.2).

Read by step 1-2 of the per-frame pipeline (:func:`egofusion.data.frames.image_step`). Served
as ``/255``, then (training only) one :func:`photometric` draw (the ``augment=`` arm's rgb
parameters; by default the dissertation's ColorJitter, brightness, contrast, saturation 0.2),
then ImageNet mean/std. Alone it carries no motion, so it is then served as the pair (frame t
as ``rgb``, frame t+1 as ``rgb_next``), both under the same draw.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from egofusion.modalities.augmentation import (
    DISSERTATION_JITTER,
    check_keys,
    checked_steps,
    coin,
    field_generator,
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
    "color_jitter",
    "photometric",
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


def color_jitter(params: Mapping[str, float]) -> Callable[[Any], Any]:
    """Draw one ColorJitter parameter set (torch RNG) and return a function applying it.

    Uses torchvision's ``ColorJitter.get_params`` so the ranges and the random order of the
    three adjustments are torchvision's; applying one draw to RGB, RGB_next and every frame of a
    window keeps them photometrically consistent (what the motion cue needs).
    """
    import torchvision.transforms.functional as TF
    from torchvision.transforms import ColorJitter

    cj = ColorJitter(
        brightness=params.get("brightness", 0.0),
        contrast=params.get("contrast", 0.0),
        saturation=params.get("saturation", 0.0),
    )
    order, b, c, s, _ = ColorJitter.get_params(cj.brightness, cj.contrast, cj.saturation, None)

    def apply(x):  # (..., 3, H, W) float in [0, 1]
        for fn_id in order.tolist():
            if fn_id == 0 and b is not None:
                x = TF.adjust_brightness(x, b)
            elif fn_id == 1 and c is not None:
                x = TF.adjust_contrast(x, c)
            elif fn_id == 2 and s is not None:
                x = TF.adjust_saturation(x, s)
        return x

    return apply


def _limits(step: str, key: str) -> tuple[float, list[float]]:
    """A range's upper bound and default: noise std in [0, 1] (default off), factors >= 0."""
    return (1.0, [0.0, 0.0]) if step == "noise" else (float("inf"), [1.0, 1.0])


def _steps(params: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The optional steps of ``params``, checked: name -> {p, ranges}; absent or p 0: none."""
    return checked_steps("augment.rgb", params, _STEPS, _limits)


def photometric(params: Mapping[str, Any]) -> Callable[[Any], Any]:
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
    """
    check_keys("augment.rgb", params, PHOTOMETRIC_KEYS)
    steps = _steps(params)
    jitter = {k: params[k] for k in _JITTER_KEYS if params.get(k) is not None}
    base = color_jitter(jitter)  # the dissertation's draw, first and unchanged
    drawn: dict[str, Any] = {}
    for name, step in steps.items():
        if not coin(step["p"]):
            continue
        if name == "gamma_gain":
            lo, hi = step["gain"]
            gains = [uniform(lo, hi) for _ in range(3)]
            drawn[name] = (uniform(*step["gamma"]), uniform(*step["brightness"]), gains)
        elif name == "blur":
            drawn[name] = uniform(*step["sigma"])
        elif name == "noise":
            drawn[name] = (uniform(*step["std"]), field_generator())
        else:
            drawn[name] = True
    if not drawn:
        return base

    def apply(x):  # (k, 3, h, w) float in [0, 1]
        import torch
        import torchvision.transforms.v2.functional as F

        x = base(x)
        if "gamma_gain" in drawn:
            gamma, bright, gains = drawn["gamma_gain"]
            x = F.adjust_gamma(x, gamma)
            x = F.adjust_brightness(x, bright)
            x = (x * torch.tensor(gains, dtype=x.dtype).view(3, 1, 1)).clamp_(0.0, 1.0)
        if "grayscale" in drawn:
            x = F.rgb_to_grayscale(x, num_output_channels=3)
        if "invert" in drawn:
            x = F.invert(x)
        if "blur" in drawn and drawn["blur"] > 0:
            sigma = drawn["blur"]
            h, w = x.shape[-2:]
            size = min(2 * math.ceil(3.0 * sigma) + 1, 2 * (min(h, w) // 2) - 1)
            if size >= 3:  # reflect padding needs the half-kernel inside the image
                x = F.gaussian_blur(x, [size, size], [sigma, sigma]).clamp_(0.0, 1.0)
        if "noise" in drawn:
            std, gen = drawn["noise"]
            noise = torch.randn(x.shape, generator=gen, dtype=x.dtype)
            x = (x + std * noise).clamp_(0.0, 1.0)
        return x

    return apply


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
        augmentation_params=DEFAULT_JITTER,
        encoder_family="cnn2d",
        group="rgb",
        next_name="rgb_next",
    )
)
