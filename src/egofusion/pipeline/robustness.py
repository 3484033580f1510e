"""The robustness study (``degrade=[...]``): the test stage again under each degradation."""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from egofusion.pipeline.builders import build_datamodule, method_name


def robustness(
    cfg: DictConfig,
    trainer,
    module,
    datamodule,
    run_dir: Path,
    metrics: Mapping[str, Any],
    data_inputs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The robustness study (``degrade=[...]``) on the test sequences.

    ``data_inputs``: the data-module arguments the clean pass (``datamodule``) was built with
    beyond ``cfg.data``; from a checkpoint, its inputs (normalisation statistics, flow settings,
    ``image_scale``, ``target_size``). Every degraded pass is built with the same ones, so it
    differs from the clean pass in the degradation only, and opens no training sequence.
    """
    from egofusion.evaluation import robustness as rb
    from egofusion.evaluation.degrade import parse_degradations

    degradations = parse_degradations(
        list(cfg.degrade),
        dict(cfg.get("degrade_strength") or {}),
        seed=int(cfg.get("degrade_seed", 0)),
        scales=list(cfg.get("degrade_scales") or [1.0]),
    )
    started = time.time()
    results = rb.run(
        trainer,
        module,
        lambda degradation: build_datamodule(
            cfg, **dict(data_inputs or {}), test_degradation=degradation
        ),
        reference=datamodule,
        run_dir=run_dir,
        degradations=degradations,
        clean_metrics=metrics,
        model=method_name(module.model),
        rotation_angle=str(cfg.evaluation.get("rotation_angle", "atan2")),
    )
    if results:
        _record_provenance(cfg, datamodule, run_dir, started, results)
    return results


def _record_provenance(cfg, datamodule, run_dir: Path, started: float, results) -> None:
    """``robustness.json`` (results and provenance) and a provenance line in robustness.md."""
    from egofusion.atomic import atomic_write_text
    from egofusion.evaluation.runner import write_json_atomic
    from egofusion.pipeline.summary import run_provenance

    block = run_provenance(cfg, datamodule, started)
    write_json_atomic({"provenance": block, "results": results}, run_dir / "robustness.json")
    md = run_dir / "robustness.md"
    if md.is_file():
        cpu = block["machine"]["cpu_model"]
        digest = (block.get("data_digest") or {}).get("sha256", "n/a")[:16]
        commit = (block.get("commit") or "n/a")[:12] + (" (dirty)" if block.get("dirty") else "")
        line = (
            f"\n*Provenance: commit {commit}; `{block['command']}`; {cpu}; data digest "
            f"{digest}; {block['wall_s']} s. Full block: robustness.json.*\n"
        )
        atomic_write_text(md, md.read_text() + line)
