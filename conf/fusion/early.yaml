defaults:
  - /head@head: per_dof
  - _self_

# Early fusion: the raw inputs concatenated on channels (rgb 3 + flow 2 + depth 1 = 6) feed
# one encoder, then the per-DoF heads.
_target_: egofusion.models.fusion.EarlyFusion
modalities: ${data.modalities}
encoder: ${encoder}
