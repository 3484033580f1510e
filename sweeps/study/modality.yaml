# @package _global_
# Modality ablation: RGB only, flow + depth, and all three.
#   python train.py +study=modality
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      data.modalities: choice([rgb],[flow,depth],[rgb,flow,depth])
      # Every configuration over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
