# @package _global_
# Fusion-stage ablation (§2.3, Fig. 2.13): early, intermediate (the dissertation's) and late.
#   python train.py +study=fusion
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      fusion: early,intermediate,late
      # Every configuration over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
