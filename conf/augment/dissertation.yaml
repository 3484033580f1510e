# The dissertation's training augmentation (§3.2; experiment=paper's). The default was this until
# the augmentation study (docs/results/augmentation/) made it strong:
# one torchvision ColorJitter draw per sample (brightness, contrast, saturation 0.2: factors
# uniform in [0.8, 1.2], in a random order) on the training RGB, shared by frames t and t+1 and
# by every sample of a window. Flow and depth are not augmented. Validation and test never are.
# Its draws are the ones egofusion made before this group existed (tests/test_augment.py).
name: dissertation
# A registered modality not named here (a plugin, imu) gets its declaration's defaults.
unlisted: declared
rgb: {brightness: 0.2, contrast: 0.2, saturation: 0.2}
