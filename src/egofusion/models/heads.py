"""Pose regression heads: fused features ``(B, F)`` -> 3-DoF relative pose ``(B, 3)``.

The output order is always ``(dx, dz, dyaw)`` (``DOF_NAMES``), the order of the targets
(``geometry.relative_targets``). :class:`PerDofHeads` is the dissertation's head (§3.3,
Table 3.1): three independent MLPs, one per DoF, so translation and rotation do not compete for
the same hidden units; :class:`SharedHead` is the single-MLP ablation.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

__all__ = ["DOF_NAMES", "mlp", "PerDofHeads", "SharedHead"]

DOF_NAMES: tuple[str, str, str] = ("x", "z", "yaw")


def mlp(
    in_features: int, hidden: Sequence[int], dropout: float, out_features: int
) -> nn.Sequential:
    """``[Linear -> BatchNorm1d -> ReLU -> Dropout] * len(hidden) -> Linear(out_features)``."""
    layers: list[nn.Module] = []
    c_in = int(in_features)
    for width in hidden:
        layers += [
            nn.Linear(c_in, int(width)),
            nn.BatchNorm1d(int(width)),
            nn.ReLU(inplace=True),
            nn.Dropout(float(dropout)),
        ]
        c_in = int(width)
    layers.append(nn.Linear(c_in, int(out_features)))
    return nn.Sequential(*layers)


def _check_input(module: nn.Module, x: Tensor, in_features: int) -> None:
    if x.ndim != 2 or x.shape[1] != in_features:
        raise ValueError(
            f"{type(module).__name__} expects (B, {in_features}) features, got {tuple(x.shape)}"
        )


class PerDofHeads(nn.Module):
    """Three parallel MLPs, one per DoF (x, z, yaw), each ending in ``Linear(.., 1)``.

    With the defaults each head is Linear(F->2048) - BatchNorm1d - ReLU - Dropout(0.3) -
    Linear(2048->512) - BatchNorm1d - ReLU - Dropout(0.3) - Linear(512->1), as in the
    dissertation. ``forward((B, in_features)) -> (B, 3)`` in the order (x, z, yaw).
    """

    def __init__(
        self, in_features: int, hidden: Sequence[int] = (2048, 512), dropout: float = 0.3
    ) -> None:
        super().__init__()
        self.in_features = int(in_features)
        self.heads = nn.ModuleDict(
            {name: mlp(self.in_features, tuple(hidden), dropout, 1) for name in DOF_NAMES}
        )

    def forward(self, x: Tensor) -> Tensor:
        _check_input(self, x, self.in_features)
        return torch.cat([head(x) for head in self.heads.values()], dim=1)  # (B, 3)


class SharedHead(nn.Module):
    """One MLP with three outputs (x, z, yaw): ``(B, in_features) -> (B, 3)``."""

    def __init__(
        self, in_features: int, hidden: Sequence[int] = (2048, 512), dropout: float = 0.3
    ) -> None:
        super().__init__()
        self.in_features = int(in_features)
        self.mlp = mlp(self.in_features, tuple(hidden), dropout, len(DOF_NAMES))

    def forward(self, x: Tensor) -> Tensor:
        _check_input(self, x, self.in_features)
        return self.mlp(x)  # (B, 3)
