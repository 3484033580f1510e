defaults:
  - /head@head: per_dof
  - _self_

# Late fusion: one full encoder + heads estimator per branch; their poses are combined by a
# learned, input-dependent weighting (each branch predicts a confidence), or `combine: mean`.
# Each branch's own loss is added with weight `aux_loss_weight` (top-level key).
_target_: egofusion.models.fusion.LateFusion
modalities: ${data.modalities}
grouping: paper
encoder: ${encoder}
branch_encoders: {}
combine: learned
