"""Eigen crop: the fixed 219x1152 window every input is cut to before the network (§3.2).

The fractions are those of the Eigen et al. crop as used on KITTI (top 40.81 % of the height,
left 3.59 % of the width); at full KITTI resolution the box is 219x1152 for both image sizes
(1241x376 and 1226x370). ``scale`` shrinks the box for down-sampled inputs. Numpy only; works on
anything that slices like an array (also torch tensors), and returns views.
"""

from __future__ import annotations

from typing import Any

__all__ = ["EIGEN_HEIGHT", "EIGEN_WIDTH", "eigen_crop_box", "crop"]

EIGEN_HEIGHT = 219
EIGEN_WIDTH = 1152
_TOP_FRACTION = 0.40810811
_LEFT_FRACTION = 0.03594771


def eigen_crop_box(image_size: tuple[int, int], scale: float = 1.0) -> tuple[int, int, int, int]:
    """``(top, left, height, width)`` of the Eigen crop in an image of ``image_size`` ``(W, H)``.

    ``height = round(219 * scale)``, ``width = round(1152 * scale)``, ``top = int(0.40810811 H)``,
    ``left = int(0.03594771 W)``; the box is then clamped to fit inside the image (first the
    size, then the corner). KITTI 1241x376 -> (153, 44, 219, 1152); 1226x370 -> (151, 44, 219, 1152).
    """
    W, H = (int(s) for s in image_size)
    if W <= 0 or H <= 0 or scale <= 0:
        raise ValueError(
            f"image_size must be positive (W, H) and scale > 0, got {image_size}, {scale}"
        )
    height = min(max(int(round(EIGEN_HEIGHT * scale)), 1), H)
    width = min(max(int(round(EIGEN_WIDTH * scale)), 1), W)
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
