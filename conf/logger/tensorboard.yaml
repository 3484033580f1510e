# Events go to <run>/tensorboard/, so `tensorboard --logdir outputs` shows every run and every
# multirun job side by side.
_target_: lightning.pytorch.loggers.TensorBoardLogger
save_dir: ${hydra:runtime.output_dir}
name: tensorboard
version: ""
default_hp_metric: false
