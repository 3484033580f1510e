# @package _global_
# Temporal context by a GRU: the fusion stage (`fusion=intermediate` or `fusion=early`) gives
# each pair of a window its fused features; a GRU over the window's pairs adds context, and
# the stage's head reads every pair's pose (models/temporal.py). `fusion=late` and
# `fusion=deepvo` are refused. The network's node (fusion.temporal) travels in checkpoints
# with the fusion node, so eval.py rebuilds it.
# Windows of data.window pairs; the tiny preset's 10-frame sequences need data.window=2 or 3.
fusion:
  temporal:
    _target_: egofusion.models.temporal.TemporalFusion
    _partial_: true
    kind: gru
    window: ${data.window}
    # F (1024 for two ResNet18s) -> hidden before the GRU, back to F after it.
    hidden: 256
    layers: 1
    dropout: 0.1
    # false: bidirectional, each pair sees the whole window (offline evaluation);
    # true: the pairs before it only (no added latency online).
    causal: false
data:
  window: 5
  # One window per data.window pairs: an epoch sees each pair once (as temporal=none).
  window_stride: ${data.window}
