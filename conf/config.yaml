# egofusion: the CPU main job. `python train.py` trains the dissertation's intermediate-fusion
# model (two ResNet18 encoders + per-DoF MLP heads) on the embedded synthetic KITTI world,
# validates, tests on sequences 09 and 10 and writes everything to outputs/<date>/<time>/.
# Every group below is one swappable choice; `python train.py --help` lists the options.
defaults:
  - _self_
  - data: synthetic
  - encoder: resnet18
  - fusion: intermediate
  - optimizer: adamw
  - scheduler: plateau
  - trainer: cpu
  - logger: tensorboard
  - experiment: null
  - hparams_search: null

task_name: train
seed: 42
# The metric main() returns, for Hydra sweepers (Optuna minimises it by default).
optimized_metric: val/loss
# Continue from a checkpoint (`ckpt_path=<run>/checkpoints/last.ckpt`), or `resume=true` to
# pick the newest outputs/**/checkpoints/last.ckpt automatically.
ckpt_path: null
resume: false

# Eq. 3.1: w_tr * mean ||p_xz - t_xz||^2 + w_rt * mean |wrap(p_yaw - t_yaw)|.
# Per-frame yaw steps are ~0.01 rad while translation steps are ~1 m, so with w_rt = 1 the
# rotation term would be drowned out; w_rt = 10 puts both terms at a similar gradient scale
# (the dissertation gives rotation the larger weight, public DeepVO code uses 100 on MSE).
loss:
  _target_: egofusion.models.loss.PoseLoss
  w_tr: 1.0
  w_rt: 10.0
# Weight of each late-fusion branch's own loss, added as an auxiliary term (0 = off).
aux_loss_weight: 0.1

# Speed knobs (see the Performance section of the README).
channels_last: false
compile: false

# Robustness study after the test stage (Table 4.3 analogue): any of brightness,
# contrast, brightness_contrast, noise, blur, depth_noise; strengths in degrade_strength.
degrade: []
degrade_strength: {}
degrade_seed: 0

evaluation:
  # Baselines computed next to the model on the test sequences (metrics.json, comparison.md).
  baselines: [mean_motion, kiss_icp]
  # Which checkpoint the test stage uses after training: best (by val/loss) or last.
  test_ckpt: best

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    # Job folders are named by their overrides (e.g. `fusion=late,seed=1`).
    subdir: ${hydra:job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [data.root, data.cache_dir, ckpt_path, resume, hparams_search, experiment, study, trainer.max_epochs]
