"""The KITTI-size sequence the bench preprocesses, loads and runs end to end on.

A thin preset over :func:`egofusion.testing.kitti_fixture.write_kitti_sequence`: 1 m straight
steps, a multi-scale texture sliding 3 px per frame at 1241 px wide (scaled with the width), and
HDL-64E-like scans of ``64 * scan_azimuth`` points (121,600 by default, as a real scan).
"""

from __future__ import annotations

import os
from pathlib import Path

from egofusion.testing.kitti_fixture import (
    HDL64_AZIMUTH_STEPS,
    KITTI_SIZE,
    MULTISCALE_TEXTURE,
    write_kitti_sequence,
)

__all__ = ["write_bench_sequence"]


def write_bench_sequence(
    root: str | os.PathLike,
    n_frames: int = 8,
    size: tuple[int, int] = KITTI_SIZE,
    scale: float = 1.0,
    scan_azimuth: int = HDL64_AZIMUTH_STEPS,
    seed: int = 0,
    seq_id: str = "00",
) -> Path:
    """Write sequence ``seq_id`` under ``root``; returns ``root`` (the dataset root)."""
    write_kitti_sequence(
        root,
        seq_id,
        n_frames=n_frames,
        size=size,
        seed=seed,
        motion=(1.0, 0.0),
        scale=scale,
        n_points=64 * scan_azimuth,
        shift_px=max(1, round(3 * size[0] / KITTI_SIZE[0])),
        texture_scales=MULTISCALE_TEXTURE,
    )
    return Path(root)
