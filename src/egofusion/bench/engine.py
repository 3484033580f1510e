"""The exported inference engine on this CPU: the figures ``egofusion-bench`` reports.

:func:`measure_engine` returns

- ``latency_ms_full_engine``: the whole per-frame pipeline at 219x1152 with the engine, per
  frame of a stream as a car runs it at 10 Hz: from the new frame's files (1 PNG, 1 scan) to
  its pose. The previous frame was decoded and projected when it arrived; the new image's
  decode, then flow, crop and the model are the critical path, and the new scan's depth
  projection runs beside them in a worker thread (it is the next pose's input, and loads the
  cores while this one is measured). ``latency_ms_full_engine_pair`` is the same from a pair
  of files alone (2 PNGs and 1 scan, ``FramePreprocessor.pair`` with a thread pool: both
  decodes and the projection in parallel, the projection also overlapping the flow), the
  figure earlier versions reported under the headline key; ``latency_ms_full_engine_serial``
  is the plain sum of the pair's stages, split in ``latency_full_engine_stages_ms``. The model
  runs in the fastest (engine, precision) that meets the rule of
  :mod:`egofusion.export.accuracy` for the model that was timed. That model has random
  weights, so only the float32 engines can qualify (output parity with torch float32 over
  every pair of the bench sequence); bf16 and int8 need an accuracy study of a trained
  checkpoint (``egofusion-export accuracy ckpt_path=...``), and the result says so;
- ``latency_ms_full_engine_stream``: the serial sum of the stream's stages (1 PNG per frame);
- ``engine_over_torch_fp32``: torch fp32 model time over the engine's at 219x1152, timed
  interleaved in the same rounds (> 1: the engine is faster);
- ``fps_full_engine``: frames per second of the overlapped pipeline (runner.predict_sequence's
  two stages: the next pair's read/flow/depth in a worker thread while the model runs), over
  two bounds: ``fps_full_engine_over_stage_bound`` (1000 / the slowest stage's wall ms) and
  ``fps_full_engine_over_compute_bound``, which also holds the stages to the cores they share
  (:func:`_compute_bound`);
- ``model_ms``: every (engine, precision) at the CPU preset size (27x144) and at 219x1152, with
  its parity to torch fp32. Each figure is a median with ``_min``/``_max`` over the rounds.
"""

from __future__ import annotations

import os
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from egofusion.bench.stats import spread
from egofusion.export.accuracy import CANDIDATES, torch_engine, verdict
from egofusion.hardware import available_cores

__all__ = [
    "ENGINE_KEYS",
    "build_variants",
    "measure_engine",
    "measure_engine_keys",
    "pipeline_fps",
    "settle_threads",
]

ENGINE_KEYS = ("latency_ms_full_engine", "engine_over_torch_fp32", "fps_full_engine")
FULL_SIZE = (1241, 376)  # KITTI; Eigen crop 219x1152
CPU_SIZE, CPU_SCALE = (155, 47), 0.125  # the CPU preset's frames; crop 27x144


def measure_engine_keys(
    quick: bool,
    work: Path,
    skip_precisions: tuple[str, ...] = (),
) -> dict[str, Any]:
    """:func:`measure_engine`'s dict, or ``{"engine_note": ...}`` where a runtime is missing.

    ``skip_precisions`` (those the CPU only emulates) are left out of the engine candidates.
    """
    work.mkdir(parents=True, exist_ok=True)
    try:
        out = dict(measure_engine(quick, work, skip_precisions=skip_precisions))
    except ImportError as e:  # onnx, onnxruntime or openvino is not installed
        return {"engine_note": f"engine figures left out: {e} (pip install 'egofusion[deploy]')"}
    missing = [k for k in ENGINE_KEYS if k not in out]
    if missing:
        out["engine_note"] = f"measure_engine returned no {missing}"
    return out


def _name(engine: str, precision: str) -> str:
    return f"{engine}_{precision}"


