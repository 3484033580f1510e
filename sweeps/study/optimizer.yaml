# @package _global_
# Optimizer study (dissertation §4.1, Fig. 4.1): SGD against AdamW, both with the plateau
# scheduler; everything else at Table 4.1 values (CPU preset resolution and epochs unless
# `experiment=paper` is added).
#   python train.py +study=optimizer                  # add seed=1,2,3 to repeat over seeds
#   egofusion-report outputs/multirun/<date>/<time>   # Fig. 4.1 analogue + table
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      optimizer: adamw,sgd
