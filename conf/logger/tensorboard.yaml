# One TensorBoard run per run folder: the events go straight into <run>/, so the run is named
# after its folder (a multirun job after its overrides, e.g. `optimizer=sgd`). Watch a sweep
# with `tensorboard --logdir outputs/multirun/<date>/<time>` (short run names) or everything
# with `tensorboard --logdir outputs`. See docs/TENSORBOARD.md for what each tab shows.
_target_: egofusion.training.loggers.TensorBoardLogger
save_dir: ${hydra:runtime.output_dir}
name: ""
version: ""
default_hp_metric: false
# Per-epoch series at step = epochs completed (x axis = epochs); `*_step` series keep the
# global step.
epoch_axis: true
# Lightning's `epoch` scalar is a staircase that says nothing the x axis doesn't.
drop: [epoch]
# Lightning metric name -> TensorBoard tag. TIME SERIES opens the first two groups by name:
# `loss` and `metrics`. Checkpoints, early stopping and Optuna still follow `val/score`.
tags:
  train/loss_epoch: loss/train
  val/loss: loss/val
  val/score: metrics/val/score
  val/rpe_trans: metrics/val/rpe_trans
  val/rpe_rot: metrics/val/rpe_rot
  train/loss_step: step/train_loss
