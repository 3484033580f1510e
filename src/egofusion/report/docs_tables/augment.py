"""docs/CONFIGURATION.md's augmentation figures: what recomputing the flow would cost, how much
the degradations change DIS flow, and each arm's cost a sample, from the newest
``docs/results/bench/augment_*.json`` (``python benchmarks/bench_augment.py``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from egofusion.report.docs_tables.formatting import _num
from egofusion.report.docs_tables.results import BENCH, newest_bench_file

# 1-minute load average at or above which a timing is said to come from a shared machine: the
# bench runs one thread, so anything above one runnable process besides it competes for cores.
LOADED = 1.0


def _ranged(v: Mapping[str, float]) -> str:
    return f"{_num(v['median'])} ({_num(v['min'])}-{_num(v['max'])})"


def _flow_change(d: Mapping[str, Any]) -> tuple[str, float]:
    """``0.15/0.18 px (brightness_contrast 0.3/0.6), ...`` and the largest RMS change."""
    by_kind: dict[str, list[tuple[float, float]]] = {}
    for c in d["flow_change_rms_px"].values():
        by_kind.setdefault(c["kind"], []).append((c["strength"], c["rms_px"]))
    parts = []
    for kind, pairs in by_kind.items():
        pairs.sort()
        rms = "/".join(f"{px:.2f}" for _, px in pairs)
        strengths = "/".join(f"{s:g}" for s, _ in pairs)
        parts.append(f"{rms} px ({kind} {strengths})")
    return ", ".join(parts), max(px for pairs in by_kind.values() for _, px in pairs)


def _covers(d: Mapping[str, Any], largest: float) -> str:
    """What the ``strong`` arm's flow noise, as the bench ran it, is set against."""
    noise = ((d.get("flow_augment") or {}).get("strong") or {}).get("noise")
    if not noise:
        return "stands in for the flow error that degraded images cause, against"
    lo, hi = noise["std"]
    verb = "covers" if hi >= largest else "falls short of"
    return (
        f"stands in for the flow error that degraded images cause: `strong`'s std "
        f"[{lo:g}, {hi:g}] px (p {noise['p']:g}) {verb}"
    )


def _load(host: Mapping[str, Any]) -> str:
    start, end = host.get("loadavg_1min"), host.get("loadavg_1min_end")
    if start is None:
        return "load not recorded"
    cores = host.get("cpus") or host.get("cpu_cores")
    figures = f"1-minute load average {_num(start)} at the start, {_num(end)} at the end" + (
        f", on {cores} cores" if cores else ""
    )
    loaded = max(start, end if end is not None else -math.inf) >= LOADED
    return f"timed on a shared machine ({figures})" if loaded else f"timed idle ({figures})"


def augment_figures(root: Path, page: Path) -> str:
    """CONFIGURATION.md's "Flow: noise, not recomputation" and "Cost" bullets."""
    f = newest_bench_file(root, "augment")
    if f is None:
        return (
            f"*No `{BENCH.as_posix()}/augment_*.json` yet (`python benchmarks/bench_augment.py`).*"
        )
    d, host = f.data, f.data.get("host") or {}
    h, w = d["crop_hw"]
    dis = d["dis_ms_per_pair"]
    small, (big_size, big) = (
        dis[f"{w}x{h}"],
        next((k, v) for k, v in dis.items() if k != f"{w}x{h}"),
    )
    change, largest = _flow_change(d)
    pairs = next(iter(d["flow_change_rms_px"].values()))["pairs"]
    ms = d["ms_per_sample"]
    arms = ", ".join(
        f"`{arm}` {_ranged(v)} ms" + (" a sample" if i == 0 else "")
        for i, (arm, v) in enumerate(ms.items())
    )
    modalities = " + ".join(d.get("modalities") or ["rgb", "flow", "depth"])
    return "\n".join(
        [
            "- **Flow: noise, not recomputation.** The flow is cached, computed once with DIS on "
            "the clean full frames. Recomputing it from the augmented pair would need the "
            "uncropped frames (the cache keeps the crops, so borders would differ from the "
            "validation and test flow) and costs one DIS run per training sample in the "
            f"loader's process: {_num(small['median'])} ms a pair at the CPU preset's {w}x{h} "
            f"crop but {_num(big['median'])} ms at a KITTI-size {big_size} crop (medians of "
            f"{small['reps']} and {big['reps']} runs). Noise {_covers(d, largest)} the RMS change "
            f"of DIS flow that the degradations cause on the {d.get('world', 'tiny')} world "
            f"({pairs} frame pairs): {change}.",
            f"- **Cost** (`{f.provenance.get('command', 'python benchmarks/bench_augment.py')}`, "
            f"{d.get('threads', 1)} thread, {d.get('world', 'tiny')} world's {w}x{h} crop, "
            f"{modalities}, {d['reps']} repetitions of {d['samples_per_rep']} samples, median "
            f"(range)): {arms}. From {f.source(page)} on {f.cpu}; {_load(host)}.",
        ]
    )