def _meta_for(entry, crop_hw: tuple[int, int]):
    from egofusion.data.cache import PrepConfig
    from egofusion.data.datasets import compute_norm_stats
    from egofusion.export.meta import EngineMeta

    stats = compute_norm_stats({"00": entry}, [("00", t) for t in range(entry.n_pairs)])
    prep = {k: v for k, v in PrepConfig().__dict__.items() if k != "degradation"}
    return EngineMeta(
        norm_stats=stats.as_dict(),
        target_mean=(0.0, 1.0, 0.0),
        target_std=(0.05, 0.3, 0.01),
        prep=prep,
        modalities=("rgb", "flow", "depth"),
        crop_hw=crop_hw,
    )


def build_variants(
    work: Path,
    tag: str,
    size,
    scale,
    n_frames: int,
    calib: int,
    threads: int,
    log,
    candidates: tuple[tuple[str, str, str], ...] = CANDIDATES,
):
    """Sequence, cache, exported fp32/int8 files and the ``candidates``' engines at one size."""
    import torch

    from egofusion.bench.data import write_bench_sequence
    from egofusion.bench.models import build_model
    from egofusion.data.cache import PrepConfig, build_sequence_cache
    from egofusion.export.export import build_deploy_model, export_onnx
    from egofusion.export.quantize import cache_feeds, quantize_int8
    from egofusion.export.runner import load_engine

    root = write_bench_sequence(work / f"{tag}_seq", n_frames=n_frames, size=size, scale=scale)
    entry = build_sequence_cache(root, "00", work / f"{tag}_cache", PrepConfig(), progress=False)
    _, _, h, w = entry.manifest["crop_box"]
    meta = _meta_for(entry, (h, w))
    torch.manual_seed(0)
    model = build_deploy_model(build_model("resnet18"), meta)
    fp32 = export_onnx(model, meta, work / f"{tag}.onnx")
    idx = [("00", t) for t in range(min(calib, entry.n_pairs))]
    int8 = quantize_int8(
        fp32, work / f"{tag}.int8.onnx", cache_feeds({"00": entry}, idx, meta.feed_names), meta
    )
    log(f"engine: {tag} {h}x{w} exported (fp32, int8 on {len(idx)} frames)")
    files = {"fp32": fp32, "int8": int8}
    runners = {}
    for engine, precision, file in candidates:
        if engine == "torch":
            runners[_name(engine, precision)] = torch_engine(model, meta, precision)
        else:
            eng = load_engine(
                files[file],
                backend=engine,
                threads=threads,
                precision="bf16" if precision == "bf16" else "fp32",
            )
            runners[_name(engine, precision)] = eng
    # Parity over every cached pair, not one frame: a stated number of frames (issue 25).
    all_feeds = list(
        cache_feeds({"00": entry}, [("00", t) for t in range(entry.n_pairs)], meta.feed_names)
    )
    return {
        "root": root,
        "entry": entry,
        "meta": meta,
        "files": files,
        "runners": runners,
        "feeds": all_feeds[0],
        "parity_feeds": all_feeds,
        "model": model,
    }


def _time_models(v: dict[str, Any], rounds: int) -> dict[str, Any]:
    """Interleaved rounds: every variant once per round, so load changes hit all alike."""
    from egofusion.export.runner import relative_error

    runners, feeds = v["runners"], v["feeds"]
    frames = v["parity_feeds"]
    ref = np.concatenate([runners["torch_fp32"](f) for f in frames])
    out: dict[str, Any] = {}
    times: dict[str, list[float]] = {k: [] for k in runners}
    for name, run in runners.items():  # warm-up (OpenVINO and oneDNN compile on first call)
        run(feeds)
        pred = np.concatenate([run(f) for f in frames])
        out[name] = {"parity": relative_error(pred, ref), "parity_frames": len(frames)}
    for _ in range(rounds):
        for name, run in runners.items():
            t = time.perf_counter()
            run(feeds)
            times[name].append(1e3 * (time.perf_counter() - t))
    for name in runners:
        out[name].update(spread("ms", times[name]))
        out[name]["over_torch_fp32"] = spread(
            "x", [a / b for a, b in zip(times["torch_fp32"], times[name], strict=True)]
        )
    out["_times"] = times
    return out


