# No checkpoints and no progress bar (smoke tests: `callbacks=none`).
{}
