# @package _global_
# Optimizer study (dissertation §4.1, Fig. 4.1): SGD against AdamW, both with the plateau
# scheduler; everything else at Table 4.1 values (CPU preset resolution and epochs unless
# `experiment=paper` is added).
#   python train.py +study=optimizer               
#   egofusion-report outputs/multirun/<date>/<time>   # Fig. 4.1 analogue + table
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      optimizer: adamw,sgd
      # Every configuration over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
