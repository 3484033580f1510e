# Real KITTI odometry: `python train.py data=kitti data.root=/path/to/kitti/odometry`, where
# the folder holds sequences/NN/{image_2,velodyne,calib.txt,times.txt} and poses/NN.txt.
# Training sequences need poses; test sequences may lack them (KITTI 11-21: predictions only).
defaults:
  - synthetic
  - _self_

source: kitti
# Required: the data module stops at once, naming data.root, when it is unset or not a KITTI
# root (pointing at sequences/ itself gets a hint to use its parent).
root: null
preset: null
