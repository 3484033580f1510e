# The dissertation's head (§3.3): one MLP per DoF (x, z, yaw) on the fused features.
_target_: egofusion.models.heads.PerDofHeads
_partial_: true
hidden: [2048, 512]
dropout: 0.3
