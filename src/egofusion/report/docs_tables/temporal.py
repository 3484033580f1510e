"""docs/CONFIGURATION.md's temporal-context cost: a training step of ``temporal=gru`` and
``temporal=transformer`` against the per-pair model's, and what the temporal layers alone take,
from the newest ``docs/results/bench/temporal_*.json`` (``python benchmarks/bench_temporal.py``)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from egofusion.report.docs_tables.augment import _load
from egofusion.report.docs_tables.formatting import _num
from egofusion.report.docs_tables.results import BENCH, _BenchFile, newest_bench_file

_KINDS = {"gru": "GRU", "transformer": "Transformer"}


def _ms(v: Mapping[str, Any], key: str) -> str:
    """``766 ms [743 .. 804]``: the median and range of ``key`` (bench.stats.spread's keys)."""
    return f"{_num(v[key])} ms [{_num(v[key + '_min'])} .. {_num(v[key + '_max'])}]"


def _x(v: Mapping[str, Any], key: str) -> str:
    """``x1.05 [0.89 .. 1.15]``."""
    return f"x{v[key]:.2f} [{v[key + '_min']:.2f} .. {v[key + '_max']:.2f}]"


def _command(f: _BenchFile) -> str:
    command = f.provenance.get("command") or "python benchmarks/bench_temporal.py"
    omp = f.provenance.get("omp_num_threads")
    return f"OMP_NUM_THREADS={omp} {command}" if omp else command


def temporal_cost(root: Path, page: Path) -> str:
    """CONFIGURATION.md's temporal "Cost" figures: steps, paired ratios, the layers alone."""
    f = newest_bench_file(root, "temporal")
    if f is None:
        return (
            f"*No `{BENCH.as_posix()}/temporal_*.json` yet "
            "(`OMP_NUM_THREADS=1 python benchmarks/bench_temporal.py`).*"
        )
    d, host = f.data, f.data.get("host") or {}
    arms, layers = d["arms"], d["temporal_layers_only"]
    h, w = d["input_hw"]
    b, t = d["batch_size"], d["window"]
    pairs = arms["none_b60"]["pairs_per_step"]
    gru, tf = arms["gru"], arms["transformer"]
    epoch = ""
    if "epoch_over_none_b12" in gru and "epoch_over_none_b12" in tf:
        epoch = (
            f" and {_x(gru, 'epoch_over_none_b12')} and {_x(tf, 'epoch_over_none_b12')} of its "
            f"epoch at {b} pairs a step (one window step against {t} of its steps)"
        )
    alone = " and ".join(
        f"{_ms(layers[k], 'fwd_bwd_ms')} ({label})" for k, label in _KINDS.items() if k in layers
    )
    features = f" on ({b}, {t}, {d['features']}) features" if d.get("features") else ""
    threads = d.get("threads", 1)
    return (
        f"`{_command(f)}` (one training step: zero_grad, forward, loss on every pair, backward, "
        f"fused AdamW; {d.get('model', 'two ResNet18s')}; {h}x{w} crop, random batches, "
        f"{threads} thread{'s' if threads != 1 else ''}; medians over {d['repeats']} "
        f"repetitions of {d['steps_per_repeat']} steps, ranges in brackets): the per-pair model "
        f"on {arms['none_b12']['pairs_per_step']} pairs {_ms(arms['none_b12'], 'step_ms')}, on "
        f"{pairs} pairs {_ms(arms['none_b60'], 'step_ms')}; `gru` on {b} windows of {t} pairs "
        f"{_ms(gru, 'step_ms')} and `transformer` {_ms(tf, 'step_ms')}, i.e. "
        f"{_x(gru, 'step_over_none_b60')} and {_x(tf, 'step_over_none_b60')} of the per-pair "
        f"model's step on the same {pairs} pairs{epoch}, ratios paired per repetition. The "
        f"temporal layers alone take {alone} forward and backward{features}; the encoders are "
        f"the rest. From {f.source(page)} on {f.cpu}; {_load(host)}."
    )
