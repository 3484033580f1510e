# @package _global_
# Modality ablation: RGB only, flow + depth, and all three.
#   python train.py +study=modality
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      data.modalities: choice([rgb],[flow,depth],[rgb,flow,depth])
