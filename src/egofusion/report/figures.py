"""``python -m egofusion.report.figures``: the docs' example figures, from committed records.

Each figure shows test sequences of the default synthetic world: their ground truth (the world's
``poses/NN.txt``, generated into ``--cache-dir`` if it is not there yet) and the integrated
predictions of the default configuration's seeds 1-3, read from their records in
``docs/results/runs/seed=N/predictions/NN.txt`` (``egofusion-reproduce``):

- ``docs/figures/trajectory_09.png`` (README): the trajectories of sequence 09 (Fig. 4.4);
- ``docs/figures/rpe_10.png`` (docs/EVALUATION.md): the per-frame RPE of sequence 10 (Fig. 4.5);
- ``docs/figures/boxplots.png`` (docs/EVALUATION.md): per-segment t_rel and r_rel of 09 and 10
  (Fig. 4.6).

They are drawn by the functions that draw a run's ``plots/`` (``egofusion.evaluation.plots``),
with one curve or box per seed instead of per method, each labelled with its record's commit; the
captions name the records, so every picture is traceable to the commit, command and CPU in each
record's ``provenance.json``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from egofusion.data.kitti_text import read_poses
from egofusion.data.synth.world import ensure_world
from egofusion.evaluation.plots import (
    plot_rpe_over_time,
    plot_segment_boxplots,
    plot_trajectories,
)

__all__ = ["trajectory_figure", "rpe_figure", "boxplot_figure", "main"]

RUNS = ("seed=1", "seed=2", "seed=3")
FIGURES = Path("docs/figures")


def _predictions(records: Path, sequence: str, runs: Sequence[str]) -> dict[str, np.ndarray]:
    """``{"fusion, seed 1 (<commit>)": (N, 4, 4)}``: each record's integrated ``sequence``."""
    preds = {}
    for name in runs:
        path = records / name / "predictions" / f"{sequence}.txt"
        if not path.is_file():
            raise SystemExit(f"egofusion.report.figures: {path} is missing (no record of {name})")
        commit = json.loads((records / name / "provenance.json").read_text())["commit"][:7]
        preds[f"fusion, {name.replace('=', ' ')} ({commit})"] = read_poses(path)
    return preds


def _sequence_figure(plot, title: str, records, world, out, sequence, runs) -> Path:
    """``plot(gt, preds, out, title=...)`` of one sequence: its ground truth and each record."""
    gt = read_poses(world / "poses" / f"{sequence}.txt")
    plot(gt, _predictions(records, sequence, runs), out, title=title.format(sequence))
    return out


def trajectory_figure(
    records: Path, world: Path, out: Path, sequence: str = "09", runs: Sequence[str] = RUNS
) -> Path:
    """Ground truth and each record's integrated prediction of ``sequence``; writes ``out``."""
    title = "Sequence {}, the default configuration"
    return _sequence_figure(plot_trajectories, title, records, world, out, sequence, runs)


def rpe_figure(
    records: Path, world: Path, out: Path, sequence: str = "10", runs: Sequence[str] = RUNS
) -> Path:
    """Each record's per-frame RPE of ``sequence`` with the ground-truth velocities."""
    title = "Sequence {}: RPE per frame, the default configuration"
    return _sequence_figure(plot_rpe_over_time, title, records, world, out, sequence, runs)


def boxplot_figure(
    records: Path,
    world: Path,
    out: Path,
    sequences: Sequence[str] = ("09", "10"),
    runs: Sequence[str] = RUNS,
) -> Path:
    """Per-segment t_rel and r_rel of each record, per sequence."""
    gt = {s: read_poses(world / "poses" / f"{s}.txt") for s in sequences}
    per_seq = {s: _predictions(records, s, runs) for s in sequences}
    trajectories = {
        label: {s: per_seq[s][label] for s in sequences} for label in per_seq[sequences[0]]
    }
    plot_segment_boxplots(gt, trajectories, out)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--records", type=Path, default=Path("docs/results/runs"))
    p.add_argument("--cache-dir", type=Path, default=Path(".egofusion_cache"))
    p.add_argument("--out-dir", type=Path, default=FIGURES)
    a = p.parse_args(argv)
    world = ensure_world(a.cache_dir, "default", seed=0)
    for draw, name in (
        (trajectory_figure, "trajectory_09.png"),
        (rpe_figure, "rpe_10.png"),
        (boxplot_figure, "boxplots.png"),
    ):
        print(f"wrote {draw(a.records, world, a.out_dir / name)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
