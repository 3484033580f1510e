"""Figures in the pages' prose (not in a generated block), each with the file and key it comes
from (:data:`QUOTES`); :func:`~egofusion.report.docs_tables.check` compares them."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from egofusion.report.docs_tables.pages import EVALUATION, PERFORMANCE, REAL_KITTI, STUDIES_MD
from egofusion.report.docs_tables.results import (
    BENCH,
    RESULTS,
    ROBUSTNESS_CSV,
    _arm_label,
    _main_job_repeats,
    _read_json,
    _summary_csv,
    per_sequence,
    robustness_means,
)

AMD_QUICK = "quick_amd-epyc-avx2_2026-12-17.json"
AVX512_QUICK = "quick_2026-12-16.json"


def _bench(name: str) -> Callable[[Path], dict[str, Any]]:
    return lambda root: _read_json(root, BENCH / name)


def _bench_keys(name: str, template: str, *keys: str) -> Callable[[Path], str]:
    """``template`` filled in with the top-level ``keys`` of the bench JSON ``name``."""
    return lambda root: template.format(*(_bench(name)(root)[k] for k in keys))


def _epoch_range(root: Path) -> tuple[float, float]:
    """The fewest and most seconds of the main job's epochs over the runs that did the newest
    run's work (:func:`~egofusion.report.docs_tables.results._main_job_repeats`)."""
    stages = [r[1]["stages_s"] for r in _main_job_repeats(root)]
    seconds = [next(v for k, v in st.items() if k.startswith("training_")) for st in stages]
    return min(seconds), max(seconds)


def _ahead(root: Path) -> str:
    """How far fusion is ahead of DeepVO in t_rel and r_rel, per sequence and on the mean."""
    deepvo = per_sequence(root, "fusion_vs_deepvo", "deepvo")["deepvo"]
    fusion = per_sequence(root, "fusion_vs_deepvo", "intermediate")["fusion"]

    def pct(seq: str, key: str) -> str:
        return f"{1 - fusion[seq][key] / deepvo[seq][key]:.0%}".replace("%", " %")

    return (
        f"fusion is ahead by {pct('09', 't_rel')} (09) / {pct('10', 't_rel')} (10) in t_rel and "
        f"{pct('09', 'r_rel')} (09) / {pct('10', 'r_rel')} (10) in r_rel "
        f"({pct('mean', 't_rel')} and {pct('mean', 'r_rel')} on the mean of both sequences)"
    )


def _csv_row(folder: str, arm: str) -> Callable[[Path], pd.Series]:
    def row(root: Path) -> pd.Series:
        frame = _summary_csv(root, folder)
        return frame[frame.apply(lambda r: _arm_label(frame, r) == arm, axis=1)].iloc[0]

    return row


def _robust_worst(root: Path) -> str:
    worst = robustness_means(root).drop("clean").sort_values("Δ RPE (m) mean").iloc[-1]
    return f"{worst['Δ RPE (m) mean']:+.3f} m and {worst['Δ RPE (deg) mean']:+.2f} deg"


def _robust_others(root: Path) -> str:
    frame = robustness_means(root).drop("clean").sort_values("Δ RPE (m) mean").iloc[:-1]
    return (
        f"at most {frame['Δ RPE (m) mean'].abs().max():.3f} m and "
        f"{frame['Δ RPE (deg) mean'].abs().max():.3f} deg"
    )


@dataclass(frozen=True)
class Quote:
    """A figure in a page's prose and where it comes from (whitespace is compared loosely, so
    that re-wrapping a paragraph does not break it)."""

    page: Path
    figure: str  # as the page writes it
    source: str  # the file and key, for the message
    value: Callable[[Path], str]  # the figure as the file gives it


