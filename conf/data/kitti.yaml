# Real KITTI odometry: `python train.py data=kitti data.root=/path/to/kitti/odometry`, where
# the folder holds sequences/NN/{image_2,velodyne,calib.txt,times.txt} and poses/NN.txt.
defaults:
  - synthetic
  - _self_

source: kitti
root: ???
preset: null
