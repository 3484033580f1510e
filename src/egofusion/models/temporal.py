"""Temporal context: a GRU or a small Transformer over a window of frame pairs' fused features.

The dissertation's model estimates each frame pair on its own. :class:`TemporalFusion` wraps
a frame fusion stage (early or intermediate, :mod:`egofusion.models.fusion`) and lets every
pair of a window of ``T`` consecutive pairs see the others before its pose is read out:

    batch (B, T, ...) -> fold (B*T, ...) -> stage.features -> (B, T, F)
      -> LayerNorm, Linear F -> hidden -> GRU | Transformer encoder over T -> Linear -> F
      -> + the pair's own features (residual) -> stage.head per pair -> pose (B, T, 3)

The output projection starts at zero, so an untrained wrapper predicts exactly what its stage
predicts per pair; the temporal layers learn a correction on top of the per-pair features.
The stage's head (per-DoF MLPs, width F) is kept, so ``fusion.head`` still chooses it.

``causal=False`` (the default) uses the whole window for every pair: a bidirectional GRU, or
self-attention over all T positions. Evaluation is offline (whole test sequences, windows
known in full), and a vehicle's motion is constrained by the pairs on both sides (bounded
acceleration), so both neighbours help. Online, a non-causal model can only give pair t's pose
once the window's last frame has arrived: up to T-1 frames of latency (0.4 s at 10 Hz, T=5).
``causal=True`` uses the past of the window only (a unidirectional GRU, masked attention):
no added latency.

Input: the window data module's batch, each modality ``(B, T, C, H, W)`` (images) or
``(B, T, S, C)`` (sequences), from ``SequenceWindowDataset``. Output: ``PoseOutput(pose (B, T,
3))``. ``window`` and ``pair_rgb`` are the data module's (as DeepVO's), ``window >= 2``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
from torch import Tensor, nn

from egofusion.modalities import get_modality
from egofusion.models.deepvo import DeepVO
from egofusion.models.fusion import FusionStage, PoseOutput

__all__ = ["TEMPORAL_KINDS", "TemporalFusion", "sinusoidal_positions"]

TEMPORAL_KINDS = ("gru", "transformer")


def sinusoidal_positions(length: int, width: int, device=None, dtype=None) -> Tensor:
    """``(length, width)`` sinusoidal position codes (Vaswani et al. 2017, §3.5): no
    parameters, so any window length works, including one longer than in training."""
    pos = torch.arange(length, device=device, dtype=torch.float32)[:, None]  # (T, 1)
    i = torch.arange(0, width, 2, device=device, dtype=torch.float32)  # (ceil(W/2),)
    angle = pos * torch.exp(-math.log(10000.0) * i / width)  # (T, ceil(W/2))
    out = torch.zeros(length, width, device=device)
    out[:, 0::2] = torch.sin(angle)
    out[:, 1::2] = torch.cos(angle[:, : width // 2])
    return out.to(dtype or torch.float32)


def _check_stage(stage: nn.Module, kind: str) -> None:
    if isinstance(stage, DeepVO):
        raise ValueError(
            f"temporal={kind} wraps a frame-pair fusion stage, but fusion=deepvo is already a "
            "window model (its own LSTM over the window's pairs): use fusion=deepvo with "
            "temporal=none, or temporal=" + kind + " with fusion=intermediate or fusion=early"
        )
    if not isinstance(stage, FusionStage):
        raise ValueError(
            f"temporal={kind} wraps a FusionStage (fusion=intermediate or fusion=early), got "
            f"{type(stage).__name__}"
        )
    if type(stage).features is FusionStage.features:
        raise ValueError(
            f"temporal={kind} needs one fused feature vector per pair (FusionStage.features), "
            f"which {type(stage).__name__} has not: fusion=late gives one estimator per branch. "
            "Use fusion=intermediate or fusion=early with temporal=" + kind
        )
    if not isinstance(getattr(stage, "head", None), nn.Module):
        raise ValueError(f"temporal={kind}: {type(stage).__name__} has no head module")


class TemporalFusion(nn.Module):
    """A frame fusion stage with a GRU or Transformer over windows of its fused features.

    Args:
        stage: an early or intermediate :class:`~egofusion.models.fusion.FusionStage` (one
            fused vector per pair, ``stage.features`` -> ``(B, F)``, ``stage.head`` ``(B, F)
            -> (B, 3)``). Late fusion and DeepVO are refused with what to use instead.
        kind: ``"gru"`` or ``"transformer"``.
        window: pairs per window T (the data module's ``data.window``, >= 2). ``forward``
            accepts any T >= 1.
        hidden: width of the temporal layers (the fused F, 1024 for two ResNet18s, is first
            projected to it, which keeps them cheap on a CPU).
        layers: stacked GRU or Transformer encoder layers.
        heads: attention heads (transformer; ``hidden`` must be divisible by it).
        dropout: on the temporal layers' output (and inside the Transformer).
        causal: False: every pair sees the whole window (bidirectional GRU, full attention);
            True: only the pairs before it (see the module docstring for what that means
            online).
    """

    def __init__(
        self,
        stage: nn.Module,
        kind: str = "gru",
        window: int = 5,
        hidden: int = 256,
        layers: int = 1,
        heads: int = 4,
        dropout: float = 0.1,
        causal: bool = False,
    ) -> None:
        super().__init__()
        if kind not in TEMPORAL_KINDS:
            raise ValueError(f"temporal kind {kind!r}: choose from {list(TEMPORAL_KINDS)}")
        _check_stage(stage, kind)
        if int(window) < 2:
            raise ValueError(
                f"temporal={kind} needs windows of at least 2 frame pairs, got data.window="
                f"{window}; e.g. data.window=5 (data.window=2 or 3 on data.preset=tiny)"
            )
        if hidden < 1 or layers < 1:
            raise ValueError(f"hidden={hidden}, layers={layers}: both must be >= 1")
        if kind == "transformer" and hidden % heads:
            raise ValueError(f"transformer: hidden={hidden} must be divisible by heads={heads}")
        self.stage = stage
        self.kind = kind
        self.window = int(window)
        self.causal = bool(causal)
        self.pair_rgb = bool(stage.pair_rgb)
        self.modalities = stage.modalities
        self.branches = dict(stage.branches)
        feat = int(stage.in_features)
        self.in_proj = nn.Sequential(nn.LayerNorm(feat), nn.Linear(feat, hidden))
        if kind == "gru":
            bidirectional = not self.causal
            self.temporal = nn.GRU(
                hidden,
                hidden,
                num_layers=layers,
                batch_first=True,
                bidirectional=bidirectional,
                dropout=float(dropout) if layers > 1 else 0.0,
            )
            out_width = hidden * (2 if bidirectional else 1)
        else:
            layer = nn.TransformerEncoderLayer(
                d_model=hidden,
                nhead=heads,
                dim_feedforward=2 * hidden,
                dropout=float(dropout),
                batch_first=True,
                norm_first=True,
            )
            # enable_nested_tensor only matters for padding masks, which windows never have.
            self.temporal = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
            out_width = hidden
        self.dropout = nn.Dropout(dropout)
        self.out_proj = nn.Linear(out_width, feat)
        # Zero: the untrained wrapper is its stage, pair by pair (the residual carries it).
        nn.init.zeros_(self.out_proj.weight)
        nn.init.zeros_(self.out_proj.bias)

    @property
    def head(self) -> nn.Module:
        return self.stage.head

    def _fold(self, batch: Mapping[str, Tensor]) -> tuple[dict[str, Tensor], int, int]:
        """Every window tensor ``(B, T, ...)`` folded to ``(B*T, ...)``; B and T."""
        present = [m for m in self.modalities if m in batch]
        if not present:
            raise KeyError(
                f"TemporalFusion needs modalities {list(self.modalities)} but the batch has "
                f"keys {sorted(batch.keys())}"
            )
        ref = batch[present[0]]
        frame_ndim = 4 if get_modality(present[0]).kind == "image" else 3  # (B, C, H, W)
        if ref.ndim != frame_ndim + 1:
            raise ValueError(
                f"TemporalFusion expects windows: batch[{present[0]!r}] of {frame_ndim + 1} "
                f"dims (B, T, ...), got {tuple(ref.shape)}. The data module serves windows "
                f"when data.window > 1 (this model's window is {self.window})"
            )
        B, T = ref.shape[:2]
        folded = {
            k: v.reshape(B * T, *v.shape[2:])
            for k, v in batch.items()
            if torch.is_tensor(v) and v.ndim >= 3 and tuple(v.shape[:2]) == (B, T)
        }
        return folded, B, T

    def _context(self, h: Tensor) -> Tensor:
        """``(B, T, hidden)`` -> ``(B, T, out_width)`` through the temporal layers."""
        if self.kind == "gru":
            return self.temporal(h)[0]
        T = h.shape[1]
        h = h + sinusoidal_positions(T, h.shape[2], h.device, h.dtype)
        mask = (
            nn.Transformer.generate_square_subsequent_mask(T, device=h.device, dtype=h.dtype)
            if self.causal
            else None
        )
        return self.temporal(h, mask=mask, is_causal=self.causal)

    def forward(self, batch: Mapping[str, Tensor]) -> PoseOutput:
        folded, B, T = self._fold(batch)
        feats = self.stage.features(folded)  # (B*T, F)
        if feats.ndim != 2 or feats.shape[0] != B * T:
            raise ValueError(
                f"{type(self.stage).__name__}.features must return ({B * T}, F), got "
                f"{tuple(feats.shape)}"
            )
        feats = feats.reshape(B, T, -1)  # (B, T, F)
        context = self._context(self.in_proj(feats))  # (B, T, out_width)
        fused = feats + self.out_proj(self.dropout(context))  # (B, T, F)
        pose = self.stage.head(fused.reshape(B * T, -1))  # (B*T, 3)
        if pose.shape != (B * T, 3):
            raise ValueError(
                f"TemporalFusion: the stage's head must return ({B * T}, 3), got "
                f"{tuple(pose.shape)}"
            )
        return PoseOutput(pose=pose.reshape(B, T, 3))
