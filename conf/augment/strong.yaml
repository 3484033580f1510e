# Strong training augmentation: photometric ranges of current learned-VO practice, plus depth
# and flow perturbations, wide enough to cover the robustness study's degradations
# (evaluation/degrade.py, Table 4.3) at the dissertation's strengths and at twice them:
#   brightness_contrast 0.3 / 0.6 -> brightness factor 1.3 / 1.6: rgb.gamma_gain.brightness
#       [0.5, 2.0] (and the jitter's [0.6, 1.4]); contrast factor 1.3 / 1.6: rgb.contrast 0.6,
#       factors [0.4, 1.6] (DPVO's 0.4 stops at 1.4, so it is widened to reach 1.6);
#   noise 0.05 / 0.1 (std on [0, 1], x255 grey levels) -> rgb.noise.std [0, 0.1];
#   blur sigma 1.5 / 3.0 px -> rgb.blur.sigma [0.1, 3.0] (pixels of the cached crop: the same
#       pixels as the degradation's while data.image_scale is null);
#   depth_noise 0.1 / 0.2 m (std along the ray) -> depth.noise.std [0, 0.2] m.
# Each step is one draw for a sample, shared by frames t and t+1 and every sample of a window
# (noise: its strength; each frame gets its own noise field). Training split only.
# Sources:
#   DPVO, Teed, Lipson and Deng, "Deep Patch Visual Odometry", NeurIPS 2023
#     (dpvo/data_readers/augmentation.py: ColorJitter 0.4 (+ hue 0.2/pi), RandomGrayscale
#     p 0.1, RandomInvert p 0.1). Hue is left out: an RGB -> HSV round trip per frame on the
#     CPU, and no degradation of Table 4.3 shifts hue.
#   Visual-Selective VIO, Yang, Chen and Kim, "Efficient Deep Visual and Inertial Odometry
#     with Adaptive Visual Modality Selection", ECCV 2022 (its colour augmentation, Monodepth's
#     augment_image_pair of Godard et al., CVPR 2017): with p 0.5, gamma [0.8, 1.2],
#     brightness [0.5, 2.0], per-channel gain [0.8, 1.2].
#   Blur and noise: not in either; ranges set by the degradations above, p 0.25 each so that
#     most samples stay sharp and clean.
name: strong
unlisted: declared
rgb:
  brightness: 0.4
  contrast: 0.6
  saturation: 0.4
  gamma_gain: {p: 0.5, gamma: [0.8, 1.2], brightness: [0.5, 2.0], gain: [0.8, 1.2]}
  grayscale: {p: 0.1}
  invert: {p: 0.1}
  blur: {p: 0.25, sigma: [0.1, 3.0]}
  noise: {p: 0.25, std: [0.0, 0.1]}
depth:
  # Drop up to 30 % of the valid returns (a sparser or partly blocked sensor; 0 stays 0, no
  # return is invented), then range noise std + per_metre * depth: std covers depth_noise at
  # 1x and 2x, per_metre (up to 1 % of the range) the error that grows with range.
  dropout: {p: 0.5, share: [0.0, 0.3]}
  noise: {p: 0.5, std: [0.0, 0.2], per_metre: [0.0, 0.01]}
flow:
  # The flow is cached (DIS on the clean full frames): noise instead of recomputing it from the
  # augmented pair, which costs about 100 ms a pair at the KITTI crop. The std range covers the
  # RMS change that the degradations cause in DIS flow at 1x and 2x; both figures are measured
  # by benchmarks/bench_augment.py (docs/CONFIGURATION.md#augmentation).
  noise: {p: 0.5, std: [0.0, 0.7]}
