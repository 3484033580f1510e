seed: 2
monitor: val/score
optimized_metric: val/score
ckpt_path: null
resume: false
save_last: auto
threads: 1
aux_loss_weight: 0.1
channels_last: false
compile: false
degrade: []
degrade_strength: {}
degrade_scales:
- 1
degrade_seed: 0
evaluation:
  baselines:
  - mean_motion
  - kiss_icp
  test_ckpt: best
  rotation_angle: atan2
data:
  _target_: egofusion.data.datamodule.EgoMotionDataModule
  source: synthetic
  root: null
  preset: default
  synth_seed: 0
  world: default
  test_world: default
  cache_dir: .egofusion_cache
  train_sequences:
  - '00'
  - '01'
  - '02'
  - '04'
  - '05'
  - '06'
  - '07'
  - '08'
  test_sequences:
  - '09'
  - '10'
  val_split: blocks
  val_fraction: 0.15
  val_blocks: 3
  modalities:
  - rgb
  modality_plugins: []
  batch_size: 12
  num_workers: 0
  pin_memory: false
  persistent_workers: false
  flow_method: dis
  flow_preset: medium
  raft_weights: null
  image_scale: null
  target_size: null
  augment:
    name: dissertation
    unlisted: declared
    rgb:
      brightness: 0.2
      contrast: 0.2
      saturation: 0.2
  color_jitter: null
  missing_modality: skip
  max_frames_per_sequence: null
  window: 5
  window_stride: null
  pair_rgb: true
  seed: 2
  norm_stats: null
  train_target_mean: null
  train_target_std: null
  test_degradation: null
augment:
  name: dissertation
  unlisted: declared
  rgb:
    brightness: 0.2
    contrast: 0.2
    saturation: 0.2
encoder:
  _target_: egofusion.models.encoders.build_encoder
  _partial_: true
  name: resnet18
  pretrained: false
  allow_download: false
fusion:
  _target_: egofusion.models.deepvo.DeepVO
  window: 5
  lstm_hidden: 1000
  lstm_layers: 2
  dropout: 0.5
  conv_dropout: 0.2
  width: 1.0
loss:
  _target_: egofusion.models.loss.PoseLoss
  w_tr: 1.0
  w_rt: 10.0
callbacks:
  model_checkpoint:
    _target_: egofusion.training.checkpoint.BestCheckpoint
    dirpath: ./checkpoints
    filename: best
    monitor: val/score
    mode: min
    save_top_k: 1
    save_last: false
    save_weights_only: true
    auto_insert_metric_name: false
  last_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: ./checkpoints
    filename: last
    monitor: null
    save_top_k: 1
    save_weights_only: false
    enable_version_counter: false
  progress_bar:
    _target_: lightning.pytorch.callbacks.RichProgressBar
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 0.0001
  weight_decay: 0.01
  fused: true
scheduler:
  _target_: torch.optim.lr_scheduler.ReduceLROnPlateau
  _partial_: true
  mode: min
  patience: 5
  threshold: 0.005
  threshold_mode: rel
  factor: 0.1
trainer:
  _target_: lightning.pytorch.Trainer
  accelerator: cpu
  devices: 1
  precision: 32-true
  max_epochs: 16
  deterministic: false
  log_every_n_steps: 10
  gradient_clip_val: null
  num_sanity_val_steps: 0
  limit_train_batches: null
  limit_val_batches: null
  limit_test_batches: null
  enable_model_summary: true
logger:
  _target_: egofusion.training.loggers.TensorBoardLogger
  save_dir: .
  name: ''
  version: ''
  default_hp_metric: false
  epoch_axis: true
  drop:
  - epoch
  tags:
    train/loss_epoch: loss/train
    val/loss: loss/val
    val/score: metrics/val/score
    val/rpe_trans: metrics/val/rpe_trans
    val/rpe_rot: metrics/val/rpe_rot
    train/loss_step: step/train_loss