def _fraction_of_peak(run, feeds, precision: str, flops: int, rounds: int) -> dict[str, Any]:
    """``engine_model_fraction_of_peak``: each round, the GEMM peak of ``precision`` (best of 3
    products at n = 2048), then one model pass held to it, so that a pass is held to the peak
    of its own moment: a shared machine's GEMM rate moves within minutes (the AMD EPYC's quick
    file in docs/results/bench records its per-round peaks). The precision is the chosen
    engine's, which runs natively where it was the fastest."""
    from egofusion.bench.gemm import GemmTimer

    try:
        timer = GemmTimer(2048, precision)
    except RuntimeError:  # no int8 matmul in this torch: no peak to hold the pass to
        return {**spread("f", [float("nan")]), "peaks": []}
    timer.fn()
    peaks, fractions = [], []
    for _ in range(rounds):
        peaks.append(max(timer.gflops() for _ in range(3)))
        t = time.perf_counter()
        run(feeds)
        fractions.append(flops / (time.perf_counter() - t) / 1e9 / peaks[-1])
    return {**spread("f", fractions), "peaks": peaks}


def _clocks() -> tuple[float, float]:
    """(wall s, CPU s of every thread of this process)."""
    return time.perf_counter(), time.process_time()


def settle_threads(window_s: float = 0.005, busy: float = 0.1, max_s: float = 0.25) -> None:
    """Wait until this process's threads are idle: at most ``busy`` of a core over a window.

    ONNX Runtime's pool threads spin for a while after a run (session option
    ``session.intra_op.allow_spinning``, on by default), and OpenCV's may after a parallel
    loop; a stage timed right after would be charged their CPU time.
    """
    deadline = time.perf_counter() + max_s
    while time.perf_counter() < deadline:
        cpu = time.process_time()
        time.sleep(window_s)
        if time.process_time() - cpu <= busy * window_s:
            return


#: The serially timed stages and how many times each runs per pair (2 images read and cropped).
_STAGES = (("read_crop", 2), ("depth", 1), ("flow", 1), ("model", 1))


def _pipeline_latency(v: dict[str, Any], engine, repeats: int) -> dict[str, Any]:
    """Per-frame ms, split by stage: 2 PNGs read + crop, scan + depth, flow, model.

    ``stages`` holds each stage's wall ms, ``stages_cpu`` its CPU ms (core-ms): the
    ``time.process_time`` delta, which counts every thread of the process and so is one
    stage's own only because the stages run one at a time here. A stage that keeps c cores
    busy shows about c times its wall ms.
    """
    from egofusion.data.kitti import open_sequence
    from egofusion.export.runner import FramePreprocessor

    seq = open_sequence(v["root"], "00")
    prep = FramePreprocessor(seq, v["meta"])

    def once(i: int) -> tuple[dict[str, float], dict[str, float]]:
        settle_threads()  # the previous model pass's pool threads must not count as reading
        marks = [_clocks()]
        rgb, a = prep.image(i)
        _, b = prep.image(i + 1)
        marks.append(_clocks())
        depth = prep.depth(i)
        marks.append(_clocks())
        flow = prep.flow(a, b)
        marks.append(_clocks())
        pose = engine({"rgb": rgb, "flow": flow, "depth": depth})
        marks.append(_clocks())
        assert pose.shape == (1, 3)
        wall, cpu = {}, {}
        for (name, per_pair), (start, end) in zip(_STAGES, pairwise(marks), strict=True):
            wall[name] = 1e3 * (end[0] - start[0]) / per_pair  # read_crop: per image
            cpu[name] = 1e3 * (end[1] - start[1]) / per_pair
        return wall, cpu

    def concurrent(i: int, pool) -> float:
        t0 = time.perf_counter()
        pose = engine(prep.pair(i, pool))
        assert pose.shape == (1, 3)
        return 1e3 * (time.perf_counter() - t0)

    def streamed(i: int, pool) -> float:
        """Frame i+1 arrives; frame i was decoded and projected when it arrived."""
        rgb, a = prep.image(i)
        depth = prep.depth(i)
        t0 = time.perf_counter()
        next_depth = pool.submit(prep.depth, i + 1)  # the next pose's input, beside this one
        _, b = prep.image(i + 1)
        pose = engine({"rgb": rgb, "flow": prep.flow(a, b), "depth": depth})
        ms = 1e3 * (time.perf_counter() - t0)
        assert pose.shape == (1, 3)
        next_depth.result()
        return ms

    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=3, thread_name_prefix="engine-read") as pool:
        once(0)
        concurrent(0, pool)
        streamed(0, pool)
        runs, cpus, par, live = [], [], [], []
        for r in range(repeats):  # interleaved: serial stages, the pair, the stream
            i = r % (len(seq) - 1)
            wall, cpu = once(i)
            runs.append(wall)
            cpus.append(cpu)
            par.append(concurrent(i, pool))
            live.append(streamed(i, pool))
    serial = [2 * x["read_crop"] + x["depth"] + x["flow"] + x["model"] for x in runs]
    stream = [x["read_crop"] + x["depth"] + x["flow"] + x["model"] for x in runs]
    return {
        **spread("latency_ms", live),
        **spread("pair_ms", par),
        **spread("serial_ms", serial),
        **spread("stream_ms", stream),
        "stages": {f"{k}_ms": float(np.median([x[k] for x in runs])) for k in runs[0]},
        "stages_cpu": {f"{k}_ms": float(np.median([x[k] for x in cpus])) for k in cpus[0]},
    }


