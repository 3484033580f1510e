"""Encoders: a name -> builder registry of backbones that pool to one feature vector.

Every fusion stage (``fusion.py``) gets its encoders from here through a factory
``encoder(in_channels=C)``, so a backbone is swapped by name alone (``encoder.name=resnet50``).
The registry follows timm's pattern: builders are registered by a decorator, every builder takes
the input channel count, and pretrained RGB weights are adapted to other channel counts
(``adapt_input_conv``), so one ImageNet ResNet serves RGB (3), flow (2), depth (1), flow+depth (3)
and the early-fusion stack (6).

Contract of an :class:`Encoder`: ``forward((B, C, H, W)) -> (B, out_features)``, globally average
pooled, so any image size works; ``out_features`` is the width the head must accept. Its
``family`` says which inputs it takes: ``cnn2d`` images (the CNNs and ResNets here), ``cnn1d``
sequences ``(B, T, C)`` (:class:`SequenceConvEncoder`, registered as ``cnn1d`` and
``cnn1d_tiny``), ``lstm`` sequences too (:class:`SequenceLSTMEncoder`, ``bilstm`` and
``bilstm_tiny``), as sequence modalities declare (``egofusion.modalities``).

Nothing here downloads unless asked: pretrained weights are read from the local torch hub cache
(``torch.hub.get_dir()/checkpoints/<file>``); if absent, :class:`PretrainedWeightsMissing` says
where to put them, unless ``allow_download=True``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import torchvision
from torch import Tensor, nn

__all__ = [
    "Encoder",
    "ConvEncoder",
    "SequenceConvEncoder",
    "SequenceLSTMEncoder",
    "ResNetEncoder",
    "PretrainedWeightsMissing",
    "register_encoder",
    "build_encoder",
    "available_encoders",
    "adapt_input_conv",
    "pretrained_weights_path",
    "require_pretrained_weights",
]


class PretrainedWeightsMissing(FileNotFoundError):
    """Pretrained weights were requested but are not in the local torch hub cache."""


class Encoder(nn.Module):
    """Base class: a CNN mapping ``(B, in_channels, H, W)`` to ``(B, out_features)``.

    Subclasses set ``in_channels`` and ``out_features`` and implement ``_features``;
    ``forward`` checks the input so a wrong channel count fails here, not deep inside a conv.
    """

    in_channels: int
    out_features: int
    #: The encoder family (``egofusion.modalities.ENCODER_FAMILIES``): 2-D CNNs take images.
    family: str = "cnn2d"

    def __init__(self, in_channels: int, out_features: int) -> None:
        super().__init__()
        self.in_channels = int(in_channels)
        self.out_features = int(out_features)

    def _features(self, x: Tensor) -> Tensor:  # (B, C, H, W) -> (B, out_features)
        raise NotImplementedError

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"{type(self).__name__} expects (B, {self.in_channels}, H, W), got {tuple(x.shape)}"
            )
        return self._features(x)


# --------------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------------
# builder(in_channels: int, pretrained: bool, allow_download: bool) -> Encoder
EncoderBuilder = Callable[..., Encoder]
_REGISTRY: dict[str, EncoderBuilder] = {}


def register_encoder(name: str) -> Callable[[EncoderBuilder], EncoderBuilder]:
    """Decorator registering ``builder(in_channels, pretrained, allow_download) -> Encoder``."""

    def decorator(builder: EncoderBuilder) -> EncoderBuilder:
        if name in _REGISTRY:
            raise ValueError(f"encoder {name!r} is already registered")
        _REGISTRY[name] = builder
        return builder

    return decorator


def available_encoders() -> list[str]:
    """Sorted names of the registered encoders."""
    return sorted(_REGISTRY)


def build_encoder(
    name: str, in_channels: int, pretrained: bool = False, allow_download: bool = False
) -> Encoder:
    """Build the registered encoder ``name`` for ``in_channels`` input channels.

    Used by Hydra as a partial: ``encoder(in_channels=C)`` with ``name``/``pretrained`` bound.
    """
    if name not in _REGISTRY:
        raise KeyError(f"unknown encoder {name!r}; available: {available_encoders()}")
    if int(in_channels) < 1:
        raise ValueError(f"in_channels must be >= 1, got {in_channels}")
    encoder = _REGISTRY[name](
        in_channels=int(in_channels),
        pretrained=bool(pretrained),
        allow_download=bool(allow_download),
    )
    if not isinstance(getattr(encoder, "out_features", None), int):
        raise TypeError(f"encoder builder {name!r} returned a module without int out_features")
    return encoder


# --------------------------------------------------------------------------------------------
# Input-channel adaptation of pretrained RGB kernels
# --------------------------------------------------------------------------------------------
def adapt_input_conv(in_channels: int, weight: Tensor) -> Tensor:
    """Adapt an RGB conv kernel ``(O, 3, kh, kw)`` to ``(O, in_channels, kh, kw)``.

    - 1 channel: sum over RGB (a grey image then gives the same response as its RGB copy).
    - 3 channels: unchanged (a copy).
    - otherwise (2, 4, 6, ...): the RGB kernel repeated ``ceil(C / 3)`` times along the input
      axis, sliced to C and scaled by ``3 / C`` so the output keeps its magnitude for inputs of
      similar statistics (the same rule as timm's ``adapt_input_conv``).
    """
    if weight.ndim != 4 or weight.shape[1] != 3:
        raise ValueError(f"expected an RGB kernel (O, 3, kh, kw), got {tuple(weight.shape)}")
    in_channels = int(in_channels)
    if in_channels < 1:
        raise ValueError(f"in_channels must be >= 1, got {in_channels}")
    w = weight.detach().float()
    if in_channels == 1:
        out = w.sum(dim=1, keepdim=True)
    elif in_channels == 3:
        out = w.clone()
    else:
        repeats = math.ceil(in_channels / 3)
        out = w.repeat(1, repeats, 1, 1)[:, :in_channels] * (3.0 / in_channels)
    return out.to(weight.dtype)


# --------------------------------------------------------------------------------------------
# Small CNNs (no pretrained weights)
# --------------------------------------------------------------------------------------------
def _conv_bn_relu(c_in: int, c_out: int, kernel: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class ConvEncoder(Encoder):
    """Plain stack of conv-BN-ReLU blocks, then global average pooling.

    Args:
        in_channels: input channels C.
        channels: output channels of each block; the last is ``out_features``.
        kernels: kernel size of each block (same length as ``channels``).
        strides: stride of each block (same length as ``channels``).
    """

    def __init__(
        self,
        in_channels: int,
        channels: tuple[int, ...],
        kernels: tuple[int, ...],
        strides: tuple[int, ...],
    ) -> None:
        if not (len(channels) == len(kernels) == len(strides) >= 1):
            raise ValueError("channels, kernels and strides need the same non-zero length")
        super().__init__(in_channels, channels[-1])
        blocks = []
        c_in = in_channels
        for c_out, k, s in zip(channels, kernels, strides, strict=True):
            blocks.append(_conv_bn_relu(c_in, c_out, k, s))
            c_in = c_out
        self.blocks = nn.Sequential(*blocks)
        self.pool = nn.AdaptiveAvgPool2d(1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def _features(self, x: Tensor) -> Tensor:
        return self.pool(self.blocks(x)).flatten(1)  # (B, out_features)


def _no_pretrained(name: str, pretrained: bool) -> None:
    if pretrained:
        raise ValueError(
            f"encoder {name!r} has no pretrained weights; set encoder.pretrained=false "
            f"or pick a ResNet ({[n for n in available_encoders() if n.startswith('resnet')]})"
        )


@register_encoder("small_cnn")
def small_cnn(in_channels: int, pretrained: bool = False, allow_download: bool = False) -> Encoder:
    """Five stride-2 conv-BN-ReLU blocks 32-64-128-128-256 -> 256 features (fast CPU studies)."""
    _no_pretrained("small_cnn", pretrained)
    return ConvEncoder(
        in_channels, channels=(32, 64, 128, 128, 256), kernels=(5, 3, 3, 3, 3), strides=(2,) * 5
    )


@register_encoder("test_tiny")
def test_tiny(in_channels: int, pretrained: bool = False, allow_download: bool = False) -> Encoder:
    """Two stride-2 convs 8-16 -> 16 features; for unit tests only."""
    _no_pretrained("test_tiny", pretrained)
    return ConvEncoder(in_channels, channels=(8, 16), kernels=(3, 3), strides=(2, 2))


# --------------------------------------------------------------------------------------------
# Sequence encoders: (B, T, C) windows such as the IMU samples between two frames
# --------------------------------------------------------------------------------------------
class SequenceConvEncoder(Encoder):
    """A 1-D CNN over time: ``(B, T, C) -> (B, out_features)``, conv-BN-ReLU blocks along T,
    then average pooling over T (so any T works). Family ``cnn1d``, for sequence modalities.

    Args:
        in_channels: channels C of a sample (6 for an IMU: accelerometer and gyroscope).
        channels: output channels of each block; the last is ``out_features``.
        kernel: kernel size along T of every block.
    """

    family = "cnn1d"

    def __init__(self, in_channels: int, channels: tuple[int, ...], kernel: int = 3) -> None:
        if not channels:
            raise ValueError("channels needs at least one block")
        super().__init__(in_channels, channels[-1])
        blocks: list[nn.Module] = []
        c_in = in_channels
        for c_out in channels:
            blocks += [
                nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2, bias=False),
                nn.BatchNorm1d(c_out),
                nn.ReLU(inplace=True),
            ]
            c_in = c_out
        self.blocks = nn.Sequential(*blocks)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 3 or x.shape[2] != self.in_channels:
            raise ValueError(
                f"{type(self).__name__} expects (B, T, {self.in_channels}), got {tuple(x.shape)}"
            )
        return self.blocks(x.transpose(1, 2)).mean(dim=2)  # (B, C, T) -> (B, out_features)


@register_encoder("cnn1d")
def cnn1d(in_channels: int, pretrained: bool = False, allow_download: bool = False) -> Encoder:
    """Three conv1d-BN-ReLU blocks 64-128-256 along T -> 256 features (sequence modalities)."""
    _no_pretrained("cnn1d", pretrained)
    return SequenceConvEncoder(in_channels, channels=(64, 128, 256))


@register_encoder("cnn1d_tiny")
def cnn1d_tiny(in_channels: int, pretrained: bool = False, allow_download: bool = False) -> Encoder:
    """Two conv1d blocks 8-16 -> 16 features; the sequence counterpart of test_tiny (tests)."""
    _no_pretrained("cnn1d_tiny", pretrained)
    return SequenceConvEncoder(in_channels, channels=(8, 16))


class SequenceLSTMEncoder(Encoder):
    """A (bidirectional) LSTM over time: ``(B, T, C) -> (B, out_features)``, the last layer's
    final hidden states (forward after sample T, backward after sample 1) concatenated, so
    ``out_features = hidden * (2 if bidirectional else 1)``. Family ``lstm``, for sequence
    modalities (Selective Sensor Fusion's IMU encoder: 2 layers, hidden 128, bidirectional).

    Args:
        in_channels: channels C of a sample (6 for an IMU).
        hidden: hidden units per direction.
        layers: stacked LSTM layers.
        bidirectional: also read the window backwards.
    """

    family = "lstm"

    def __init__(
        self, in_channels: int, hidden: int, layers: int = 2, bidirectional: bool = True
    ) -> None:
        if hidden < 1 or layers < 1:
            raise ValueError(f"hidden={hidden}, layers={layers}: both must be >= 1")
        directions = 2 if bidirectional else 1
        super().__init__(in_channels, hidden * directions)
        self.directions = directions
        self.lstm = nn.LSTM(
            in_channels, hidden, num_layers=layers, batch_first=True, bidirectional=bidirectional
        )

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 3 or x.shape[2] != self.in_channels:
            raise ValueError(
                f"{type(self).__name__} expects (B, T, {self.in_channels}), got {tuple(x.shape)}"
            )
        _, (h, _) = self.lstm(x)  # h (layers * directions, B, hidden)
        return torch.cat(list(h[-self.directions :]), dim=1)  # (B, out_features)


@register_encoder("bilstm")
def bilstm(in_channels: int, pretrained: bool = False, allow_download: bool = False) -> Encoder:
    """A 2-layer bidirectional LSTM, hidden 128 -> 256 features (sequence modalities)."""
    _no_pretrained("bilstm", pretrained)
    return SequenceLSTMEncoder(in_channels, hidden=128, layers=2, bidirectional=True)


@register_encoder("bilstm_tiny")
def bilstm_tiny(
    in_channels: int, pretrained: bool = False, allow_download: bool = False
) -> Encoder:
    """A 1-layer bidirectional LSTM, hidden 8 -> 16 features; bilstm's counterpart for tests."""
    _no_pretrained("bilstm_tiny", pretrained)
    return SequenceLSTMEncoder(in_channels, hidden=8, layers=1, bidirectional=True)


# --------------------------------------------------------------------------------------------
# torchvision ResNets
# --------------------------------------------------------------------------------------------
class ResNetEncoder(Encoder):
    """A torchvision ResNet with ``fc`` removed: ``(B, C, H, W) -> (B, 512 | 2048)``.

    ``backbone.conv1`` is replaced when ``in_channels != 3`` (adapted from the RGB kernel when
    the backbone was pretrained, freshly initialised otherwise).
    """

    def __init__(self, backbone: torchvision.models.ResNet, in_channels: int, adapt: bool) -> None:
        out_features = backbone.fc.in_features
        super().__init__(in_channels, out_features)
        backbone.fc = nn.Identity()
        if in_channels != backbone.conv1.in_channels:
            old = backbone.conv1
            new = nn.Conv2d(
                in_channels,
                old.out_channels,
                kernel_size=old.kernel_size,
                stride=old.stride,
                padding=old.padding,
                bias=old.bias is not None,
            )
            if adapt:
                with torch.no_grad():
                    new.weight.copy_(adapt_input_conv(in_channels, old.weight))
            else:  # same init as torchvision's ResNet
                nn.init.kaiming_normal_(new.weight, mode="fan_out", nonlinearity="relu")
            backbone.conv1 = new
        self.backbone = backbone

    def _features(self, x: Tensor) -> Tensor:
        return self.backbone(x)  # avgpool + flatten inside; fc is Identity -> (B, out_features)


def pretrained_weights_path(weights: torchvision.models.WeightsEnum) -> Path:
    """Where torch hub caches ``weights``: ``torch.hub.get_dir()/checkpoints/<basename of url>``."""
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(weights.url)


def _build_resnet(
    arch: str,
    weights: torchvision.models.WeightsEnum,
    in_channels: int,
    pretrained: bool,
    allow_download: bool,
) -> ResNetEncoder:
    constructor: Callable[..., torchvision.models.ResNet] = getattr(torchvision.models, arch)
    if not pretrained:
        return ResNetEncoder(constructor(weights=None), in_channels, adapt=False)
    path = pretrained_weights_path(weights)
    if path.is_file():
        backbone = constructor(weights=None)
        state: dict[str, Any] = torch.load(path, map_location="cpu", weights_only=True)
        backbone.load_state_dict(state)
    elif allow_download:
        backbone = constructor(weights=weights)  # downloads into the hub cache
    else:
        raise PretrainedWeightsMissing(_missing_weights_message(arch, weights, path))
    return ResNetEncoder(backbone, in_channels, adapt=True)


def _missing_weights_message(arch: str, weights: torchvision.models.WeightsEnum, path: Path) -> str:
    """Where the file was expected, which folder decides it, and the three ways out."""
    home = os.environ.get("TORCH_HOME")
    where = f"TORCH_HOME={home}" if home else "TORCH_HOME unset: ~/.cache/torch"
    return (
        f"encoder.pretrained=true: the ImageNet weights of {arch} ({weights}) are not in the "
        f"local torch hub cache, and nothing is downloaded unless asked.\n"
        f"  expected file: {path}\n"
        f"  (torch.hub.get_dir()/checkpoints/, the hub folder under TORCH_HOME; {where})\n"
        f"Either:\n"
        f"  - add encoder.allow_download=true to let torchvision download it into that folder;\n"
        f"  - or fetch it once on a machine with network access, "
        f"python -c \"import torchvision; torchvision.models.{arch}(weights='{weights.name}')\", "
        f"and copy {path.name} into {path.parent}/;\n"
        f"  - or set encoder.pretrained=false to train from scratch."
    )


def require_pretrained_weights(name: str, allow_download: bool = False) -> Path | None:
    """Check, before anything is built, that encoder ``name`` can get its pretrained weights.

    Returns the cache file where it is there; None for an encoder without torchvision weights
    (its builder rejects ``pretrained=True`` itself) or where ``allow_download`` lets torchvision
    fetch the file. Raises :class:`PretrainedWeightsMissing` otherwise. Reads and downloads
    nothing.
    """
    weights = _RESNETS.get(name)
    if weights is None:
        return None
    path = pretrained_weights_path(weights)
    if path.is_file():
        return path
    if allow_download:
        return None
    raise PretrainedWeightsMissing(_missing_weights_message(name, weights, path))


_RESNETS = {
    "resnet18": torchvision.models.ResNet18_Weights.IMAGENET1K_V1,
    "resnet34": torchvision.models.ResNet34_Weights.IMAGENET1K_V1,
    "resnet50": torchvision.models.ResNet50_Weights.IMAGENET1K_V1,
}


def _register_resnet(arch: str, weights: torchvision.models.WeightsEnum) -> None:
    def builder(
        in_channels: int, pretrained: bool = False, allow_download: bool = False
    ) -> Encoder:
        return _build_resnet(arch, weights, in_channels, pretrained, allow_download)

    builder.__name__ = arch
    builder.__doc__ = f"torchvision {arch}, fc removed; pretrained = {weights}."
    register_encoder(arch)(builder)


for _arch, _weights in _RESNETS.items():
    _register_resnet(_arch, _weights)


@register_encoder("resnet18_tiny")
def resnet18_tiny(
    in_channels: int, pretrained: bool = False, allow_download: bool = False
) -> Encoder:
    """ResNet with one BasicBlock per stage (the resnet18 code path, half the depth) -> 512.

    For tests of the ResNet path (conv1 replacement, 512 features); no pretrained weights.
    """
    _no_pretrained("resnet18_tiny", pretrained)
    backbone = torchvision.models.ResNet(torchvision.models.resnet.BasicBlock, [1, 1, 1, 1])
    return ResNetEncoder(backbone, in_channels, adapt=False)
