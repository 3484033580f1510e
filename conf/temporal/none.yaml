# @package _global_
# No temporal context (the default): the dissertation's per-pair model, one frame pair in, one
# pose out. `temporal=gru` or `temporal=transformer` wraps the frame fusion stage in a model
# over windows of `data.window` consecutive pairs (models/temporal.py; docs/CONFIGURATION.md,
# "Temporal context"). This option adds nothing, so its runs and checkpoints are the
# per-pair model's exactly.
