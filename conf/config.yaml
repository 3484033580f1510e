# egofusion: the CPU main job. `python train.py` trains the dissertation's intermediate-fusion
# model (two ResNet18 encoders + per-DoF MLP heads) on the embedded synthetic KITTI world,
# validates, tests on sequences 09 and 10 and writes everything to outputs/<date>/<time>/.
# Every group below is one swappable choice; `python train.py --help` lists the options.
defaults:
  - _self_
  - data: synthetic
  # Training augmentation (conf/augment/): strong (the default: docs/results/augmentation/) |
  # dissertation (its ColorJitter 0.2, as in experiment=paper) | none.
  - augment: strong
  - encoder: resnet18
  - fusion: intermediate
  # Temporal context over windows of data.window pairs: none (per pair) | gru | transformer.
  - temporal: none
  - loss: pose
  - callbacks: default
  - optimizer: adamw
  - scheduler: plateau
  - trainer: cpu
  - logger: tensorboard
  - experiment: null
  - hparams_search: null
  # Debug presets are added on the command line: `+debug=tiny` (seconds), `+debug=fdr`.
  # `python train.py --help`: a short header (conf/hydra/help/egofusion.yaml).
  - override hydra/help: egofusion

seed: 42
# The comparison metric: val/score = val/rpe_trans [m] + 1 m/deg * val/rpe_rot [deg], the mean
# per-frame relative pose error of the final pose output on the validation split
# (egofusion/constants.py). No loss weight, auxiliary weight or fusion stage moves it, so runs
# and trials compare on it: the best checkpoint, evaluation.test_ckpt=best and Optuna follow it.
monitor: val/score
# The metric main() returns, for Hydra sweepers (Optuna minimises it by default); also written
# to <run>/summary.json. val/<key> takes the best epoch; test/<seq|mean>/<metric> the test stage.
optimized_metric: ${monitor}
# Continue from a checkpoint (`ckpt_path=<run>/checkpoints/last.ckpt`), or `resume=true` to
# pick the newest outputs/**/checkpoints/last.ckpt automatically.
ckpt_path: null
resume: false
# last.ckpt (full state for resume): auto = kept in single runs, dropped in multiruns/sweeps.
save_last: auto
# Threads per job for torch and OpenCV: auto = cores / jobs running at once (the launcher's
# n_jobs), unless OMP_NUM_THREADS is set; or an integer.
threads: auto
# Encoder branches side by side, one thread each (models/parallel.py): auto = on for an
# intermediate-fusion network with as many threads as encoders, trained on the CPU in one
# process in float32 (docs/PERFORMANCE.md#branch-threads) | true | false.
branch_threads: auto

# Weight of each late-fusion branch's own loss, added as an auxiliary term (0 = off).
aux_loss_weight: 0.1

# Speed knobs (see the Performance section of the README).
channels_last: false
compile: false

# Robustness study after the test stage (Table 4.3 analogue): any of brightness,
# contrast, brightness_contrast, noise, blur, depth_noise; strengths in degrade_strength.
degrade: []
degrade_strength: {}
# Each degradation at these multiples of its strength: [1, 2] = the dissertation's and twice it.
degrade_scales: [1]
degrade_seed: 0

evaluation:
  # Baselines computed next to the model on the test sequences (metrics.json, comparison.md).
  baselines: [mean_motion, kiss_icp]
  # Which checkpoint the test stage uses after training: best (by val/score) or last.
  test_ckpt: best
  # The RPE rotation angle in metrics.json and comparison.md: atan2 (default; agrees with evo)
  # or trace (kitti-odom-eval's arccos of the trace, to reproduce its "RPE (deg)" column; see
  # metrics/odometry.py). t_rel, r_rel, ATE and RPE (m) are the same in both.
  rotation_angle: atan2

hydra:
  run:
    # <time>.<microseconds>-<pid>: one folder per process, even for runs started together.
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S.%f}-${pid:}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S.%f}-${pid:}
    # Job folders: the job number, then the overrides (e.g. `3_fusion=late,seed=1`). The number
    # keeps them apart when the overrides differ only in excluded keys (`-m trainer.max_epochs=2,4`).
    subdir: ${hydra:job.num}_${hydra:job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [data.root, data.cache_dir, ckpt_path, resume, hparams_search, experiment, study, trainer.max_epochs]
