# The dissertation's intermediate fusion: one encoder per branch (RGB | flow+depth), features
# concatenated, then one MLP head per DoF.
_target_: egofusion.models.fusion.IntermediateFusion
modalities: ${data.modalities}
# paper: RGB | flow+depth ; per_modality: RGB | flow | depth
grouping: paper
encoder: ${encoder}
# Per-branch encoder overrides, e.g. {flow_depth: {_target_: ..., name: small_cnn}}.
branch_encoders: {}
head:
  _target_: egofusion.models.heads.PerDofHeads
  _partial_: true
  hidden: [2048, 512]
  dropout: 0.3
