"""Robustness under degraded inputs: the dissertation's Table 4.3 and Fig. 4.9 analogue.

For each degradation the raw test images (or scans) are degraded, optical flow and depth are
recomputed from the degraded data (a separate cache keyed by the degradation), the trained
model is evaluated, and the results land in ``<run>/robustness/<key>/`` plus one table
``<run>/robustness.md`` / ``.csv`` (each metric per degradation and sequence, with deltas to
the clean run) and trajectory overlays ``<run>/plots/robustness_<seq>.png``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import hydra

from egofusion.evaluation.degrade import parse_degradations
from egofusion.evaluation.runner import write_evaluation
from egofusion.geometry import integrate_targets

log = logging.getLogger(__name__)

__all__ = ["run"]


def run(
    cfg: Any,
    trainer: Any,
    module: Any,
    datamodule: Any,
    run_dir: Path,
    names: Sequence[str],
    clean_metrics: Mapping[str, Any],
    model: str = "fusion",
) -> dict[str, dict[str, dict[str, float]]]:
    """Evaluate ``module`` under every degradation in ``names``; returns ``{key: {seq: metrics}}``.

    Args:
        cfg: the composed config (``cfg.data`` builds the degraded data modules;
            ``degrade_strength`` and ``degrade_seed`` set the strengths and the noise seed).
        clean_metrics: the clean run's metrics.json content (the ``clean`` rows).
        model: the method key of the model in ``clean_metrics``.
    """
    from egofusion.evaluation import plots, tables

    strengths = dict(cfg.get("degrade_strength") or {})
    degradations = parse_degradations(list(names), strengths, seed=int(cfg.get("degrade_seed", 0)))
    gt = {s: datamodule.test_poses(s) for s in datamodule.test_sequences}
    results: dict[str, dict[str, dict[str, float]]] = {"clean": dict(clean_metrics[model])}
    overlays: dict[str, dict[str, Any]] = {s: {} for s in gt}
    for s in gt:
        overlays[s]["clean"] = _read_clean_trajectory(run_dir, s)
    for deg in degradations:
        log.info("Robustness: %s (flow and depth recomputed from the degraded data)", deg.key)
        degraded = hydra.utils.instantiate(cfg.data, _convert_="all")
        # Set after construction: Hydra would turn the dataclass into a plain dict.
        degraded.test_degradation = deg
        trainer.test(module, datamodule=degraded, verbose=False)
        predictions = module.test_predictions()
        metrics = write_evaluation(
            run_dir,
            gt,
            predictions,
            baselines={},
            model_name=model,
            prefix=f"robustness/{deg.key}",
        )
        results[deg.key] = metrics[model]
        for s, rel in predictions.items():
            overlays[s][deg.key] = integrate_targets(rel)
    tables.write_robustness_table(results, run_dir, stem="robustness")
    plot_dir = run_dir / "plots"
    plot_dir.mkdir(parents=True, exist_ok=True)
    for s, trajectories in overlays.items():
        trajectories = {k: v for k, v in trajectories.items() if v is not None}
        plots.plot_overlay(
            gt[s],
            trajectories,
            plot_dir / f"robustness_{s}.png",
            title=f"Sequence {s}: {model} under degraded inputs",
        )
    return results


def _read_clean_trajectory(run_dir: Path, seq: str):
    from egofusion.data.kitti import read_poses

    path = Path(run_dir) / "predictions" / f"{seq}.txt"
    return read_poses(path) if path.is_file() else None
