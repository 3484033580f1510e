# The embedded synthetic KITTI world (no download). It is generated on first use under
# `cache_dir` in the exact KITTI odometry layout, then preprocessed into a cache.
_target_: egofusion.data.datamodule.EgoMotionDataModule
source: synthetic
root: null
# tiny (tests, seconds) | default (CPU main job, 155x47 images) | full (KITTI sizes)
preset: default
synth_seed: 0
# The synthetic world trained on: default, or randomized (domain randomisation, Tobin et al.
# 2017: each sequence in a drawn look, textures and colours, sun, sky, haze, exposure target,
# camera gain; same geometry; synth/randomize.py, docs/DATA.md "Randomized world"). It has its
# own folder (<preset>-seed<seed>-randomized) and caches.
world: default
# The world of the test sequences: default, so a model trained on data.world=randomized is
# scored on the default world's 09 and 10, an appearance it never saw (the transfer domain
# randomisation is for); randomized scores it in its own world; null = the same as data.world.
test_world: default
cache_dir: ${oc.env:EGOFUSION_CACHE,.egofusion_cache}
# The dissertation's sequences: train on 00-08 without 03, test on 09 and 10 in order. A
# sequence in both lists stops the run. Test sequences may lack poses/NN.txt (KITTI 11-21):
# they are predicted and written, without metrics.
train_sequences: ["00", "01", "02", "04", "05", "06", "07", "08"]
test_sequences: ["09", "10"]
# Validation: val_fraction of each training sequence's frame pairs.
#   blocks: up to `val_blocks` contiguous blocks spread over the sequence (placement seeded);
#           the training pair on either side of a block is dropped, so no raw frame is read
#           by both a training and a validation sample, windows included.
#   random: the dissertation's protocol, pairs drawn at random (chunks of `window` pairs for
#           windows); a validation pair then shares its frames with its training neighbours.
val_split: blocks
val_fraction: 0.15
val_blocks: 3
# Any non-empty subset of [rgb, flow, depth] (fusion=deepvo sets [rgb]). [rgb] alone reads
# frames t and t+1 (pair_rgb is implied): a single frame holds no motion.
modalities: [rgb, flow, depth]
# Modules (my_project.imu) or .py files that register further modalities
# (egofusion.modalities.register_modality); imported before data.modalities is checked, so
# it may name theirs. Installed packages can use the entry point group egofusion.modalities.
# docs/EXTENDING.md walks through one.
modality_plugins: []
batch_size: 12
num_workers: 0
pin_memory: false
persistent_workers: false
flow_method: dis
flow_preset: medium
# RAFT state-dict file for flow_method=raft_*; null = torchvision's file in the torch hub cache.
raft_weights: null
# Resample the raw frames by this factor before preprocessing (intrinsics, crop, flow and depth
# follow); null = as recorded. target_size [W, H] fixes the crop size instead (eval.py sets it
# from the checkpoint, so data of any size is fed at the training resolution).
image_scale: null
target_size: null
# Training augmentation: the top-level augment= group (conf/augment/, docs/CONFIGURATION.md).
augment: ${augment}
# Deprecated alias of augment.rgb (ColorJitter strengths); null: the augment group's.
color_jitter: null
# A sequence without a modality (no velodyne, as KITTI 03): skip it, or error.
missing_modality: skip
max_frames_per_sequence: null
# Samples per item: frame models use 1; fusion=deepvo sets 5 (and its fusion.window follows).
window: 1
# Frames between the starts of training windows: null = 1 (a window at every pair, as DeepVO
# trains: each pair T times an epoch); temporal=gru|transformer set data.window, so an epoch
# sees each pair once, as the per-pair model's does. Validation and test windows never overlap
# but at a run's end.
window_stride: null
# Serve frame t+1 as "rgb_next" (fusion=deepvo sets it; implied by modalities=[rgb]).
pair_rgb: false
seed: ${seed}
# Set by eval.py from a checkpoint (EgoMotionDataModule.checkpoint_metadata): the training
# normalisation and target statistics, so no training sequence is opened to recompute them.
norm_stats: null
train_target_mean: null
train_target_std: null
# Robustness study: a degradation of the raw test data (set in code, never on the command line).
test_degradation: null
