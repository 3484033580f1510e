"""Optical flow between consecutive frames t -> t+1, the temporal modality (§3.2, Fig. 3.3b).

The dissertation used a pre-trained RAFT; on CPU the platform defaults to OpenCV's DIS, which
is orders of magnitude faster (REFERENCE.md: medium ~50 ms on a 1241x376 pair, 2 cores).
Methods: ``dis`` (presets ultrafast | fast | medium), ``farneback``, ``raft_small``,
``raft_large``. Flow is ``(H, W, 2)`` float32 in pixels, ``u`` right and ``v`` down, such that
``img1[y, x] ~ img2[y + v, x + u]``.

Nothing here downloads: RAFT weights are read from a local file (``raft_weights`` or the torch
hub cache where torchvision would put them), else :class:`FlowWeightsMissing` says how to get
them. torch is imported only for RAFT, so the cv2 methods keep this module numpy/cv2 only.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

__all__ = [
    "FLOW_METHODS",
    "DIS_PRESETS",
    "FlowWeightsMissing",
    "FlowEstimator",
    "compute_flow",
    "default_raft_weights_path",
    "raft_weights_path",
    "weights_digest",
]

FLOW_METHODS = ("dis", "farneback", "raft_small", "raft_large")
DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
# Farneback: 5 pyramid levels so that KITTI's large forward motion (tens of pixels near the
# image border) is still caught; the other values are OpenCV's documented defaults.
FARNEBACK_PARAMS = dict(
    pyr_scale=0.5, levels=5, winsize=15, iterations=3, poly_n=5, poly_sigma=1.2, flags=0
)
_RAFT_MIN_SIZE = 128  # torchvision raft: 8 * 2 ** (num_levels=4)
_RAFT_WEIGHTS_ENUM = {"raft_small": "Raft_Small_Weights", "raft_large": "Raft_Large_Weights"}


class FlowWeightsMissing(FileNotFoundError):
    """RAFT weights are not on disk; the message says which file is expected where."""


def default_raft_weights_path(method: str) -> Path:
    """Where torchvision's ``Raft_*_Weights.DEFAULT`` lands: ``<torch hub>/checkpoints/<file>``."""
    import torch
    from torchvision.models import optical_flow

    enum = getattr(optical_flow, _RAFT_WEIGHTS_ENUM[method])
    filename = os.path.basename(enum.DEFAULT.url)
    return Path(torch.hub.get_dir()) / "checkpoints" / filename


def raft_weights_path(method: str, raft_weights: str | os.PathLike | None = None) -> Path:
    """The RAFT weight file a :class:`FlowEstimator` of ``method`` loads: ``raft_weights`` if
    given (``data.raft_weights``), else torchvision's hub-cache file."""
    return Path(raft_weights) if raft_weights else default_raft_weights_path(method)


