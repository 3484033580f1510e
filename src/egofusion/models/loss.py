"""Pose loss of the dissertation (§3.4, eq. 3.1) and the late-fusion auxiliary loss.

``L = w_tr * mean_i ||p_i,xz - t_i,xz||^2 + w_rt * mean_i |wrap(p_i,yaw - t_i,yaw)|``

with ``wrap`` to ``[-pi, pi)``, i.e. the shortest angle between the two yaws (359 deg vs 1 deg is
2 deg, not 358). The dissertation writes the translation as "xy"; in KITTI's camera frame the road
plane is x-z, which is what the targets (dx, dz, dyaw) hold. Rotation gets the larger weight
because it is harder to learn (§4.2.1).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from egofusion.models.fusion import PoseOutput

__all__ = ["wrap_angle", "PoseLoss", "late_fusion_loss"]


def wrap_angle(a: Tensor) -> Tensor:
    """Wrap angles (rad) to ``[-pi, pi)``, as ``geometry.wrap_angle`` does in numpy."""
    return torch.remainder(a + math.pi, 2.0 * math.pi) - math.pi


class PoseLoss(nn.Module):
    """Eq. 3.1 on ``pred``/``target`` of shape ``(..., 3)`` = (dx, dz, dyaw), yaw in radians.

    Returns a dict of scalars: ``loss`` (weighted total), ``trans`` (mean squared planar
    translation error, unweighted), ``rot`` (mean absolute wrapped yaw error, unweighted), and the
    per-head parts ``x``, ``z`` (mean squared errors; ``x + z == trans``) and ``yaw`` (== ``rot``).
    """

    def __init__(self, w_tr: float = 1.0, w_rt: float = 10.0) -> None:
        super().__init__()
        self.w_tr = float(w_tr)
        self.w_rt = float(w_rt)

    def forward(self, pred: Tensor, target: Tensor) -> dict[str, Tensor]:
        if pred.shape != target.shape or pred.shape[-1] != 3:
            raise ValueError(
                f"PoseLoss expects pred and target of equal shape (..., 3), got "
                f"{tuple(pred.shape)} and {tuple(target.shape)}"
            )
        diff = (pred - target.to(pred.dtype)).reshape(-1, 3)  # (N, 3)
        x = diff[:, 0].pow(2).mean()
        z = diff[:, 1].pow(2).mean()
        yaw = wrap_angle(diff[:, 2]).abs().mean()
        trans = x + z  # mean_i ||p_xz - t_xz||^2
        loss = self.w_tr * trans + self.w_rt * yaw
        return {"loss": loss, "trans": trans, "rot": yaw, "x": x, "z": z, "yaw": yaw}


def late_fusion_loss(
    output: PoseOutput, target: Tensor, loss: PoseLoss, aux_weight: float
) -> dict[str, Tensor]:
    """Loss of the fused pose plus ``aux_weight * mean_k loss(branch_pose_k, target)``.

    The auxiliary term makes every branch a usable estimator on its own, so the confidences
    combine meaningful poses. Returns the fused pose's dict (``loss`` then includes the auxiliary
    term) plus ``aux`` (the unweighted mean branch loss) and ``aux_<branch>`` per branch.
    Without ``branch_poses`` (not a late-fusion output) ``aux`` is 0 and ``loss`` is unchanged.
    """
    parts = dict(loss(output.pose, target))
    if not output.branch_poses:
        parts["aux"] = torch.zeros_like(parts["loss"])
        return parts
    branch_losses = {name: loss(p, target)["loss"] for name, p in output.branch_poses.items()}
    aux = torch.stack(list(branch_losses.values())).mean()
    parts["loss"] = parts["loss"] + float(aux_weight) * aux
    parts["aux"] = aux
    for name, value in branch_losses.items():
        parts[f"aux_{name}"] = value
    return parts
