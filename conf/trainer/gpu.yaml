# One CUDA GPU with bf16 mixed precision (use with channels_last=true).
defaults:
  - cpu
  - _self_

accelerator: gpu
precision: bf16-mixed
log_every_n_steps: 50
