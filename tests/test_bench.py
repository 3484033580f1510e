"""egofusion-bench: every measurement at a seconds-sized configuration, plus the JSON/table.

The full ``--quick`` run (minutes) is in the slow tier.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys

import pytest

from egofusion import bench, hardware
from egofusion.bench import engine, flops, gemm, stats, suite, targets
from egofusion.data.kitti import open_sequence


def test_bench_sequence_is_valid(tmp_path):
    root = bench.write_bench_sequence(
        tmp_path, n_frames=3, size=(311, 94), scale=0.25, scan_azimuth=100
    )
    seq = open_sequence(root, "00")
    assert len(seq) == 3 and seq.image_size == (311, 94) and seq.calib.scale == 0.25
    scan = seq.scan(0)
    assert scan.shape == (64 * 100, 4)
    assert seq.depth(0).max() > 0  # some points land in the image


def test_spread_and_ratios():
    assert stats.spread("k", [1.0, 3.0, 2.0, math.nan]) == {"k": 2.0, "k_min": 1.0, "k_max": 3.0}
    assert math.isnan(stats.spread("k", [])["k"])
    assert stats.paired_ratios([2.0, 3.0], [1.0, 2.0]) == [2.0, 1.5]
    assert sorted(stats.all_pair_ratios([2.0, 4.0], [1.0, 2.0])) == [1.0, 2.0, 2.0, 4.0]
    with pytest.raises(ValueError, match="2 numerators but 1"):
        stats.paired_ratios([1.0, 2.0], [1.0])
    # Every ratio is ranged; plain figures (samples/s, peaks, bytes) are not.
    assert {
        "lightning_over_plain",
        "parallel_jobs_speedup",
        "bf16_over_fp32_full",
    } <= targets.RANGED
    assert "flops_fraction_of_gemm_peak_bf16" in targets.RANGED
    assert "gemm_peak_gflops" not in targets.RANGED


def test_passes_and_atomic_json(tmp_path):
    assert bench.passes("lightning_over_plain", 0.98) is True
    assert bench.passes("latency_ms_full", 120.0) is False
    assert bench.passes("loader_over_model", math.nan) is None
    out = bench.write_json(tmp_path / "sub" / "r.json", {"a": 1.5, "b": (1, 2)})
    assert json.loads(out.read_text()) == {"a": 1.5, "b": [1, 2]}
    assert [p.name for p in out.parent.iterdir()] == ["r.json"]  # no temp file left


def test_gemm_peaks_per_precision():
    g = bench.measure_gemm_peak(n=128, repeats=2)
    assert g["gemm_peak_gflops"] > 0 and g["gemm_peak_gflops_bf16"] > 0
    # int8: a figure (with a note where it is emulated), or a note saying why torch has none.
    has_int8 = g.get("gemm_peak_gops_int8", 0) > 0
    assert has_int8 or "no int8 matmul" in g["int8_note"]
    assert not has_int8 or g["emulated"]["int8"] == ("int8_note" in g)
    assert set(g["emulated"]) == {"bf16", "int8"} & (set(g["probe"]) | {"bf16"})
    for precision, emulated in g["emulated"].items():
        # An emulated precision is measured once, at the probe size, and says so.
        assert g["sizes"][precision] == (gemm.PROBE_N if emulated else 128), precision
        assert (f"{precision}_note" in g) == emulated, precision


def test_emulated_precision_is_probed_briefly_and_left_out_of_the_long_steps(monkeypatch):
    """bf16 on a CPU without AVX-512 BF16/AMX: one probe, no bf16 training steps (issue 24)."""
    monkeypatch.setattr(hardware, "cpu_flags", lambda: frozenset({"avx2", "fma"}))
    rates = {"fp32": 100.0, "bf16": 0.25, "int8": 200.0}
    real_timer = gemm.GemmTimer
    sizes = []

    class FakeTimer(real_timer):
        def __init__(self, n, dtype):
            sizes.append((n, dtype))
            self.n, self.dtype, self.method = n, dtype, f"fake {dtype}"
            self.fn = lambda: None

        def gflops(self):
            return rates[self.dtype]

        def gflops_over(self, seconds):
            return rates[self.dtype]

    monkeypatch.setattr(gemm, "GemmTimer", FakeTimer)
    g = gemm.measure_gemm_peak(n=2048, repeats=2)
    assert g["emulated"] == {"bf16": True, "int8": False}  # int8 without VNNI beats fp32
    assert (2048, "bf16") not in sizes and (2048, "int8") in sizes
    assert g["gemm_peak_gflops_bf16"] == 0.25 and g["sizes"]["bf16"] == gemm.PROBE_N
    assert "400x slower" in g["bf16_note"] and "avx512_bf16" in g["bf16_note"]

    # Which steps run is the point here, not their speed: no emulated bf16 step is timed.
    monkeypatch.setattr(flops, "time_step", lambda v, loss_fn: 0.01)
    s = bench.BenchSettings.smoke()
    f = flops.measure_flops(s, g["emulated"])
    assert f["precisions"] == ["fp32"] and "bf16" not in f["paper"]
    assert "bf16_over_fp32_full" not in f and "bf16_training_note" in f
    assert {"bf16_over_fp32_full", "flops_fraction_of_gemm_peak_bf16"} <= targets.OPTIONAL
    # --measure-emulated keeps them.
    s = bench.BenchSettings.smoke(measure_emulated=True)
    assert "bf16_over_fp32_full" in flops.measure_flops(s, g["emulated"])


def test_bench_steps_take_their_prerequisites():
    assert suite.select_steps(None) == list(suite.STEPS)
    assert suite.select_steps(["loader"]) == ["gemm", "lightning", "flops", "prep", "loader"]
    assert suite.select_steps(["engine"]) == ["gemm", "engine"]
    with pytest.raises(ValueError, match="unknown bench steps \\['gpu'\\]"):
        suite.select_steps(["gemm", "gpu"])


def test_engine_keys_say_why_they_are_missing(tmp_path, monkeypatch):
    """Without a deploy runtime, the real engine step returns a note instead of failing."""
    import builtins

    real_import = builtins.__import__

    def no_onnx(name, *args, **kwargs):
        if name.split(".")[0] in ("onnx", "onnxruntime", "openvino"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_onnx)
    out = engine.measure_engine_keys(True, tmp_path / "e")
    assert set(out) == {"engine_note"} and "egofusion[deploy]" in out["engine_note"]


# Serially timed stages as _pipeline_latency reports them (read_crop per image, like it).
STAGE_WALL_MS = {"read_crop_ms": 5.0, "depth_ms": 4.0, "flow_ms": 41.0, "model_ms": 200.0}
FPS = {"fps": 4.0, "fps_min": 3.8, "fps_max": 4.2}


def test_compute_bound_is_core_time_where_the_model_uses_every_core():
    """A 2-thread model at 200 ms keeps both cores busy: 5 frames/s is out of reach."""
    cpu_ms = {"read_crop_ms": 5.0, "depth_ms": 4.0, "flow_ms": 51.0, "model_ms": 400.0}
    out = engine._compute_bound(FPS, STAGE_WALL_MS, cpu_ms, cores=2)
    assert out["fps_full_engine_stages_cpu_ms"] == {"prepare": 60.0, "model": 400.0}
    assert out["fps_full_engine_cores"] == 2 and out["fps_full_engine_bound_by"] == "core time"
    bound = 2 * 1000 / 460  # 4.35 frames/s, below 1000 / 200
    assert out["fps_full_engine_compute_bound"] == pytest.approx(bound)
    assert out["fps_full_engine_core_time_bound"] == pytest.approx(bound)
    assert out["fps_full_engine_over_compute_bound"] == pytest.approx(4.0 / bound)
    assert out["fps_full_engine_over_compute_bound_min"] == pytest.approx(3.8 / bound)
    assert out["fps_full_engine_over_compute_bound_max"] == pytest.approx(4.2 / bound)
    # The stage bound, unchanged, reads the same pipeline as 0.8 of 5 frames/s.
    stage = engine._stage_bound(FPS, STAGE_WALL_MS)
    assert stage["fps_full_engine_stage_bound"] == pytest.approx(5.0)
    assert stage["fps_full_engine_over_stage_bound"] == pytest.approx(0.8)
    assert out["fps_full_engine_over_compute_bound"] > stage["fps_full_engine_over_stage_bound"]


def test_compute_bound_is_the_stage_bound_where_one_thread_runs_the_longest_stage():
    """One thread per stage on 2 cores: the cores have room, the slowest stage decides."""
    out = engine._compute_bound(FPS, STAGE_WALL_MS, STAGE_WALL_MS, cores=2)
    assert out["fps_full_engine_bound_by"] == "slowest stage"
    assert out["fps_full_engine_core_time_bound"] == pytest.approx(2 * 1000 / 250)
    stage = engine._stage_bound(FPS, STAGE_WALL_MS)
    assert out["fps_full_engine_compute_bound"] == pytest.approx(5.0)
    for sfx in ("", "_min", "_max"):
        assert out[f"fps_full_engine_over_compute_bound{sfx}"] == pytest.approx(
            stage[f"fps_full_engine_over_stage_bound{sfx}"]
        )
    # On one core nothing overlaps: the bound is the serial sum of the stages.
    one = engine._compute_bound(FPS, STAGE_WALL_MS, STAGE_WALL_MS, cores=1)
    assert one["fps_full_engine_compute_bound"] == pytest.approx(1000 / 250)
    assert one["fps_full_engine_bound_by"] == "core time"
    with pytest.raises(ValueError, match="cores must be >= 1, got 0"):
        engine._compute_bound(FPS, STAGE_WALL_MS, STAGE_WALL_MS, cores=0)
    zero = dict.fromkeys(STAGE_WALL_MS, 0.0)
    with pytest.raises(ValueError, match="sum to 0.0, not > 0"):
        engine._compute_bound(FPS, STAGE_WALL_MS, zero, cores=2)


def test_compute_bound_target_is_listed_beside_the_stage_bound():
    key = "fps_full_engine_over_compute_bound"
    assert targets.TARGETS[key][:2] == (">=", 0.90)
    assert targets.TARGETS["fps_full_engine_over_stage_bound"][:2] == (">=", 0.90)
    assert key in targets.RANGED and key in targets.OPTIONAL
    assert bench.passes(key, 0.95) is True and bench.passes(key, 0.85) is False


def test_engine_stage_timing_reports_cpu_ms_and_both_bounds(tmp_path):
    """The engine step's stage timing, frames/s and bounds on a seconds-sized sequence.

    The real pipeline (files -> FramePreprocessor -> model), with the tiny encoder in eager
    torch as the engine; ``measure_engine`` itself exports at 219x1152 (test_export.py, slow).
    """
    import os

    import torch

    from egofusion.bench.models import build_model
    from egofusion.data.cache import PrepConfig, build_sequence_cache
    from egofusion.export.accuracy import torch_engine
    from egofusion.export.export import build_deploy_model

    root = bench.write_bench_sequence(
        tmp_path / "seq", n_frames=6, size=(311, 94), scale=0.25, scan_azimuth=100
    )
    entry = build_sequence_cache(root, "00", tmp_path / "cache", PrepConfig(), progress=False)
    _, _, h, w = entry.manifest["crop_box"]
    meta = engine._meta_for(entry, (h, w))
    torch.manual_seed(0)
    run = torch_engine(build_deploy_model(build_model("test_tiny"), meta), meta, "fp32")
    v = {"root": root, "meta": meta}

    lat = engine._pipeline_latency(v, run, repeats=2)
    cores = len(os.sched_getaffinity(0))
    stages = {"read_crop_ms", "depth_ms", "flow_ms", "model_ms"}
    assert set(lat["stages"]) == set(lat["stages_cpu"]) == stages
    for k in stages:  # CPU time is real and no more than the cores can give in that wall time
        assert 0 < lat["stages_cpu"][k] <= cores * lat["stages"][k] + 1.0, k
    fps = engine.pipeline_fps(v, run, runs=1)
    assert fps["fps"] > 0
    out = {
        **engine._stage_bound(fps, lat["stages"]),
        **engine._compute_bound(fps, lat["stages"], lat["stages_cpu"], cores),
    }
    assert out["fps_full_engine_compute_bound"] <= out["fps_full_engine_stage_bound"]
    assert set(out["fps_full_engine_stages_cpu_ms"]) == {"prepare", "model"}
    # The headline keys the suite lifts into the JSON, with their ranges.
    lifted = json.loads(bench.write_json(tmp_path / "e.json", suite.headline(out)).read_text())
    for key in ("fps_full_engine_over_stage_bound", "fps_full_engine_over_compute_bound"):
        lo, mid, hi = (lifted[f"{key}{sfx}"] for sfx in ("_min", "", "_max"))
        assert 0 < lo <= mid <= hi, key


@pytest.mark.slow  # about 80 s on an idle 2-core machine (subprocesses for parallel jobs, RSS)
def test_smoke_suite(tiny_cache_dir, tmp_path):
    settings = bench.BenchSettings.smoke(cache_dir=str(tiny_cache_dir))
    snapshots = []
    result = bench.run(settings, partial=snapshots.append)
    # One JSON-ready snapshot per measurement, for runs stopped part-way.
    assert [len(x["details"]) for x in snapshots] == list(range(1, len(snapshots) + 1))
    assert not snapshots[-1]["complete"] and "_entry" not in snapshots[-1]["details"]["prep"]
    bench.write_json(tmp_path / "partial.json", snapshots[-1])
    for key, (op, _, _, _) in bench.TARGETS.items():
        if key not in result:
            assert key in targets.OPTIONAL and result["notes"], key
            continue
        value = result[key]
        assert isinstance(value, float) and math.isfinite(value) and value > 0, key
        if key in bench.RANGED:
            assert result[f"{key}_min"] <= value <= result[f"{key}_max"], key
        if op is not None:
            assert result["passed"][key] in (True, False), key
    assert result["complete"] is True and "engine_note" in result["notes"]  # smoke: no engine
    assert result["latency_budget_ms"] == 100.0
    assert set(result["latency_split_ms_full"]) == {
        "read",
        "flow",
        "depth",
        "crop_normalise",
        "model",
    }
    d = result["details"]
    assert d["flops"]["paper"]["input_hw"] == [55, 288]  # Eigen crop at scale 0.25
    assert d["flops"]["cpu_preset"]["input_hw"] == [27, 144]
    if result["emulated"]["bf16"]:  # left out of the long steps, and the notes say so
        assert "bf16" not in d["flops"]["cpu_preset"] and "bf16_training_note" in result["notes"]
    else:
        assert d["flops"]["cpu_preset"]["bf16"]["precision"] == "bf16"
    assert d["lightning"]["repeats"] == len(d["lightning"]["per_repeat_ratio"]) == 2
    assert d["parallel"]["threads_per_job"] == {"pair": [1, 1], "single": 2}
    assert d["memory"]["batch_size"] == settings.rss_batch
    path = bench.write_json(tmp_path / "bench.json", result)
    assert json.loads(path.read_text())["lightning_over_plain"] == result["lightning_over_plain"]
    buf = io.StringIO()
    bench.render_table(result, file=buf)
    text = buf.getvalue()
    assert "lightning_over_plain" in text and "latency split full" in text
    assert "parallel_jobs_speedup" in text and "note: engine_note" in text


def test_module_entry_point_help():
    proc = subprocess.run(
        [sys.executable, "-m", "egofusion.bench", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and "--quick" in proc.stdout


def test_cli_bounded_run_names_the_cpu_and_what_it_emulates(tmp_path, capsys):
    """The CLI end to end, bounded in sizes, steps and precisions: seconds on every CPU.

    The full ``--quick`` bench is the benchmark's own business (minutes; issue 24: on an
    AVX2-only CPU its bf16 steps alone used to run past 20 minutes).
    """
    out = tmp_path / "smoke.json"
    argv = ["--smoke", "--only", "flops", "--json", str(out), "--threads", "1"]
    assert bench.main(argv) == 0
    result = json.loads(out.read_text())
    assert result["steps"] == ["gemm", "flops"] and result["complete"] is False
    prov = result["provenance"]
    assert prov["machine"]["cpu_model"] == result["host"]["cpu_model"] and prov["wall_s"] >= 0
    assert prov["versions"]["torch"] and set(prov) >= {"commit", "dirty", "command", "start"}
    host = result["host"]
    assert host["cpu_model"] and host["cpu_cores"] >= 1
    assert set(host["cpu_flags"]) >= {
        "avx2",
        "avx512f",
        "avx512_bf16",
        "avx512_vnni",
        "amx_bf16",
        "amx_int8",
    }
    emulated = result["emulated"]["bf16"]
    if hardware.native_precision("bf16"):
        assert not emulated  # an instruction for it: never classed as emulated
    assert ("bf16_over_fp32_full" in result) == (not emulated)
    assert result["flops_fraction_of_gemm_peak"] > 0
    assert "flops_fraction_of_gemm_peak" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench.main(["--only", "gpu"])
