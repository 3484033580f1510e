"""The baseline registry: name -> the trajectories of a classical method on every test sequence."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from egofusion.constants import BASELINES

log = logging.getLogger("egofusion")


def _mean_motion(datamodule, cache_dir: Path) -> dict[str, np.ndarray]:
    from egofusion.evaluation.baselines import mean_motion_trajectory

    mean = datamodule.train_target_mean
    return {
        s: mean_motion_trajectory(mean, _frames(datamodule, s)) for s in datamodule.test_sequences
    }


def _kiss_icp(datamodule, cache_dir: Path) -> dict[str, np.ndarray]:
    from egofusion.data.kitti import open_sequence
    from egofusion.evaluation.baselines import kiss_icp_trajectory_cached

    out = {}
    for seq in datamodule.test_sequences:
        root = getattr(datamodule, "test_root", datamodule.dataset_root)  # data.test_world's
        sequence = open_sequence(root, seq, require_poses=False)
        if not sequence.has_velodyne:
            log.warning("kiss_icp: sequence %s has no velodyne scans; skipped", seq)
            continue
        # Registers only the frames the run uses (data.max_frames_per_sequence), as the ground
        # truth is capped: a capped quick run doesn't pay for the whole sequence.
        out[seq] = kiss_icp_trajectory_cached(
            sequence, Path(cache_dir), max_frames=_frames(datamodule, seq)
        )
    return out


def _frames(datamodule, seq: str) -> int:
    """Frames of a test sequence that the run uses (capped by max_frames_per_sequence)."""
    if hasattr(datamodule, "frames_used"):
        return int(datamodule.frames_used(seq))
    return len(datamodule.test_poses(seq))


# name -> runner(datamodule, cache_dir) -> {sequence: (N, 4, 4) trajectory}
BASELINE_RUNNERS: dict[str, Callable[[Any, Path], dict[str, np.ndarray]]] = {
    "mean_motion": _mean_motion,
    "kiss_icp": _kiss_icp,
}
assert set(BASELINE_RUNNERS) == set(BASELINES)


def run_baselines(names: Sequence[str], datamodule, cache_dir: Path) -> dict[str, dict]:
    """Trajectories of the named baselines on every test sequence."""
    unknown = [n for n in names if n not in BASELINE_RUNNERS]
    if unknown:
        raise ValueError(
            f"evaluation.baselines: unknown {unknown}; choose from {sorted(BASELINE_RUNNERS)}"
        )
    return {name: BASELINE_RUNNERS[name](datamodule, cache_dir) for name in names}
