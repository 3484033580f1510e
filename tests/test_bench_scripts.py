"""The pieces benchmarks/ scripts share: interleaved timing, publishing a result, and the stage
split of bench_main_job.py (on a train.log written here in the real format)."""

from __future__ import annotations

import importlib.util
import json
import sys
from datetime import datetime
from pathlib import Path

import pytest

from egofusion.bench.report import publish
from egofusion.bench.timing import interleaved_ms

REPO = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_interleaved_timing_warms_up_then_alternates_the_order():
    calls: list[str] = []
    arms = {name: (lambda n=name: calls.append(n)) for name in "abc"}
    ms = interleaved_ms(arms, repeats=3, steps=2, warmup=1)
    assert calls[:3] == ["a", "b", "c"]  # one warm-up each
    timed = calls[3:]
    assert timed == [*"aabbcc", *"ccbbaa", *"aabbcc"]
    assert {k: len(v) for k, v in ms.items()} == {"a": 3, "b": 3, "c": 3}
    assert all(x >= 0 for v in ms.values() for x in v)


def test_interleaved_timing_can_keep_one_order():
    calls: list[str] = []
    interleaved_ms({n: (lambda n=n: calls.append(n)) for n in "ab"}, 2, warmup=0, alternate=False)
    assert calls == ["a", "b", "a", "b"]


def test_publish_names_the_file_by_cpu_and_day_and_adds_provenance(tmp_path, capsys):
    from egofusion.bench.suite import host_info

    result = {"benchmark": "toy", "host": host_info()}
    path = publish(result, "toy", tmp_path)
    written = json.loads(path.read_text())
    assert path.parent == tmp_path and path.name.startswith("toy_")
    assert path.name.endswith(f"_{written['provenance']['end'][:10]}.json")
    assert {"commit", "command", "machine"} <= set(written["provenance"])
    assert "loadavg_1min_end" in written["host"]
    # the machine's speed at the start and the end, so files of other hours can be compared
    assert written["host"]["gemm_fp32_gflops"] > 0 and written["host"]["gemm_fp32_gflops_end"] > 0
    assert f"wrote {path}" in capsys.readouterr().out
    assert publish(result, "toy", tmp_path, out=tmp_path / "x.json") == tmp_path / "x.json"


def _line(t: float, text: str) -> str:
    stamp = datetime.fromtimestamp(t).strftime("%Y-%m-%d %H:%M:%S,%f")[:-3]
    return f"[{stamp}][egofusion][INFO] - {text}"


def test_main_job_stages_from_a_fresh_runs_log(tmp_path):
    stages = _script("bench_main_job").stages
    t0 = datetime(2026, 12, 17, 12, 0, 0).timestamp()
    log = tmp_path / "train.log"
    log.write_text(
        "\n".join(
            [
                _line(t0, "GPU available: False, used: False"),
                # the world takes 100 s, then two sequences build in 3 s and 4 s
                _line(
                    t0 + 103, "sequence 00: built flow+depth, 400 frames in 3.0 s (133 frames/s)"
                ),
                _line(
                    t0 + 107, "sequence 01: built flow+depth, 400 frames in 4.0 s (100 frames/s)"
                ),
                "a line of a traceback, without a stamp",
                _line(t0 + 607, "`Trainer.fit` stopped: `max_epochs=16` reached."),
            ]
        )
        + "\n"
    )
    assert stages(log, end=t0 + 650) == {
        "world_generation": 100.0,
        "preprocessing": 7.0,
        "training_16_epochs": 500.0,
        "test_and_baselines": 43.0,
    }


def test_main_job_stages_refuse_a_run_that_built_no_cache(tmp_path):
    stages = _script("bench_main_job").stages
    log = tmp_path / "train.log"
    log.write_text(_line(0, "GPU available: False, used: False") + "\n")
    with pytest.raises(SystemExit, match="cache build, fit end"):
        stages(log, end=10)


def test_epoch_model_adds_the_parts_of_one_epoch():
    epoch_model = _script("bench_epoch").epoch_model
    child = {
        "train_batches_per_epoch": 60,
        "val_batches_per_epoch": 10,
        # fit: 500 ms a batch over 10 batches, 1,000 ms of it the epoch-end checkpoint writes
        "ms_per_batch": {
            "loader": {"ms": 20.0},
            "step": {"ms": 350.0},
            "fit": {"ms": 500.0},
            "validation": {"ms": 100.0},
        },
        "checkpoints_ms": {"ms": 1000.0},
    }
    e = epoch_model(child, steps=10)
    assert e["epoch_s"] == pytest.approx(60 * 0.4 + 1.0 + 10 * 0.1)
    assert e["parts_s"] == {
        "model_steps": 21.0,
        "loader": 1.2,
        "lightning_and_callbacks": 1.8,
        "checkpoint_writes": 1.0,
        "validation": 1.0,
    }
    assert sum(e["parts_s"].values()) == pytest.approx(e["epoch_s"])


@pytest.mark.slow
def test_bench_epoch_runs_on_the_tiny_world(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "epoch.json"
    subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "bench_epoch.py"),
            "--threads=1",
            "--steps=2",
            "--repeats=1",
            f"--out={out}",
            "data.preset=tiny",
            f"data.cache_dir={tmp_path / 'cache'}",
            "encoder=test_tiny",
            "data.batch_size=4",
        ],
        check=True,
        cwd=tmp_path,
    )
    result = json.loads(out.read_text())
    child = result["by_threads"]["1"]
    assert child["threads"] == child["torch_threads"] == 1 and not child["branch_threads"]
    assert child["step_speedup_over_one_thread"] == 1.0
    assert set(child["ms_per_batch"]) == {"loader", "step", "fit", "validation"}
    assert set(child["fit_options"]) == {
        "fit_no_progress_bar",
        "fit_cv2_one_thread",
        "fit_prefetched",
        "fit_no_logger",
    }
    assert child["epoch"]["epoch_s"] > 0
    assert {"commit", "machine"} <= set(result["provenance"])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice is Linux's")
def test_engine_overlap_nices_only_the_thread_that_draws_the_pairs():
    import os
    import threading

    niced = _script("bench_engine_overlap")._niced
    seen = {}

    def draw():
        seen["items"] = list(niced(5)(iter([1, 2])))
        seen["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    worker = threading.Thread(target=draw)
    worker.start()
    worker.join()
    assert seen == {"items": [1, 2], "nice": before + 5}
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before
