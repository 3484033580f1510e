# @package _global_
# Fusion-stage ablation (§2.3, Fig. 2.13): early, intermediate (the dissertation's) and late.
#   python train.py +study=fusion
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      fusion: early,intermediate,late
