# Table 4.1: ReduceLROnPlateau on the validation loss, patience 5, threshold 0.5 % (relative),
# factor 0.1. Stepped once per epoch on `monitor`.
_target_: torch.optim.lr_scheduler.ReduceLROnPlateau
_partial_: true
mode: min
patience: 5
threshold: 0.005
threshold_mode: rel
factor: 0.1
