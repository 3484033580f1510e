# The DeepVO-style learned baseline (Wang et al. 2017): two consecutive RGB frames stacked to
# 6 channels -> FlowNetS-like conv stack -> 2-layer LSTM (1000 units) over a window of frame
# pairs -> 3 DoF. The data module serves windows of `window` consecutive samples.
_target_: egofusion.models.deepvo.DeepVO
window: 5
pair_rgb: true
# Sets data.modalities: DeepVO reads RGB pairs only.
input_modalities: [rgb]
lstm_hidden: 1000
lstm_layers: 2
dropout: 0.5
conv_dropout: 0.2
width: 1.0