@functools.lru_cache(maxsize=8)
def _digest(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def weights_digest(path: str | os.PathLike) -> str | None:
    """sha256 of a weight file's contents (None when it is missing), for cache keys.

    Remembered per (path, size, mtime) so a run hashes each file once (~20 ms for RAFT large).
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return _digest(str(path.resolve()), st.st_size, st.st_mtime_ns)


def _to_gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def _check_pair(img1: np.ndarray, img2: np.ndarray) -> None:
    for name, img in (("img1", img1), ("img2", img2)):
        if img.dtype != np.uint8 or not (img.ndim == 2 or img.ndim == 3 and img.shape[2] == 3):
            raise ValueError(
                f"{name} must be (H, W, 3) RGB or (H, W) uint8, got {img.shape} {img.dtype}"
            )
    if img1.shape != img2.shape:
        raise ValueError(f"img1 and img2 differ in shape: {img1.shape} vs {img2.shape}")


class FlowEstimator:
    """Reusable flow estimator: builds the OpenCV object or the RAFT model once.

    Args:
        method: ``dis`` | ``farneback`` | ``raft_small`` | ``raft_large``.
        preset: DIS preset ``ultrafast`` | ``fast`` | ``medium`` (ignored by the others).
        raft_weights: RAFT state-dict file; default: torchvision's hub-cache file.
        device: torch device for RAFT (default: CUDA if available, else CPU).
        num_flow_updates: RAFT refinement iterations (torchvision's default 12).

    Call it as ``estimator(img1, img2) -> (H, W, 2)`` float32 with ``(H, W, 3)`` uint8 RGB
    inputs (or ``(H, W)`` grayscale for the cv2 methods).
    """

    def __init__(
        self,
        method: str = "dis",
        preset: str = "medium",
        raft_weights: str | os.PathLike | None = None,
        device: str | None = None,
        num_flow_updates: int = 12,
    ) -> None:
        if method not in FLOW_METHODS:
            raise ValueError(f"unknown flow method {method!r}; expected one of {FLOW_METHODS}")
        self.method = method
        self.preset = preset
        self._dis = None
        self._raft: Any = None
        if method == "dis":
            if preset not in DIS_PRESETS:
                raise ValueError(
                    f"unknown DIS preset {preset!r}; expected one of {tuple(DIS_PRESETS)}"
                )
            self._dis = cv2.DISOpticalFlow_create(DIS_PRESETS[preset])
        elif method.startswith("raft"):
            self._build_raft(raft_weights, device, num_flow_updates)

    def _build_raft(self, raft_weights, device, num_flow_updates) -> None:
        import torch
        from torchvision.models import optical_flow

        path = raft_weights_path(self.method, raft_weights)
        if not path.is_file():
            enum = _RAFT_WEIGHTS_ENUM[self.method]
            raise FlowWeightsMissing(
                f"RAFT weights for {self.method} not found: expected the file {path} "
                f"(torchvision {enum}.DEFAULT, {os.path.basename(str(path))}). Nothing is "
                'downloaded. On a machine with network run once: python -c "import '
                f"torchvision; torchvision.models.optical_flow.{self.method}(weights='DEFAULT')\" "
                f"and copy {default_raft_weights_path(self.method)} here, or pass "
                "raft_weights=/path/to/file.pth; or use method='dis' (no weights needed)."
            )
        state = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(state, dict) and "state_dict" in state:
            state = state["state_dict"]
        model = getattr(optical_flow, self.method)(weights=None)
        try:
            model.load_state_dict(state)
        except RuntimeError as exc:
            raise ValueError(f"{path}: not a {self.method} state dict ({exc})") from None
        self._device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self._raft = model.eval().to(self._device)
        self._num_flow_updates = num_flow_updates

    def __call__(self, img1: np.ndarray, img2: np.ndarray) -> np.ndarray:
        img1, img2 = np.asarray(img1), np.asarray(img2)
        _check_pair(img1, img2)
        if self.method == "dis":
            flow = self._dis.calc(_to_gray(img1), _to_gray(img2), None)
        elif self.method == "farneback":
            flow = cv2.calcOpticalFlowFarneback(
                _to_gray(img1), _to_gray(img2), None, **FARNEBACK_PARAMS
            )
        else:
            flow = self._raft_flow(img1, img2)
        return np.ascontiguousarray(flow, dtype=np.float32)  # (H, W, 2)

    def _raft_flow(self, img1: np.ndarray, img2: np.ndarray) -> np.ndarray:
        import torch
        import torch.nn.functional as F

        if img1.ndim == 2:
            img1, img2 = (np.repeat(i[..., None], 3, axis=2) for i in (img1, img2))
        H, W = img1.shape[:2]

        def prep(img: np.ndarray) -> torch.Tensor:
            # torchvision's OpticalFlow transform: [0, 255] -> [-1, 1], (1, 3, H, W).
            t = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].float()
            return (t / 127.5 - 1.0).to(self._device)

        # RAFT works at 1/8 resolution and its 4-level correlation pyramid needs feature maps
        # of at least 16x16: pad (replicate) to multiples of 8 and at least 128, cut back after.
        ph, pw = (
            (max(-(-H // 8) * 8, _RAFT_MIN_SIZE) - H),
            (max(-(-W // 8) * 8, _RAFT_MIN_SIZE) - W),
        )
        pad = (pw // 2, pw - pw // 2, ph // 2, ph - ph // 2)
        a, b = (F.pad(prep(i), pad, mode="replicate") for i in (img1, img2))
        with torch.inference_mode():
            flows = self._raft(a, b, num_flow_updates=self._num_flow_updates)
        flow = flows[-1][0, :, pad[2] : pad[2] + H, pad[0] : pad[0] + W]  # (2, H, W)
        return flow.permute(1, 2, 0).cpu().numpy()


@functools.lru_cache(maxsize=4)
def _estimator(method: str, preset: str, raft_weights: str | None) -> FlowEstimator:
    return FlowEstimator(method=method, preset=preset, raft_weights=raft_weights)


def compute_flow(
    img1: np.ndarray,
    img2: np.ndarray,
    method: str = "dis",
    preset: str = "medium",
    raft_weights: str | None = None,
) -> np.ndarray:
    """Flow ``(H, W, 2)`` float32 (pixels, u right, v down) from ``img1`` to ``img2``.

    A thin wrapper over a cached :class:`FlowEstimator`; loops over many frames may hold their
    own estimator instead.
    """
    weights = None if raft_weights is None else str(raft_weights)
    return _estimator(method, preset, weights)(img1, img2)
