# The CPU preset: sized so that a fresh `python train.py` (world generation, caching, training,
# validation, test) finishes within about 10 minutes on 2 cores.
_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
precision: 32-true
max_epochs: 16
deterministic: false
log_every_n_steps: 10
gradient_clip_val: null
num_sanity_val_steps: 0
limit_train_batches: null
limit_val_batches: null
limit_test_batches: null
enable_model_summary: true
