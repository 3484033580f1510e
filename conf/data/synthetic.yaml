# The embedded synthetic KITTI world (no download). It is generated on first use under
# `cache_dir` in the exact KITTI odometry layout, then preprocessed into a cache.
_target_: egofusion.data.datamodule.EgoMotionDataModule
source: synthetic
root: null
# tiny (tests, seconds) | default (CPU main job, 155x47 images) | full (KITTI sizes)
preset: default
synth_seed: 0
cache_dir: ${oc.env:EGOFUSION_CACHE,.egofusion_cache}
# The dissertation's split: train on 00-08 without 03, 15 % of each training sequence's
# frames drawn at random for validation, test on 09 and 10 in order.
train_sequences: ["00", "01", "02", "04", "05", "06", "07", "08"]
test_sequences: ["09", "10"]
val_fraction: 0.15
# Any non-empty subset of [rgb, flow, depth] (fusion=deepvo sets [rgb]).
modalities: ${oc.select:fusion.input_modalities,[rgb,flow,depth]}
batch_size: 12
num_workers: 0
pin_memory: false
persistent_workers: false
flow_method: dis
flow_preset: medium
color_jitter: {brightness: 0.2, contrast: 0.2, saturation: 0.2}
# A sequence without a modality (no velodyne, as KITTI 03): skip it, or error.
missing_modality: skip
max_frames_per_sequence: null
# Set by sequence models (fusion=deepvo); frame models use windows of 1.
window: ${oc.select:fusion.window,1}
pair_rgb: ${oc.select:fusion.pair_rgb,false}
seed: ${seed}