QUOTES: tuple[Quote, ...] = (
    Quote(
        PERFORMANCE,
        "64x slower",
        f"{BENCH}/{AMD_QUICK} notes.bf16_note",
        lambda root: re.search(r"\d+x slower", _bench(AMD_QUICK)(root)["notes"]["bf16_note"]).group(
            0
        ),
    ),
    Quote(
        PERFORMANCE,
        "287 against 184 GOP/s",
        f"{BENCH}/{AMD_QUICK} gemm_peak_gops_int8, gemm_peak_gflops",
        _bench_keys(
            AMD_QUICK, "{:.0f} against {:.0f} GOP/s", "gemm_peak_gops_int8", "gemm_peak_gflops"
        ),
    ),
    Quote(
        PERFORMANCE,
        "184 GFLOP/s, with a float32 probe of 180 / 180 at its start / end",
        f"{BENCH}/{AMD_QUICK} gemm_peak_gflops, host.gemm_fp32_gflops{{,_end}}",
        lambda root: (
            "{:.0f} GFLOP/s, with a float32 probe of {:.0f} / {:.0f} at its start / end".format(
                _bench(AMD_QUICK)(root)["gemm_peak_gflops"],
                _bench(AMD_QUICK)(root)["host"]["gemm_fp32_gflops"],
                _bench(AMD_QUICK)(root)["host"]["gemm_fp32_gflops_end"],
            )
        ),
    ),
    Quote(
        PERFORMANCE,
        "from 319 to 427 s",
        f"{BENCH}/main_job_*.json stages_s.training_16_epochs of the runs that did the same work",
        lambda root: "from {:.0f} to {:.0f} s".format(*_epoch_range(root)),
    ),
    Quote(
        PERFORMANCE,
        "(442 s)",
        f"{BENCH}/{AVX512_QUICK} total_seconds",
        _bench_keys(AVX512_QUICK, "({:.0f} s)", "total_seconds"),
    ),
    Quote(
        PERFORMANCE,
        "from 0.67 to 0.84",
        f"{BENCH}/{AVX512_QUICK} flops_fraction_of_gemm_peak, _channels_last",
        _bench_keys(
            AVX512_QUICK,
            "from {:.2f} to {:.2f}",
            "flops_fraction_of_gemm_peak",
            "flops_fraction_of_gemm_peak_channels_last",
        ),
    ),
    Quote(
        PERFORMANCE,
        "about 200 ms",
        f"{BENCH}/{AVX512_QUICK} details.engine.latency_full_engine_stages_ms.model_ms",
        lambda root: "about {:.0f} ms".format(
            _bench(AVX512_QUICK)(root)["details"]["engine"]["latency_full_engine_stages_ms"][
                "model_ms"
            ]
        ),
    ),
    Quote(
        STUDIES_MD,
        "fusion is ahead by 46 % (09) / 78 % (10) in t_rel and 53 % (09) / 85 % (10) in r_rel "
        "(66 % and 73 % on the mean of both sequences)",
        f"{RESULTS}/fusion_vs_deepvo/report.md, per-sequence tables",
        _ahead,
    ),
    Quote(
        STUDIES_MD,
        "(0.2976 against 0.2693 m over",
        f"{RESULTS}/fusion_vs_deepvo/report.csv rpe_trans_mean, mean_motion_rpe_trans_mean",
        lambda root: "({:.4g} against {:.4g} m over".format(
            _csv_row("fusion_vs_deepvo", "deepvo")(root)["rpe_trans_mean"],
            _csv_row("fusion_vs_deepvo", "deepvo")(root)["mean_motion_rpe_trans_mean"],
        ),
    ),
    Quote(
        EVALUATION,
        "KISS-ICP reaches 0.1223 % t_rel and 0.01887 m RPE",
        f"{RESULTS}/batch_size/report.md, kiss_icp mean row of data.batch_size=12",
        lambda root: "KISS-ICP reaches {:.4g} % t_rel and {:.4g} m RPE".format(
            per_sequence(root, "batch_size", "12")["kiss_icp"]["mean"]["t_rel"],
            per_sequence(root, "batch_size", "12")["kiss_icp"]["mean"]["rpe_trans"],
        ),
    ),
    Quote(
        REAL_KITTI,
        "| 2,249,856.5 B |",
        f"{BENCH}/{AVX512_QUICK} cache_bytes_per_frame_full",
        _bench_keys(AVX512_QUICK, "| {:,} B |", "cache_bytes_per_frame_full"),
    ),
    Quote(
        REAL_KITTI,
        "| 72 ms per frame",
        f"{BENCH}/prep_pipeline_2026-12-16.json prep_ms_per_frame_after",
        _bench_keys(
            "prep_pipeline_2026-12-16.json", "| {:.0f} ms per frame", "prep_ms_per_frame_after"
        ),
    ),
    Quote(
        REAL_KITTI,
        "| 0.91 samples/s (fp32, batch 4)",
        f"{BENCH}/{AVX512_QUICK} train_samples_per_s_full_fp32, settings.paper_batch",
        lambda root: "| {:.2f} samples/s (fp32, batch {})".format(
            _bench(AVX512_QUICK)(root)["train_samples_per_s_full_fp32"],
            _bench(AVX512_QUICK)(root)["settings"]["paper_batch"],
        ),
    ),
    Quote(
        REAL_KITTI,
        "| 3.99 GiB (CPU) |",
        f"{BENCH}/{AVX512_QUICK} peak_rss_gib",
        _bench_keys(AVX512_QUICK, "| {:.2f} GiB (CPU) |", "peak_rss_gib"),
    ),
    Quote(
        EVALUATION,
        "+0.010 m and +0.26 deg",
        f"{ROBUSTNESS_CSV}, the mean row with the largest mean Δ RPE (m)",
        _robust_worst,
    ),
    Quote(
        EVALUATION,
        "at most 0.011 m and 0.021 deg",
        f"{ROBUSTNESS_CSV}, the other degradations' mean rows",
        _robust_others,
    ),
)