def _forward_flops(model, feeds, meta) -> int:
    """FLOPs of one forward pass of the deploy model on ``feeds`` (batch 1), as torch counts."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    inputs = [torch.from_numpy(np.ascontiguousarray(feeds[m])) for m in meta.feed_names]
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        model(*inputs)
    return int(counter.get_total_flops())


def _two_stages(stages_ms: dict[str, float]) -> dict[str, float]:
    """The overlapped runner's two stages per frame from the serially timed ones: preparing
    it (one image decoded and cropped, one scan projected, the flow with the previous frame)
    and the model."""
    return {
        "prepare": stages_ms["read_crop_ms"] + stages_ms["depth_ms"] + stages_ms["flow_ms"],
        "model": stages_ms["model_ms"],
    }


def _stage_bound(fps: dict[str, float], stages_ms: dict[str, float]) -> dict[str, float]:
    """``fps_full_engine_over_stage_bound``: measured frames/s over 1000 / the slowest stage.

    The bound holds where the stages have a core each; where the slowest stage already keeps
    every core busy, the other stage can only overlap by taking cycles from it, and
    :func:`_compute_bound` is the bound that can be reached.
    """
    two = _two_stages(stages_ms)
    slowest = max(two, key=two.get)
    bound = 1e3 / two[slowest]
    return {
        "fps_full_engine_stage_bound": bound,
        "fps_full_engine_stages_ms": two,
        "fps_full_engine_slowest_stage": slowest,
        "fps_full_engine_over_stage_bound": fps["fps"] / bound,
        "fps_full_engine_over_stage_bound_min": fps["fps_min"] / bound,
        "fps_full_engine_over_stage_bound_max": fps["fps_max"] / bound,
    }


def _compute_bound(
    fps: dict[str, float],
    stages_ms: dict[str, float],
    stages_cpu_ms: dict[str, float],
    cores: int,
) -> dict[str, Any]:
    """``fps_full_engine_over_compute_bound``: measured frames/s over what ``cores`` allow.

    Overlapped stages run no faster than the slowest one, 1000 / its wall ms frames/s, and
    no faster than the cores can supply the CPU time a frame needs: with the stages' CPU
    times summed to S core-ms per frame, c cores give at most c * 1000 / S frames/s. The bound
    is the lower of the two. A one-thread slowest stage on two cores leaves the other core to
    the rest, and the stage bound is the lower; a model that keeps every core busy makes the
    core-time bound the lower, and 1000 / its ms is then out of reach. ``stages_ms`` and
    ``stages_cpu_ms`` are :func:`_pipeline_latency`'s ``stages`` and ``stages_cpu``.
    """
    if cores < 1:
        raise ValueError(f"_compute_bound: cores must be >= 1, got {cores}")
    wall, cpu = _two_stages(stages_ms), _two_stages(stages_cpu_ms)
    core_ms = sum(cpu.values())
    if not core_ms > 0:
        raise ValueError(f"_compute_bound: the stages' CPU ms {cpu} sum to {core_ms}, not > 0")
    stage_bound = 1e3 / max(wall.values())
    core_bound = cores * 1e3 / core_ms
    bound = min(stage_bound, core_bound)
    return {
        "fps_full_engine_compute_bound": bound,
        "fps_full_engine_core_time_bound": core_bound,
        "fps_full_engine_bound_by": "core time" if core_bound < stage_bound else "slowest stage",
        "fps_full_engine_stages_cpu_ms": cpu,
        "fps_full_engine_cores": cores,
        "fps_full_engine_over_compute_bound": fps["fps"] / bound,
        "fps_full_engine_over_compute_bound_min": fps["fps_min"] / bound,
        "fps_full_engine_over_compute_bound_max": fps["fps_max"] / bound,
    }


def pipeline_fps(v: dict[str, Any], engine, runs: int, wrap_pairs=None) -> dict[str, Any]:
    """Steady-state frames/s of the overlapped runner (first 2 pairs excluded).

    ``wrap_pairs`` (iterator -> iterator) wraps the pairs the worker thread computes; its code
    runs in that thread (benchmarks/bench_engine_overlap.py sets the thread's priority so).
    """
    from egofusion.data.kitti import open_sequence
    from egofusion.export.runner import FramePreprocessor, overlapped

    fps = []
    for _ in range(runs):
        prep = FramePreprocessor(open_sequence(v["root"], "00"), v["meta"])
        pairs = prep.pairs() if wrap_pairs is None else wrap_pairs(prep.pairs())
        stamps = []
        for _, feeds in overlapped(pairs):
            engine(feeds)
            stamps.append(time.perf_counter())
        if len(stamps) >= 4:
            fps.append((len(stamps) - 2) / (stamps[-1] - stamps[1]))
    return spread("fps", fps)


def measure_engine(
    quick: bool = False,
    work: Path | None = None,
    *,
    settings_quick: bool | None = None,
    log=None,
    skip_precisions: tuple[str, ...] = (),
) -> dict[str, Any]:
    """The engine figures (see the module docstring); ``quick`` shrinks repeats and frames.

    ``skip_precisions`` ("bf16", "int8") leaves those candidates out: precisions this CPU only
    emulates, whose model passes at 219x1152 take seconds each. ``engine_model_fraction_of_peak``
    holds each round's model pass to the GEMM peak of its precision probed in the same round.
    """
    import tempfile

    import cv2
    import onnx  # noqa: F401  the runtimes up front: a missing one costs no sequence build
    import onnxruntime  # noqa: F401
    import openvino  # noqa: F401

    from egofusion.export.runner import load_engine

    quick = bool(quick if settings_quick is None else settings_quick)
    load_before = os.getloadavg()[0]
    log = log or (lambda msg: None)
    if work is None:
        work = Path(tempfile.mkdtemp(prefix="egofusion-engine-"))
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    threads = available_cores()
    rounds = 5 if quick else 15
    n_frames = 8 if quick else 24

    candidates = tuple(c for c in CANDIDATES if c[1] not in skip_precisions)
    cpu = build_variants(work, "cpu", CPU_SIZE, CPU_SCALE, 4, 3, threads, log, candidates)
    cpu_t = _time_models(cpu, rounds * 4)
    calib = 4 if quick else 16
    full = build_variants(work, "full", FULL_SIZE, 1.0, n_frames, calib, threads, log, candidates)
    full_t = _time_models(full, rounds)

    decisions = {}
    for name, res in full_t.items():
        if name.startswith("_"):
            continue
        ok, why = verdict(name, res["parity"], res["parity_frames"])
        decisions[name] = {"eligible": ok, "why": why}
    eligible = [n for n, d in decisions.items() if d["eligible"]]
    chosen = min(eligible, key=lambda n: full_t[n]["ms"])
    engine_name, precision = chosen.rsplit("_", 1)
    log(f"engine: chosen {chosen} ({full_t[chosen]['ms']:.1f} ms at 219x1152)")

    engine = full["runners"][chosen]
    model_flops = _forward_flops(full["model"], full["feeds"], full["meta"])
    of_peak = _fraction_of_peak(engine, full["feeds"], precision, model_flops, rounds)
    round_peaks = of_peak["peaks"]
    peak = float(np.median(round_peaks)) if round_peaks else float("nan")
    lat = _pipeline_latency(full, engine, rounds)
    # Overlapped pipeline: the model and the flow each get the cores; also try one each. Three
    # passes even when quick (a pass of 8 frames is about 2 s on 2 cores): one pass's 5 frame
    # intervals are too few for a median and a range.
    fps_runs = 3
    fps_shared = pipeline_fps(full, engine, fps_runs)
    prev = cv2.getNumThreads()
    try:
        cv2.setNumThreads(1)
        file = full["files"]["int8" if precision == "int8" else "fp32"]
        split_engine = load_engine(
            file,
            backend=engine_name,
            threads=1,
            precision="bf16" if precision == "bf16" else "fp32",
        )
        split_engine(full["feeds"])
        fps_split = pipeline_fps(full, split_engine, fps_runs)
    finally:
        cv2.setNumThreads(prev)
    best_fps, fps_config = (
        (fps_split, "1 engine thread + 1 flow thread")
        if fps_split["fps"] > fps_shared["fps"]
        else (fps_shared, f"{threads} engine threads, OpenCV default threads")
    )

    def table(t: dict[str, Any]) -> dict[str, Any]:
        return {
            k: {
                kk: round(vv, 6) if isinstance(vv, float) else vv
                for kk, vv in r.items()
                if kk in ("ms", "ms_min", "ms_max", "parity", "parity_frames")
            }
            for k, r in t.items()
            if not k.startswith("_")
        }

    return {
        "latency_ms_full_engine": lat["latency_ms"],
        "latency_ms_full_engine_min": lat["latency_ms_min"],
        "latency_ms_full_engine_max": lat["latency_ms_max"],
        "latency_ms_full_engine_pair": lat["pair_ms"],
        "latency_ms_full_engine_pair_min": lat["pair_ms_min"],
        "latency_ms_full_engine_pair_max": lat["pair_ms_max"],
        "latency_ms_full_engine_serial": lat["serial_ms"],
        "latency_ms_full_engine_serial_min": lat["serial_ms_min"],
        "latency_ms_full_engine_serial_max": lat["serial_ms_max"],
        "latency_ms_full_engine_stream": lat["stream_ms"],
        "latency_ms_full_engine_stream_min": lat["stream_ms_min"],
        "latency_ms_full_engine_stream_max": lat["stream_ms_max"],
        "latency_full_engine_stages_ms": lat["stages"],
        "latency_full_engine_stages_cpu_ms": lat["stages_cpu"],
        "engine_over_torch_fp32": full_t[chosen]["over_torch_fp32"]["x"],
        "engine_over_torch_fp32_min": full_t[chosen]["over_torch_fp32"]["x_min"],
        "engine_over_torch_fp32_max": full_t[chosen]["over_torch_fp32"]["x_max"],
        "fps_full_engine": best_fps["fps"],
        "fps_full_engine_min": best_fps["fps_min"],
        "fps_full_engine_max": best_fps["fps_max"],
        "fps_full_engine_config": fps_config,
        # The slowest stage bounds the overlapped pipeline at 1000 / its ms frames per second,
        # and the cores (the ones this process may use) at cores * 1000 / its core-ms per frame.
        **_stage_bound(best_fps, lat["stages"]),
        **_compute_bound(best_fps, lat["stages"], lat["stages_cpu"], threads),
        "engine_model_fraction_of_peak": of_peak["f"],
        "engine_model_fraction_of_peak_min": of_peak["f_min"],
        "engine_model_fraction_of_peak_max": of_peak["f_max"],
        "engine_model_gflop": model_flops / 1e9,
        "engine_peak_gflops": peak,
        "engine_peak_gflops_per_round": [round(x, 1) for x in round_peaks],
        "fps_full_engine_shared_threads": fps_shared["fps"],
        "fps_full_engine_split_threads": fps_split["fps"],
        "engine": engine_name,
        "engine_precision": precision,
        "engine_choice": decisions,
        "engine_model_ms": {"cpu_preset_27x144": table(cpu_t), "full_219x1152": table(full_t)},
        "engine_threads": threads,
        # Other processes on the machine distort every figure: the 1-minute load average.
        "engine_load_avg": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "engine_rounds": rounds,
        "engine_accuracy_note": (
            "random weights, no trained checkpoint: bf16 and int8 are not chosen on accuracy "
            "grounds; egofusion-export accuracy ckpt_path=... picks for a checkpoint"
        ),
        "engine_skipped_precisions": list(skip_precisions),
    }
