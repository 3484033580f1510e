"""Synthetic KITTI world: a procedural town rendered with Embree ray casting, written in KITTI's
odometry layout, so the whole platform runs (and is tested) without the real data set.

Stages, one file each: presets -> trajectory -> scene (+ textures) -> rig + render (+ sensors:
the LiDAR, camera and IMU noise models; imu: the 100 Hz IMU from the trajectory) -> world
(generate_world / ensure_world) -> cli (``egofusion-synth``). randomize re-dresses a sequence in
a drawn look (the randomized world: ``--randomize``, ``data.world=randomized``).
"""

from egofusion.data.synth.presets import PRESETS, SynthPreset, get_preset
from egofusion.data.synth.sensors import (
    DEFAULT_SENSOR_NOISE,
    SENSOR_NOISE,
    SensorNoise,
    get_sensor_noise,
)
from egofusion.data.synth.world import (
    MANIFEST,
    SequenceWorld,
    build_sequence,
    ensure_world,
    generate_world,
    is_complete,
    parse_sequences,
    world_dir,
)

__all__ = [
    "PRESETS",
    "SynthPreset",
    "get_preset",
    "generate_world",
    "ensure_world",
    "build_sequence",
    "SequenceWorld",
    "is_complete",
    "parse_sequences",
    "world_dir",
    "MANIFEST",
    "SENSOR_NOISE",
    "DEFAULT_SENSOR_NOISE",
    "SensorNoise",
    "get_sensor_noise",
]
