"""The docs' example figures are drawn from records: ground truth plus each seed's run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from egofusion.data.kitti_writers import write_poses
from egofusion.report.figures import boxplot_figure, rpe_figure, trajectory_figure


def _poses(n: int, step: float) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 2, 3] = step * np.arange(n)
    return T


def test_trajectory_figure_from_records(tmp_path):
    world, records = tmp_path / "world", tmp_path / "runs"
    (world / "poses").mkdir(parents=True)
    write_poses(world / "poses" / "09.txt", _poses(20, 1.0))
    for seed in (1, 2):
        run = records / f"seed={seed}"
        (run / "predictions").mkdir(parents=True)
        write_poses(run / "predictions" / "09.txt", _poses(20, 0.9 + 0.1 * seed))
        (run / "provenance.json").write_text(json.dumps({"commit": "abcdef0123"}))
    out = trajectory_figure(records, world, tmp_path / "t.png", runs=("seed=1", "seed=2"))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit, match="seed=3/predictions/09.txt is missing"):
        trajectory_figure(records, world, tmp_path / "u.png", runs=("seed=3",))


def test_rpe_and_boxplot_figures_from_records(tmp_path):
    world, records = tmp_path / "world", tmp_path / "runs"
    (world / "poses").mkdir(parents=True)
    for seq in ("09", "10"):
        write_poses(world / "poses" / f"{seq}.txt", _poses(1200, 1.0))  # 1.2 km: segments
    for seed in (1, 2):
        run = records / f"seed={seed}"
        (run / "predictions").mkdir(parents=True)
        for seq in ("09", "10"):
            write_poses(run / "predictions" / f"{seq}.txt", _poses(1200, 0.9 + 0.1 * seed))
        (run / "provenance.json").write_text(json.dumps({"commit": "abcdef0123"}))
    runs = ("seed=1", "seed=2")
    for out in (
        rpe_figure(records, world, tmp_path / "rpe.png", runs=runs),
        boxplot_figure(records, world, tmp_path / "box.png", runs=runs),
    ):
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
