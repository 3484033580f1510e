# `python eval.py ckpt_path=<run>/checkpoints/best.ckpt [data=kitti data.root=...]`
# The network comes from the checkpoint's stored config; the data from this one.
defaults:
  - config
  - _self_

task_name: eval
ckpt_path: ???
# Robustness study (Table 4.3 analogue): any of brightness_contrast, noise, blur, depth_noise.
degrade: []
# Strengths per degradation (see egofusion/evaluation/degrade.py for the defaults).
degrade_strength: {}
degrade_seed: 0

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
