"""Input degradations as preprocessing sees them: the dataclass the cache keys and applies.

:mod:`egofusion.evaluation.degrade` re-exports everything here and adds the parser of the
``degrade=[...]`` option (the robustness study, Table 4.3). The dataclass lives in the data layer because ``data.cache.PrepConfig`` carries one: the data layer
must not import evaluation code (layers point one way).

Each degradation is a pure function of ``(kind, strength, seed, frame_index)``: the random draws
for frame t come from ``numpy.random.default_rng((seed, kind, t))``, so frame t looks the same
whether it is the first or the second image of a pair, and in every run.

Definitions (``s`` = strength):

==========================  ============================================================
``brightness``              ``img * (1 + s)`` (torchvision's brightness factor ``1 + s``)
``contrast``                ``m + (img - m) * (1 + s)``, ``m`` the image's mean luminance
``brightness_contrast``     brightness, then contrast, both with factor ``1 + s``
``noise``                   additive Gaussian, std ``s * 255`` grey levels, per pixel and channel
``blur``                    ``cv2.GaussianBlur`` with sigma ``s`` pixels (kernel from sigma)
``depth_noise``             Gaussian range noise, std ``s`` metres along each point's ray
==========================  ============================================================

Images are clipped to [0, 255] and rounded back to uint8. Negative ``s`` (> -1) darkens or
flattens for the photometric kinds; the noise and blur kinds need ``s >= 0``.

Numpy and OpenCV only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import cv2
import numpy as np

__all__ = [
    "DegradationKind",
    "KINDS",
    "IMAGE_KINDS",
    "DEPTH_KINDS",
    "DEFAULT_STRENGTHS",
    "Degradation",
]

DegradationKind = Literal[
    "brightness", "contrast", "brightness_contrast", "noise", "blur", "depth_noise"
]
KINDS: tuple[str, ...] = get_args(DegradationKind)
IMAGE_KINDS: frozenset[str] = frozenset(KINDS) - {"depth_noise"}
DEPTH_KINDS: frozenset[str] = frozenset({"depth_noise"})

# Defaults: clearly visible but not destructive (30 % photometric change, noise std 5 % of the
# range ~ 13 grey levels, blur sigma 1.5 px, range noise 0.1 m ~ 5x the HDL-64E's 2 cm spec).
DEFAULT_STRENGTHS: dict[str, float] = {
    "brightness": 0.3,
    "contrast": 0.3,
    "brightness_contrast": 0.3,
    "noise": 0.05,
    "blur": 1.5,
    "depth_noise": 0.1,
}

_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)  # ITU-R 601, as torchvision's grayscale


@dataclass(frozen=True)
class Degradation:
    """One degradation ``kind`` at ``strength`` (see the module table), seeded by ``seed``."""

    kind: DegradationKind
    strength: float
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown degradation {self.kind!r}; valid: {', '.join(KINDS)}")
        s = float(self.strength)
        if not np.isfinite(s):
            raise ValueError(f"{self.kind}: strength must be finite, got {self.strength}")
        if self.kind in ("noise", "blur", "depth_noise") and s < 0:
            raise ValueError(f"{self.kind}: strength must be >= 0, got {s}")
        if self.kind in ("brightness", "contrast", "brightness_contrast") and s <= -1:
            raise ValueError(f"{self.kind}: strength must be > -1 (factor 1 + s > 0), got {s}")
        if int(self.seed) < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        object.__setattr__(self, "strength", s)
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def affects_images(self) -> bool:
        """True for the RGB kinds (flow is then recomputed from the degraded images)."""
        return self.kind in IMAGE_KINDS

    @property
    def affects_depth(self) -> bool:
        """True for ``depth_noise`` (applied to the scan before projection)."""
        return self.kind in DEPTH_KINDS

    @property
    def key(self) -> str:
        """Stable id for cache keys and tables, e.g. ``"blur-1.5-s0"``."""
        return f"{self.kind}-{self.strength:g}-s{self.seed}"

    def _rng(self, frame_index: int) -> np.random.Generator:
        if frame_index < 0:
            raise ValueError(f"frame_index must be >= 0, got {frame_index}")
        # The kind is part of the entropy so "noise" and "depth_noise" with one seed differ.
        return np.random.default_rng((self.seed, KINDS.index(self.kind), int(frame_index)))

    def apply_image(self, img: np.ndarray, frame_index: int) -> np.ndarray:
        """Degrade one ``(H, W, 3)`` uint8 RGB image of frame ``frame_index``; returns uint8.

        Depth kinds return ``img`` itself, unchanged.
        """
        img = np.asarray(img)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"image must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
        if not self.affects_images:
            return img
        s = self.strength
        if self.kind == "blur":
            if s == 0:
                return img.copy()
            return cv2.GaussianBlur(
                img, (0, 0), sigmaX=s, sigmaY=s, borderType=cv2.BORDER_REFLECT_101
            )
        x = img.astype(np.float32)  # (H, W, 3)
        if self.kind in ("brightness", "brightness_contrast"):
            x = np.clip(x * (1.0 + s), 0.0, 255.0)
        if self.kind in ("contrast", "brightness_contrast"):
            mean = float((x @ _LUMA).mean())
            x = mean + (x - mean) * (1.0 + s)
        if self.kind == "noise":
            x = x + self._rng(frame_index).normal(0.0, s * 255.0, size=x.shape).astype(np.float32)
        return np.clip(np.rint(x), 0, 255).astype(np.uint8)

    def apply_scan(self, points: np.ndarray, frame_index: int) -> np.ndarray:
        """Degrade one scan ``(M, 4)`` (or ``(M, 3)``) in the sensor frame; same shape and dtype.

        ``depth_noise`` moves each point along its ray from the sensor origin by a Gaussian
        amount of std ``strength`` m (ranges clipped at 0; reflectance kept). Image kinds
        return ``points`` itself, unchanged.
        """
        pts = np.asarray(points)
        if pts.ndim != 2 or pts.shape[1] not in (3, 4):
            raise ValueError(f"points must be (M, 3) or (M, 4), got {pts.shape}")
        if not self.affects_depth:
            return pts
        out = pts.copy()
        xyz = pts[:, :3].astype(np.float64)  # (M, 3)
        r = np.linalg.norm(xyz, axis=1)  # (M,)
        noise = self._rng(frame_index).normal(0.0, self.strength, size=r.shape)
        gain = np.divide(np.maximum(r + noise, 0.0), r, out=np.ones_like(r), where=r > 0)
        out[:, :3] = (xyz * gain[:, None]).astype(pts.dtype)
        return out
