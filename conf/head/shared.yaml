# Ablation: one MLP with three outputs instead of one per DoF.
_target_: egofusion.models.heads.SharedHead
_partial_: true
hidden: [2048, 512]
dropout: 0.3
