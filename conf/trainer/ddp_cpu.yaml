# DDP on CPU: 2 processes on this machine, gradients averaged over gloo. For tests and for
# checking a DDP setup without GPUs (`python train.py trainer=ddp_cpu`).
defaults:
  - cpu
  - _self_

accelerator: cpu
devices: 2
strategy: ddp_spawn
