_target_: torch.optim.SGD
_partial_: true
lr: 1.0e-4
momentum: 0.9
weight_decay: 0.0
nesterov: false
