# @package _global_
# The learned baseline comparison (dissertation Table 4.2): the intermediate-fusion model
# against DeepVO (RGB frame pairs, LSTM over windows), same data, same epochs.
#   python train.py +study=fusion_vs_deepvo
#   egofusion-report outputs/multirun/<date>/<time>
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      fusion: intermediate,deepvo
      # Every configuration over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
