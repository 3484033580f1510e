# Callbacks of every run (one instantiator in egofusion.pipeline.build_callbacks).
# best.ckpt: weights only, the epoch with the best val/score (what test_ckpt=best and eval.py
# use). last.ckpt: the full training state (optimizer, scheduler, callbacks) for resume; kept in
# single runs, dropped in multiruns and sweeps unless save_last=true (see config.yaml).
model_checkpoint:
  _target_: egofusion.training.checkpoint.BestCheckpoint
  dirpath: ${hydra:runtime.output_dir}/checkpoints
  filename: best
  monitor: ${monitor}
  mode: min
  save_top_k: 1
  save_last: false
  save_weights_only: true
  auto_insert_metric_name: false
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${hydra:runtime.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  save_weights_only: false
  enable_version_counter: false
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
