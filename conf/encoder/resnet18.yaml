# torchvision ResNet18 with the fc layer removed (512-d pooled feature), the dissertation's.
# pretrained=true loads torchvision's ImageNet weights from the local torch cache only;
# set allow_download=true to let torchvision fetch them.
_target_: egofusion.models.encoders.build_encoder
_partial_: true
name: resnet18
pretrained: false
allow_download: false
