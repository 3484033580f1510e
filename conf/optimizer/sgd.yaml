_target_: torch.optim.SGD
_partial_: true
lr: 1.0e-4
momentum: 0.9
weight_decay: 0.0
nesterov: false
# One fused kernel for the whole update: on CPU the per-tensor (foreach) AdamW step
# took 218 ms of a 530 ms training step at the default preset, the fused one 46 ms.
fused: true
