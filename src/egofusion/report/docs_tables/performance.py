"""docs/PERFORMANCE.md's blocks: every bench JSON's figures by CPU, the training-step options."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from egofusion.report.docs_tables.formatting import _md_table, _num
from egofusion.report.docs_tables.results import BENCH, COMMAND, _bench_files, _BenchFile

# egofusion-bench keys, one row each (the keys present in a file, median [min .. max]); a row
# is left out where the file has none of them. The second item says what the keys measure.
BENCH_ROWS: tuple[tuple[tuple[str, ...], str], ...] = (
    (
        ("gemm_peak_gflops", "gemm_peak_gflops_bf16", "gemm_peak_gops_int8"),
        "GEMM peaks, n = 2048",
    ),
    (
        ("train_step_fraction_of_peak", "train_step_fraction_of_peak_cpu_preset"),
        "219x1152 / 27x144",
    ),
    (
        ("flops_fraction_of_gemm_peak", "flops_fraction_of_gemm_peak_channels_last"),
        "219x1152, NCHW / channels_last",
    ),
    (("train_samples_per_s_cpu_preset_fp32", "train_samples_per_s_full_fp32"), "samples/s"),
    (("bf16_over_fp32_cpu_preset", "bf16_over_fp32_full"), "training samples/s"),
    (("lightning_over_plain",), ""),
    (("loader_over_model", "loader_over_model_paper"), ""),
    (("prep_over_flow_only",), ""),
    (("latency_ms_full", "latency_ms_cpu_preset"), "torch fp32, ms"),
    (("latency_ms_full_engine",), "ms"),
    (("engine_over_torch_fp32",), ""),
    (("engine_model_fraction_of_peak",), ""),
    (
        (
            "fps_full_engine",
            "fps_full_engine_over_stage_bound",
            "fps_full_engine_over_compute_bound",
        ),
        "",
    ),
    (("parallel_jobs_speedup",), ""),
    (("peak_rss_gib",), ""),
    (("cache_bytes_per_frame_full",), "B, 219x1152"),
    (("total_seconds",), "the whole bench run, s"),
)


def _ranged(data: Mapping[str, Any], key: str) -> str:
    value = data[key]
    if f"{key}_min" in data and f"{key}_max" in data:
        return f"{_num(value)} [{_num(data[key + '_min'])} .. {_num(data[key + '_max'])}]"
    return _num(value)


def _target(data: Mapping[str, Any], key: str) -> str:
    target = (data.get("targets") or {}).get(key)
    return "-" if target is None else f"{target['op']} {target['value']:g}"


def _bench_rows(f: _BenchFile, page: Path) -> list[list[str]]:
    d, rows = f.data, []
    if d.get("benchmark") == "egofusion-bench" or "gemm_peak_gflops" in d:
        for keys, note in BENCH_ROWS:
            present = [k for k in keys if k in d and d[k] is not None]
            if not present:
                continue
            if "gemm_peak_gflops_bf16" in present and (d.get("emulated") or {}).get("bf16"):
                note += "; bf16 emulated, probed at n = 256 on one thread (`notes.bf16_note`)"
            label = " / ".join(f"`{k}`" for k in present) + (f" ({note})" if note else "")
            value = " / ".join(_ranged(d, k) for k in present)
            if "latency_ms_full_engine" in present:
                value += _engine_stages(d)
            target = " / ".join(_target(d, k) for k in present)
            rows.append([label, value, target, f.source(page)])
        rows += _host_rows(d.get("host") or {}, f.source(page))
    elif "stages_s" in d:  # the main-job timing
        stages = ", ".join(f"{k} {v:.1f}" for k, v in d["stages_s"].items())
        rows.append(
            [
                f"{d.get('what', 'main job')}: `{d.get('command', '')}` (s)",
                f"{d['wall_s_total']:.0f}: {stages}",
                "-",
                f.source(page),
            ]
        )
    elif "prep_over_flow_only_after" in d:  # benchmarks/bench_prep_pipeline.py
        for side in ("after", "before"):
            key = f"prep_over_flow_only_{side}"
            rows.append(
                [
                    f"`{key}` (bench_prep_pipeline.py, {d['frames']} frames)",
                    f"{_ranged(d, key)}, {_num(d[f'prep_ms_per_frame_{side}'])} ms per frame, "
                    f"flow {_num(d['flow_ms_per_pair'])} ms per pair",
                    ">= 0.8" if side == "after" else "-",
                    f.source(page),
                ]
            )
    return rows


def _host_rows(host: Mapping[str, Any], source: str) -> list[list[str]]:
    """The machine while a file was made: load average and float32 GEMM speed, start / end."""
    rows = []
    for key, label in (
        ("loadavg_1min", f"load average (1 min) at the start / end, {host.get('torch_threads')} "
         "torch threads"),
        ("gemm_fp32_gflops", "float32 GEMM at the start / end, GFLOP/s (n = 1024: the "
         "machine's speed at the time)"),
    ):  # fmt: skip
        if host.get(key) is not None:
            end = host.get(f"{key}_end")
            value = _num(host[key]) + (f" / {_num(end)}" if end is not None else "")
            rows.append([label, value, "-", source])
    return rows


def _bench_table(header: list[str], rows: list[list[str]], align: str, files: str) -> str:
    """A Markdown table and the line naming the bench files (``files``, a glob) it is from."""
    lines = _md_table(header, rows, align)
    lines += ["", f"*From `{BENCH.as_posix()}/{files}` (`{COMMAND}`).*"]
    return "\n".join(lines)


def _engine_stages(d: Mapping[str, Any]) -> str:
    """``; onnxruntime fp32, stages: model 200, flow 43 ms`` from the engine step's details."""
    engine = (d.get("details") or {}).get("engine") or {}
    stages = engine.get("fps_full_engine_stages_ms") or engine.get("latency_full_engine_stages_ms")
    if not stages:
        return ""
    what = " ".join(str(engine[k]) for k in ("engine", "engine_precision") if engine.get(k))
    parts = ", ".join(f"{k.removesuffix('_ms')} {_num(v)}" for k, v in stages.items())
    return f"; {what + ', ' if what else ''}stages: {parts} ms"


