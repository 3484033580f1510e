# @package _global_
# Table 4.1 of the dissertation: model, crops, batch, optimiser, scheduler and epochs. One
# difference: optical flow is OpenCV's DIS here, where the dissertation used RAFT; with RAFT
# weights on disk add `data.flow_method=raft_large data.raft_weights=/path/raft_large.pth`.
# Meant for a GPU and real KITTI:
#   python train.py experiment=paper data=kitti data.root=/path/to/kitti/odometry
# (without data=kitti it uses the synthetic world at its full KITTI-size preset).
defaults:
  - override /encoder: resnet18
  - override /fusion: intermediate
  - override /optimizer: adamw
  - override /scheduler: plateau
  - override /trainer: gpu
  - override /augment: dissertation  # its ColorJitter 0.2 (§3.2)

data:
  preset: full            # full-scale images, so crops are the full 219x1152 Eigen crop
  batch_size: 12
  flow_method: dis        # the dissertation used RAFT (see the header)
encoder:
  pretrained: true        # ImageNet weights (from the local torch cache)
optimizer:
  lr: 1.0e-4
trainer:
  max_epochs: 30
channels_last: true
