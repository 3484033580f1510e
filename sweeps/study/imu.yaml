# @package _global_
# IMU study (the dissertation's future work: "Inertial Measurement Units, which do not require
# an external reference"): the default model on [rgb, flow, depth], the same with the 100 Hz
# IMU window of each frame pair (modalities/imu.py: 11 x 6 samples, a 1-D CNN branch of its
# own), and the IMU alone. The synthetic world writes sequences/NN/oxts/; on real KITTI,
# `egofusion-kitti-imu` builds it from the raw drives (docs/REAL_KITTI.md).
#   python train.py +study=imu
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      data.modalities: choice([rgb,flow,depth],[rgb,flow,depth,imu],[imu])
      # Every configuration over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