def bench_by_cpu(root: Path, page: Path) -> str:
    """PERFORMANCE.md's figures: every committed bench JSON's keys, one table per CPU."""
    by_cpu: dict[str, list[list[str]]] = {}
    for f in _bench_files(root):
        rows = _bench_rows(f, page)
        if rows:
            by_cpu.setdefault(f.cpu, []).extend(rows)
    lines: list[str] = []
    for cpu, rows in by_cpu.items():
        lines += [f"**{cpu}**", ""]
        lines += _md_table(
            ["figure", "median [min .. max]", "target", "source (commit, date)"], rows, "lrrl"
        )
        lines.append("")
    lines.append(f"*From `{BENCH.as_posix()}/*.json` (`{COMMAND}`).*")
    return "\n".join(lines)


def train_step_options(root: Path, page: Path) -> str:
    """PERFORMANCE.md's table of training-step options (benchmarks/bench_train_step.py)."""
    rows = []
    for f in _bench_files(root):
        d = f.data
        if d.get("benchmark") != "bench_train_step":
            continue
        h, w = d["input_hw"]
        eager = d["options"].get("eager", {})
        for name, o in d["options"].items():
            if name == "eager":
                continue
            compile_s = (d.get("compile_s") or {}).get(name)
            extra = f", plus {compile_s:.1f} s to compile" if compile_s else ""
            rows.append(
                [
                    f"{h}x{w}, batch {d['batch_size']} (eager step {_num(eager.get('step_ms'))} ms)",
                    f"`{name}`",
                    f"{_ranged(o, 'speedup_over_eager')}{extra}",
                    o.get("faster_in", "-"),
                    f.source(page),
                ]
            )
    header = ["input", "option", "speed-up over eager", "faster in", "source (commit, date)"]
    return _bench_table(header, rows, "llrrl", "train_step_*.json")


def epoch_parts(root: Path, page: Path) -> str:
    """PERFORMANCE.md's table of the main job's epoch by part (benchmarks/bench_epoch.py)."""
    parts = ("model_steps", "loader", "lightning_and_callbacks", "checkpoint_writes", "validation")
    rows = []
    for f in _bench_files(root):
        d = f.data
        if d.get("benchmark") != "bench_epoch":
            continue
        for threads, child in d["by_threads"].items():
            branch = child.get("branch_threads", False)
            epoch = child["epoch"]
            options = ", ".join(
                f"{k.removeprefix('fit_')} x{_num(v['speedup_over_fit'])}"
                for k, v in child.get("fit_options", {}).items()
            )
            rows.append(
                [
                    f"{threads} ({'branch threads' if branch else 'one branch after the other'})",
                    _num(epoch["epoch_s"]),
                    *(_num(epoch["parts_s"][p]) for p in parts),
                    options,
                    f.source(page),
                ]
            )
    header = [
        "threads",
        "epoch (s)",
        "model steps",
        "loader",
        "Lightning, callbacks",
        "checkpoints",
        "validation",
        "fit without (speed-up)",
        "source (commit, date)",
    ]
    return _bench_table(header, rows, "lrrrrrrll", "epoch_*.json")


def engine_overlap(root: Path, page: Path) -> str:
    """PERFORMANCE.md's table of the engine pipeline's overlap options
    (benchmarks/bench_engine_overlap.py): frames/s per arm against today's runner."""
    rows = []
    for f in _bench_files(root):
        d = f.data
        if d.get("benchmark") != "bench_engine_overlap":
            continue
        bound = (
            f"{_num(d['stage_bound_fps'])} (1000 / {_num(d['model_ms_alone']['spin']['ms'])} ms)"
        )
        for arm, a in d["arms"].items():
            rows.append(
                [
                    f"`{arm}`",
                    _ranged(a, "fps"),
                    _ranged(a, "over_today"),
                    a["faster_in"],
                    bound,
                    f.source(page),
                ]
            )
    header = [
        "arm",
        "frames/s",
        "over today",
        "faster in",
        "stage bound, frames/s",
        "source (commit, date)",
    ]
    return _bench_table(header, rows, "lrrrrl", "engine_overlap_*.json")
