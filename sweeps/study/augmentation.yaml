# @package _global_
# Augmentation study: the default model trained under each augment= arm (conf/augment/): none,
# the dissertation's ColorJitter 0.2 and strong (the default), then tested clean and under the
# four degradations of Table 4.3 (brightness_contrast, noise, blur, depth_noise; optical flow
# and depth recomputed from the degraded data) at the dissertation's strengths and at twice
# them (degrade_scales: brightness/contrast factor 1.3 and 1.6, noise 0.05 and 0.1, blur sigma
# 1.5 and 3 px, depth noise 0.1 and 0.2 m). Each run writes robustness.md/.csv with both
# strength sets; `egofusion-report` groups the runs by augment.
#   python train.py +study=augmentation
#   python eval.py ckpt_path=<run>/checkpoints/best.ckpt degrade=[...] degrade_scales=[1,2]
degrade: [brightness_contrast, noise, blur, depth_noise]
degrade_scales: [1, 2]
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      augment: choice(none,dissertation,strong)
      # Every arm over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
