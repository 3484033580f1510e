# @package _global_
# Robustness study (Table 4.3 analogue): the default model, trained once, then tested under
# each degradation with optical flow and depth recomputed from the degraded data. Writes
# robustness.md/.csv and plots/robustness_NN.png into the run folder.
#   python train.py +study=robustness                 # or seed=1,2,3 with -m for the spread
#   python eval.py ckpt_path=<run>/checkpoints/best.ckpt degrade=[...]   # on a saved model
degrade: [brightness_contrast, noise, blur, depth_noise]
