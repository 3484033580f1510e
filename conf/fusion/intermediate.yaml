defaults:
  - /head@head: per_dof
  - _self_

# The dissertation's intermediate fusion: one encoder per branch (RGB | flow+depth), features
# concatenated, then one MLP head per DoF.
_target_: egofusion.models.fusion.IntermediateFusion
modalities: ${data.modalities}
# paper: RGB | flow+depth ; per_modality: RGB | flow | depth
grouping: paper
encoder: ${encoder}
# Per-branch encoder overrides, e.g.
# '+fusion.branch_encoders.flow_depth={_target_: egofusion.models.encoders.build_encoder, _partial_: true, name: small_cnn}'
branch_encoders: {}
