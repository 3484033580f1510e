# @package _global_
# Hyperparameter search with Optuna (TPE), stored durably in outputs/optuna.db:
#   python train.py -m hparams_search=optuna
# Rerunning the same command resumes the study (finished trials are kept, interrupted ones are
# replaced) until it holds n_trials. Watch it with `optuna-dashboard sqlite:///outputs/optuna.db`
# (pip install 'egofusion[dashboard]').
# Parallel trials in one sweep: add `hydra/launcher=joblib hydra.sweeper.n_jobs=4` (pruning is
# then off). Many sweeps on one study, on one or many machines, each started the same way:
#   hydra.sweeper.storage=postgresql+psycopg://USER@HOST:PORT/DB   (pip install 'egofusion[postgres]')
#   hydra.sweeper.storage=journal:///shared/fs/optuna.log          (no database server)
# They share the n_trials budget; give each its own hydra.sweep.dir.
# Extra dimensions on the command line: `scheduler.patience=range(2, 9, step=2)`;
# `interval(a, b)` is a float range, `int(interval(a, b))` an integer one.
defaults:
  - override /hydra/sweeper: egofusion_optuna

# The value main() returns and the sweeper minimises.
optimized_metric: ${monitor}

hydra:
  # One folder per trial, named by its Optuna trial number (the sweeper sets job num = trial number) (see the dashboard or the trial's
  # `output_dir` user attr): with seven float parameters, the override_dirname folder names of
  # conf/config.yaml pass the file system's 255-character limit and the job cannot start.
  sweep:
    subdir: trial_${hydra.job.num}
  sweeper:
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 12345
    direction: minimize
    study_name: optuna
    storage: sqlite:///outputs/optuna.db
    n_trials: 20
    # Trials asked and launched per batch; > 1 only helps with a parallel launcher.
    n_jobs: 1
    params:
      optimizer: choice(adamw, sgd)
      optimizer.lr: tag(log, interval(1e-5, 1e-2))
      optimizer.weight_decay: tag(log, interval(1e-6, 1e-1))
      data.batch_size: choice(8, 12, 16)
      loss.w_tr: interval(0.5, 2.0)
      loss.w_rt: tag(log, interval(1.0, 100.0))
      fusion.head.dropout: interval(0.0, 0.5)
