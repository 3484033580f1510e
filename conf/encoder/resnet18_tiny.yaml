# Encoder "resnet18_tiny" (a one-block-per-stage ResNet for fast tests) from the egofusion encoder registry (models/encoders.py).
# pretrained=true loads torchvision's ImageNet weights from the local torch cache only;
# set allow_download=true to let torchvision fetch them.
_target_: egofusion.models.encoders.build_encoder
_partial_: true
name: resnet18_tiny
pretrained: false
allow_download: false
