# @package _global_
# Temporal context by a small Transformer encoder (pre-norm, sinusoidal positions over the
# window): the fusion stage (`fusion=intermediate` or `fusion=early`) gives each pair of a
# window its fused features; self-attention over the window's pairs adds context, and the
# stage's head reads every pair's pose (models/temporal.py). `fusion=late` and `fusion=deepvo`
# are refused. The network's node (fusion.temporal) travels in checkpoints with the fusion node.
# Windows of data.window pairs; the tiny preset's 10-frame sequences need data.window=2 or 3.
fusion:
  temporal:
    _target_: egofusion.models.temporal.TemporalFusion
    _partial_: true
    kind: transformer
    window: ${data.window}
    # F (1024 for two ResNet18s) -> hidden (the model width) before the encoder, back after.
    hidden: 256
    layers: 2
    heads: 4
    dropout: 0.1
    # false: full attention over the window (offline evaluation); true: masked to the past.
    causal: false
data:
  window: 5
  # One window per data.window pairs: an epoch sees each pair once (as temporal=none).
  window_stride: ${data.window}
