"""``python -m egofusion.report.figures``: the README's trajectory figure, from committed records.

docs/figures/trajectory_09.png shows test sequence 09 of the default synthetic world: its ground
truth (the world's ``poses/09.txt``, generated into ``--cache-dir`` if it is not there yet) and
the integrated predictions of the default configuration's seeds 1-3, read from their records
in ``docs/results/runs/seed=N/predictions/09.txt`` (``egofusion-reproduce``). The figure's
caption in the README names those records; so the picture is traceable to the commit, command
and CPU in each record's ``provenance.json``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from egofusion.data.kitti_text import read_poses
from egofusion.data.synth.world import ensure_world
from egofusion.evaluation.plots import plot_trajectories

__all__ = ["trajectory_figure", "main"]

RUNS = ("seed=1", "seed=2", "seed=3")


def trajectory_figure(
    records: Path, world: Path, out: Path, sequence: str = "09", runs: Sequence[str] = RUNS
) -> Path:
    """Ground truth and each record's integrated prediction of ``sequence``; writes ``out``."""
    gt = read_poses(world / "poses" / f"{sequence}.txt")
    preds = {}
    for name in runs:
        path = records / name / "predictions" / f"{sequence}.txt"
        if not path.is_file():
            raise SystemExit(f"egofusion.report.figures: {path} is missing (no record of {name})")
        commit = json.loads((records / name / "provenance.json").read_text())["commit"][:7]
        preds[f"fusion, {name.replace('=', ' ')} ({commit})"] = read_poses(path)
    plot_trajectories(gt, preds, out, title=f"Sequence {sequence}, the default configuration")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--records", type=Path, default=Path("docs/results/runs"))
    p.add_argument("--cache-dir", type=Path, default=Path(".egofusion_cache"))
    p.add_argument("--out", type=Path, default=Path("docs/figures/trajectory_09.png"))
    a = p.parse_args(argv)
    world = ensure_world(a.cache_dir, "default", seed=0)
    print(f"wrote {trajectory_figure(a.records, world, a.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
