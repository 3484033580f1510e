"""Eigen crop: the fixed 219x1152 window every input is cut to before the network (§3.2).

The fractions are those of the Eigen et al. crop as used on KITTI (top 40.81 % of the height,
left 3.59 % of the width); at full KITTI resolution the box is 219x1152 for both image sizes
(1241x376 and 1226x370). ``scale`` shrinks the box for down-sampled inputs. :func:`crop` works on
anything that slices like an array (also torch tensors), and returns views.

Resampling (``data.image_scale``, or a checkpoint's training crop size): :func:`resample_plan`
decides the size an image is resized to and the crop box in the resized image, so that a model
trained at one resolution sees the same crop size on data of any size (KITTI's 1241x376,
1242x375 and 1226x370); :func:`resize_image` resizes. Numpy and OpenCV only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "EIGEN_HEIGHT",
    "EIGEN_WIDTH",
    "eigen_crop_box",
    "crop",
    "ResamplePlan",
    "resample_plan",
    "resize_image",
]

EIGEN_HEIGHT = 219
EIGEN_WIDTH = 1152
_TOP_FRACTION = 0.40810811
_LEFT_FRACTION = 0.03594771


def eigen_crop_box(
    image_size: tuple[int, int],
    scale: float = 1.0,
    crop_size: tuple[int, int] | None = None,
) -> tuple[int, int, int, int]:
    """``(top, left, height, width)`` of the Eigen crop in an image of ``image_size`` ``(W, H)``.

    ``height = round(219 * scale)``, ``width = round(1152 * scale)`` (or ``crop_size`` ``(w, h)``
    exactly), ``top = int(0.40810811 H)``, ``left = int(0.03594771 W)``; the box is then clamped
    to fit inside the image (first the size, then the corner). KITTI 1241x376 ->
    (153, 44, 219, 1152); 1226x370 -> (151, 44, 219, 1152).
    """
    W, H = (int(s) for s in image_size)
    if W <= 0 or H <= 0 or scale <= 0:
        raise ValueError(
            f"image_size must be positive (W, H) and scale > 0, got {image_size}, {scale}"
        )
    if crop_size is None:
        height, width = int(round(EIGEN_HEIGHT * scale)), int(round(EIGEN_WIDTH * scale))
    else:
        width, height = (int(v) for v in crop_size)
    height = min(max(height, 1), H)
    width = min(max(width, 1), W)
    top = min(int(_TOP_FRACTION * H), H - height)
    left = min(int(_LEFT_FRACTION * W), W - width)
    return top, left, height, width


def crop(array: Any, box: tuple[int, int, int, int], axis: int = -2) -> Any:
    """Cut ``box = (top, left, height, width)`` out of ``array``; returns a view.

    ``axis`` is the height axis and ``axis + 1`` the width axis: the default ``-2`` serves
    ``(H, W)`` and ``(..., C, H, W)``; use ``axis=0`` (or ``-3``) for ``(H, W, C)`` images.
    """
    top, left, height, width = box
    nd = array.ndim
    ax = axis % nd
    if ax + 1 >= nd:
        raise ValueError(
            f"axis {axis} leaves no width axis in an array of shape {tuple(array.shape)}"
        )
    H, W = array.shape[ax], array.shape[ax + 1]
    if top < 0 or left < 0 or top + height > H or left + width > W:
        raise ValueError(f"crop box {box} does not fit an image of {W}x{H} (axis {axis})")
    index = [slice(None)] * nd
    index[ax] = slice(top, top + height)
    index[ax + 1] = slice(left, left + width)
    return array[tuple(index)]


def _round_half_up(x: float) -> int:
    return int(np.floor(x + 0.5))  # Python's round() is half-to-even: 310.5 -> 310


@dataclass(frozen=True)
class ResamplePlan:
    """How one sequence's frames are resampled and cropped.

    ``native_size`` and ``size`` are ``(W, H)`` before and after resizing (equal: no resize);
    ``crop_box`` is ``(top, left, h, w)`` in the resized image; ``sx, sy`` are the actual
    per-axis factors ``size / native_size``, which intrinsics must follow (:meth:`scale_P`).
    """

    native_size: tuple[int, int]
    size: tuple[int, int]
    crop_box: tuple[int, int, int, int]

    @property
    def resized(self) -> bool:
        return self.size != self.native_size

    @property
    def sx(self) -> float:
        return self.size[0] / self.native_size[0]

    @property
    def sy(self) -> float:
        return self.size[1] / self.native_size[1]

    @property
    def crop_size(self) -> tuple[int, int]:
        """``(w, h)`` of the crop."""
        return int(self.crop_box[3]), int(self.crop_box[2])

    def scale_P(self, P: np.ndarray) -> np.ndarray:
        """``(3, 4)`` projection into the resized image from one into the native image.

        Pixel centres sit at integer coordinates (``depth.py``), and a resize by ``s`` maps the
        native pixel centre ``u`` to ``(u + 0.5) s - 0.5`` (OpenCV's ``resize`` does), so
        ``P' = A @ P`` with ``A = [[sx, 0, (sx - 1) / 2], [0, sy, (sy - 1) / 2], [0, 0, 1]]``.
        """
        sx, sy = self.sx, self.sy
        A = np.array([[sx, 0.0, 0.5 * (sx - 1.0)], [0.0, sy, 0.5 * (sy - 1.0)], [0.0, 0.0, 1.0]])
        return A @ np.asarray(P, dtype=np.float64)


def resample_plan(
    image_size: tuple[int, int],
    calib_scale: float = 1.0,
    image_scale: float | None = None,
    target_size: tuple[int, int] | None = None,
) -> ResamplePlan:
    """The resize and crop for frames of ``image_size`` ``(W, H)``.

    - neither given: native size, Eigen crop at ``calib_scale`` (the synthetic worlds' ``S``);
    - ``image_scale=s``: resize to ``round(W s) x round(H s)``, Eigen crop at ``calib_scale * s``
      (KITTI 1241x376 at 0.25 -> 310x94, crop 55x288; 1242x375 -> 311x94, the same crop);
    - ``target_size=(w, h)`` (a trained model's crop size; wins over ``image_scale``): the
      native Eigen box is mapped onto exactly ``w x h``, per axis (``sx = w / 1152``,
      ``sy = h / 219`` at full KITTI size), so the crop is ``w x h`` for any input size.
    """
    W, H = (int(v) for v in image_size)
    if target_size is not None:
        tw, th = (int(v) for v in target_size)
        if tw < 1 or th < 1:
            raise ValueError(f"target_size must be a positive (w, h), got {target_size}")
        _, _, h0, w0 = eigen_crop_box((W, H), calib_scale)
        sx, sy = tw / w0, th / h0
        size = (max(tw, _round_half_up(W * sx)), max(th, _round_half_up(H * sy)))
        return ResamplePlan((W, H), size, eigen_crop_box(size, crop_size=(tw, th)))
    if image_scale is None or image_scale == 1.0:
        return ResamplePlan((W, H), (W, H), eigen_crop_box((W, H), calib_scale))
    if not image_scale > 0:
        raise ValueError(f"image_scale must be > 0 or None, got {image_scale}")
    size = (max(1, _round_half_up(W * image_scale)), max(1, _round_half_up(H * image_scale)))
    return ResamplePlan((W, H), size, eigen_crop_box(size, calib_scale * image_scale))


def resize_image(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an ``(H, W[, C])`` image to ``size`` ``(W', H')``: area averaging when shrinking
    (no aliasing), bilinear when enlarging; the input itself when the size is already right."""
    import cv2

    W, H = (int(v) for v in size)
    if img.shape[1] == W and img.shape[0] == H:
        return img
    shrink = W <= img.shape[1] and H <= img.shape[0]
    return cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
