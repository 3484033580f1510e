"""The pages with generated blocks, and which function writes each block (:data:`BLOCKS`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from egofusion.report.docs_tables.augment import augment_figures
from egofusion.report.docs_tables.imu import imu_drift
from egofusion.report.docs_tables.performance import (
    bench_by_cpu,
    engine_overlap,
    epoch_parts,
    train_step_options,
)
from egofusion.report.docs_tables.readme import fresh_clone, main_job_table, results_at_a_glance
from egofusion.report.docs_tables.results import STUDIES
from egofusion.report.docs_tables.studies import _study_block, provenance_table, robustness_table
from egofusion.report.docs_tables.temporal import temporal_cost
from egofusion.report.docs_tables.world import world_generation

README, STUDIES_MD = Path("README.md"), Path("docs/STUDIES.md")
EVALUATION, PERFORMANCE = Path("docs/EVALUATION.md"), Path("docs/PERFORMANCE.md")
REAL_KITTI = Path("docs/REAL_KITTI.md")
DATA, CONFIGURATION = Path("docs/DATA.md"), Path("docs/CONFIGURATION.md")

# (page, block name) -> generator(root, page) -> the block's text.
BLOCKS: dict[tuple[Path, str], Callable[[Path, Path], str]] = {
    (README, "main-job-table"): main_job_table,
    (README, "fresh-clone"): fresh_clone,
    (README, "results-at-a-glance"): results_at_a_glance,
    **{(STUDIES_MD, f"study:{s}"): _study_block(s) for s in (x.folder for x in STUDIES)},
    (STUDIES_MD, "provenance"): provenance_table,
    (EVALUATION, "robustness"): robustness_table,
    (PERFORMANCE, "bench-by-cpu"): bench_by_cpu,
    (PERFORMANCE, "train-step-options"): train_step_options,
    (PERFORMANCE, "epoch-parts"): epoch_parts,
    (PERFORMANCE, "engine-overlap"): engine_overlap,
    (PERFORMANCE, "world-generation"): world_generation,
    (DATA, "imu-drift"): imu_drift,
    (CONFIGURATION, "augment-figures"): augment_figures,
    (CONFIGURATION, "temporal-cost"): temporal_cost,
}
PAGES: tuple[Path, ...] = tuple(dict.fromkeys(p for p, _ in BLOCKS))
