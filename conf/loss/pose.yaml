# Eq. 3.1: w_tr * mean ||p_xz - t_xz||^2 + w_rt * mean |wrap(p_yaw - t_yaw)|.
# Per-frame yaw steps are ~0.01 rad while translation steps are ~1 m, so with w_rt = 1 the
# rotation term would be drowned out; w_rt = 10 puts both terms at a similar gradient scale
# (the dissertation gives rotation the larger weight, public DeepVO code uses 100 on MSE).
# The loss trains the model; runs are compared on val/score, which no loss weight moves.
_target_: egofusion.models.loss.PoseLoss
w_tr: 1.0
w_rt: 10.0
