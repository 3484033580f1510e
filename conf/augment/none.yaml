# No training augmentation: no modality draws anything (plugins and imu included).
name: none
unlisted: none
