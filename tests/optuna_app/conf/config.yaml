# Tiny task for tests/test_optuna_sweeper.py: the objective (x - 2)^2 + y needs no torch.
defaults:
  - override hydra/sweeper: egofusion_optuna
  - _self_

x: 0.0
y: 0
# Fault injection, all off by default:
# hard-exit the whole process (os._exit) during this call of the task, once per flag file
kill_on_call: null
kill_flag: killed.flag
# return NaN / raise when y has this value
nan_when_y: null
raise_when_y: null
# report the objective as an intermediate value and prune when the pruner says so:
# "raise" raises optuna.TrialPruned, "return" returns None
prune: null
# seconds each call sleeps before returning (so that concurrent sweeps overlap)
sleep_s: 0.0

hydra:
  sweeper:
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 7
    study_name: test
    n_trials: 3
    params:
      x: interval(-4.0, 4.0)
      y: choice(0, 1)
