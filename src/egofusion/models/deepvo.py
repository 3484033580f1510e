"""DeepVO, the learned baseline (Wang et al. 2017; REFERENCE.md § DeepVO, dissertation §2.1.2).

Two consecutive RGB frames stacked to 6 channels -> FlowNetS-like conv stack -> global average
pool -> 2-layer LSTM over a window of frame pairs -> Linear -> (dx, dz, dyaw) per step.

The global average pool replaces DeepVO's flatten of the last feature map so any image size works
(the original fixes 1280x384); ``width`` scales every conv's channels for quick CPU runs.

Input: ``batch["rgb"]`` and ``batch["rgb_next"]``, each ``(B, T, 3, H, W)``, from
``SequenceWindowDataset`` with ``pair_rgb=True``. Output: ``PoseOutput(pose (B, T, 3))``.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor, nn

from egofusion.models.fusion import PoseOutput

__all__ = ["DEEPVO_CONVS", "DeepVO"]

# (out_channels, kernel, stride), FlowNetS encoder as used by DeepVO.
DEEPVO_CONVS: tuple[tuple[int, int, int], ...] = (
    (64, 7, 2),
    (128, 5, 2),
    (256, 5, 2),
    (256, 3, 1),
    (512, 3, 2),
    (512, 3, 1),
    (512, 3, 2),
    (512, 3, 1),
    (1024, 3, 2),
)


class DeepVO(nn.Module):
    """Recurrent CNN visual odometry on stacked RGB frame pairs.

    Args:
        window: frames pairs per training sample T (for the data module; ``forward`` accepts
            any T >= 1 since the LSTM is unrolled over whatever window it gets).
        lstm_hidden: LSTM units per layer (1000 in DeepVO).
        lstm_layers: stacked LSTM layers (2).
        dropout: dropout between LSTM layers and on the LSTM output.
        conv_dropout: dropout after each conv block.
        width: multiplier of the conv channels (1.0 = FlowNetS widths; e.g. 0.25 for CPU).
        pair_rgb: must be True; accepted so the model config can also tell the data module to
            serve ``rgb_next`` (``conf/fusion/deepvo.yaml`` holds both in one group).
        input_modalities: the modalities the data module must load; RGB only (the config
            uses it so that ``fusion=deepvo`` neither caches flow/depth nor drops sequences
            without LiDAR).
    """

    modalities: tuple[str, ...] = ("rgb",)
    # The key of this network in metrics.json (egofusion.pipeline.method_name).
    method_name = "deepvo"
    requires: tuple[str, ...] = ("rgb", "rgb_next")

    def __init__(
        self,
        window: int = 5,
        lstm_hidden: int = 1000,
        lstm_layers: int = 2,
        dropout: float = 0.5,
        conv_dropout: float = 0.2,
        width: float = 1.0,
    ) -> None:
        super().__init__()
        self.pair_rgb = True
        if window < 1 or lstm_layers < 1 or lstm_hidden < 1 or width <= 0:
            raise ValueError("window, lstm_layers, lstm_hidden must be >= 1 and width > 0")
        self.window = int(window)
        self.branches = {"rgb_pair": 6}
        blocks: list[nn.Module] = []
        c_in = 6
        for c_out, k, s in DEEPVO_CONVS:
            c_out = max(1, round(c_out * width))
            blocks.append(
                nn.Sequential(
                    nn.Conv2d(c_in, c_out, k, stride=s, padding=k // 2, bias=False),
                    nn.BatchNorm2d(c_out),
                    nn.LeakyReLU(0.1, inplace=True),
                    nn.Dropout(conv_dropout),
                )
            )
            c_in = c_out
        self.encoder = nn.Sequential(*blocks)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.out_features = c_in
        self.lstm = nn.LSTM(
            input_size=c_in,
            hidden_size=int(lstm_hidden),
            num_layers=int(lstm_layers),
            batch_first=True,
            dropout=float(dropout) if lstm_layers > 1 else 0.0,
        )
        self.lstm_dropout = nn.Dropout(dropout)
        self.fc = nn.Linear(int(lstm_hidden), 3)
        for m in self.encoder.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, a=0.1, mode="fan_in", nonlinearity="leaky_relu")

    def forward(self, batch: Mapping[str, Tensor]) -> PoseOutput:
        for key in self.requires:
            if key not in batch:
                raise KeyError(
                    f"DeepVO needs {key!r} but the batch has keys {sorted(batch.keys())}; "
                    f"use the window dataset with pair_rgb=True"
                )
        rgb, rgb_next = batch["rgb"], batch["rgb_next"]
        if rgb.ndim != 5 or rgb.shape[2] != 3 or rgb_next.shape != rgb.shape:
            raise ValueError(
                f"DeepVO expects rgb and rgb_next of equal shape (B, T, 3, H, W), got "
                f"{tuple(rgb.shape)} and {tuple(rgb_next.shape)}"
            )
        B, T, _, H, W = rgb.shape
        pairs = torch.cat([rgb, rgb_next], dim=2).reshape(B * T, 6, H, W)  # (B*T, 6, H, W)
        feats = self.pool(self.encoder(pairs)).flatten(1).reshape(B, T, -1)  # (B, T, C)
        hidden, _ = self.lstm(feats)  # (B, T, lstm_hidden)
        pose = self.fc(self.lstm_dropout(hidden))  # (B, T, 3)
        return PoseOutput(pose=pose)
