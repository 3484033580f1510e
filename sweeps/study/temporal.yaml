# @package _global_
# Temporal context (issue 22): the per-pair model (none) against a GRU and a small Transformer
# over windows of data.window=5 consecutive pairs (conf/temporal/), each wrapping the
# intermediate-fusion stage; every test pair is counted once.
#   python train.py +study=temporal
#   egofusion-report outputs/multirun/<date>/<time>
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      temporal: none,gru,transformer
      # Every configuration over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
