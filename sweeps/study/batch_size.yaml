# @package _global_
# Batch-size study (dissertation §4.1): batch 8, 12 and 16 (12 won there).
#   python train.py +study=batch_size              
#   egofusion-report outputs/multirun/<date>/<time>   # loss curves + final val loss and test metrics
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      data.batch_size: 8,12,16
      # Every configuration over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
