"""Which (engine, precision) may deploy a checkpoint: the accuracy rule and the study behind it.

Every candidate runs the checkpoint's exported model on the same inputs as the torch float32
model: the raw frames of the checkpoint's test sequences through the runner's per-frame
pipeline (:class:`~egofusion.export.runner.FramePreprocessor`). The rule is two-sided, on the
outputs and on the error they integrate to:

- float32 (ONNX Runtime, OpenVINO): ``output_deviation <= PARITY_RTOL`` over every frame;
- bf16 and int8: ``output_deviation <= OUTPUT_TOLERANCE`` *and* ``|rpe_change| <=
  RPE_TOLERANCE``, where ``rpe_change`` is the larger in magnitude of the relative changes of
  test RPE translation and rotation against torch float32 on the same frames. A precision that
  moves the outputs by 85 % and happens to lower the RPE (an INT8 model of an earlier study)
  fails: a lower RPE from a different function is luck, not accuracy.

``output_deviation`` is :func:`~egofusion.export.runner.relative_error` over the frames (per
DoF, the largest absolute difference over the largest reference magnitude; the worst DoF).
The study records how many frames each figure covers, and times every candidate at batch 1 on
the same frames, so the engine it picks is chosen on the model that was timed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CANDIDATES",
    "OUTPUT_TOLERANCE",
    "PARITY_RTOL",
    "RPE_TOLERANCE",
    "accuracy_study",
    "choose",
    "load_candidates",
    "torch_engine",
    "verdict",
]

PARITY_RTOL = 1e-4  # float32 engines against torch float32
OUTPUT_TOLERANCE = 0.05  # bf16 / int8: outputs within 5 % of the reference's range
RPE_TOLERANCE = 0.05  # bf16 / int8: test RPE within +-5 % of torch float32's
#: (engine, precision, file): the model variants compared; "int8" runs the QDQ file.
CANDIDATES: tuple[tuple[str, str, str], ...] = (
    ("torch", "fp32", "eager"),
    ("torch", "bf16", "eager"),
    ("onnxruntime", "fp32", "fp32"),
    ("openvino", "fp32", "fp32"),
    ("openvino", "bf16", "fp32"),
    ("onnxruntime", "int8", "int8"),
    ("openvino", "int8", "int8"),
)

Runner = Callable[[Mapping[str, np.ndarray]], np.ndarray]


def torch_engine(model, meta, precision: str) -> Runner:
    """The deploy model in eager torch, float32 or under bf16 autocast: the reference runner."""
    import torch

    def run(feeds: Mapping[str, np.ndarray]) -> np.ndarray:
        inputs = [torch.from_numpy(np.ascontiguousarray(feeds[m])) for m in meta.feed_names]
        with torch.inference_mode():
            if precision == "bf16":
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    return model(*inputs).float().numpy()
            return model(*inputs).numpy()

    return run


def load_candidates(
    model,
    meta,
    files: Mapping[str, Path],
    candidates: Sequence[tuple[str, str, str]] = CANDIDATES,
    threads: int | None = None,
) -> dict[str, Runner]:
    """``"{engine}_{precision}" -> runner`` for each candidate (``files``: "fp32", "int8")."""
    from egofusion.export.runner import load_engine

    runners: dict[str, Runner] = {}
    for engine, precision, file in candidates:
        name = f"{engine}_{precision}"
        if engine == "torch":
            runners[name] = torch_engine(model, meta, precision)
        elif file in files:
            runners[name] = load_engine(
                files[file],
                backend=engine,
                threads=threads,
                precision="bf16" if precision == "bf16" else "fp32",
            )
    return runners


def verdict(
    name: str, output_deviation: float, frames: int, rpe_change: float | None = None
) -> tuple[bool, str]:
    """``(eligible, why)`` for candidate ``name`` (``"{engine}_{precision}"``), see the module."""
    engine, precision = name.rsplit("_", 1)
    if engine == "torch":
        return False, "reference"
    if precision == "fp32":
        ok = output_deviation <= PARITY_RTOL
        sign = "<=" if ok else ">"
        return (
            ok,
            f"output deviation {output_deviation:.2e} {sign} {PARITY_RTOL:g} ({frames} frames)",
        )
    out_ok = output_deviation <= OUTPUT_TOLERANCE
    why = (
        f"output deviation {output_deviation:.3f} {'<=' if out_ok else '>'} "
        f"{OUTPUT_TOLERANCE:g} ({frames} frames)"
    )
    if rpe_change is None:
        return False, why + "; no RPE study of this model (egofusion-export accuracy)"
    rpe_ok = abs(rpe_change) <= RPE_TOLERANCE
    why += (
        f"; test RPE change {100 * rpe_change:+.1f} % "
        f"({'within' if rpe_ok else 'outside'} +-{100 * RPE_TOLERANCE:g} %)"
    )
    return out_ok and rpe_ok, why


def choose(study: Mapping[str, Any]) -> str | None:
    """The fastest eligible candidate of an :func:`accuracy_study` result, or None."""
    ok = [(v["ms"], k) for k, v in study["variants"].items() if v.get("eligible")]
    return min(ok)[1] if ok else None


def _time_ms(run: Runner, frames: Sequence[Mapping[str, np.ndarray]]) -> float:
    run(frames[0])  # warm-up: engines compile on the first call
    times = []
    for f in frames:
        t0 = time.perf_counter()
        run(f)
        times.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(times))


def accuracy_study(
    ckpt_path: str | Path,
    work: Path,
    calib_frames: int = 64,
    data_overrides: Mapping[str, str] | None = None,
    max_frames: int | None = None,
    timing_frames: int = 8,
    candidates: Sequence[tuple[str, str, str]] = CANDIDATES,
    threads: int | None = None,
) -> dict[str, Any]:
    """Export ``ckpt_path``, quantize it to INT8 on ``calib_frames`` training frames, and run
    X

        Returns ``{"checkpoint", "test_sequences", "frames", "calibration_frames", "variants":
        {name: {rpe_trans, rpe_rot, rpe_change, output_deviation, frames, ms, eligible, why}},
        "chosen"}``.
    """
    from egofusion.data.kitti import open_sequence
    from egofusion.export.cli import build_network, load_datamodule
    from egofusion.export.export import build_deploy_model, export_onnx
    from egofusion.export.meta import check_exportable, read_checkpoint
    from egofusion.export.quantize import cache_feeds, calibration_indices, quantize_int8
    from egofusion.export.runner import FramePreprocessor, relative_error
    from egofusion.geometry import integrate_targets
    from egofusion.metrics.odometry import evaluate_trajectory

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    ck = read_checkpoint(ckpt_path)
    check_exportable(ck.config, ck.meta, where=str(ck.path))
    net = build_network(ck.config)
    net.load_state_dict(ck.network_state)
    net.eval()
    dm = load_datamodule(ck.config, dict(data_overrides or {}))
    meta = ck.meta
    if meta is None:
        from egofusion.export.meta import meta_from_parts

        w, h = dm.image_size
        meta = meta_from_parts(ck.config, dm.norm_stats, ck.target_mean, ck.target_std, (h, w))
    model = build_deploy_model(net, meta)
    files = {"fp32": export_onnx(model, meta, work / "model.onnx")}
    idx = calibration_indices(dm.splits["train"], calib_frames)
    if any(c[2] == "int8" for c in candidates):
        feeds = cache_feeds(dm.entries, idx, meta.feed_names)
        files["int8"] = quantize_int8(files["fp32"], work / "model.int8.onnx", feeds, meta)
    runners = load_candidates(model, meta, files, candidates, threads)
    preds: dict[str, dict[str, np.ndarray]] = {k: {} for k in runners}
    gts: dict[str, np.ndarray] = {}
    timing: list[Mapping[str, np.ndarray]] = []
    for seq_id in dm.test_sequences:
        seq = open_sequence(getattr(dm, "test_root", dm.dataset_root), seq_id)  # data.test_world
        pairs = [f for _, f in FramePreprocessor(seq, meta).pairs(stop=max_frames)]
        gts[seq_id] = np.asarray(seq.poses)[: len(pairs) + 1]
        timing.extend(pairs[: max(0, timing_frames - len(timing))])
        # Batches of 32 (OpenVINO, compiled for batch 1, runs them frame by frame): the batch
        # size changes a frame's result by float rounding only.
        batches = [
            {m: np.concatenate([f[m] for f in pairs[i : i + 32]]) for m in meta.feed_names}
            for i in range(0, len(pairs), 32)
        ]
        for name, run in runners.items():
            preds[name][seq_id] = np.concatenate([run(b) for b in batches]).astype(np.float64)
    n_frames = sum(len(p) for p in preds["torch_fp32"].values())
    variants: dict[str, dict[str, Any]] = {}
    for name, run in runners.items():
        per_seq = {}
        for seq_id, rel in preds[name].items():
            m = evaluate_trajectory(gts[seq_id], integrate_targets(rel), dof=3)
            per_seq[seq_id] = {"rpe_trans": m["rpe_trans"], "rpe_rot": m["rpe_rot"]}
        ref = np.concatenate(list(preds["torch_fp32"].values()))
        variants[name] = {
            "rpe_trans": float(np.mean([v["rpe_trans"] for v in per_seq.values()])),
            "rpe_rot": float(np.mean([v["rpe_rot"] for v in per_seq.values()])),
            "per_sequence": per_seq,
            "output_deviation": relative_error(np.concatenate(list(preds[name].values())), ref),
            "frames": n_frames,
            "ms": _time_ms(run, timing),
        }
    base = variants["torch_fp32"]
    for name, v in variants.items():
        change_t = v["rpe_trans"] / base["rpe_trans"] - 1.0
        change_r = v["rpe_rot"] / base["rpe_rot"] - 1.0
        v["rpe_trans_change"], v["rpe_rot_change"] = change_t, change_r
        v["rpe_change"] = change_t if abs(change_t) >= abs(change_r) else change_r
        v["eligible"], v["why"] = verdict(name, v["output_deviation"], n_frames, v["rpe_change"])
    result = {
        "checkpoint": str(ckpt_path),
        "test_sequences": list(dm.test_sequences),
        "frames": n_frames,
        "frames_per_sequence": max_frames,
        "calibration_frames": len(idx),
        "timing_frames": len(timing),
        "input_hw": list(meta.crop_hw),
        "rule": {
            "parity_rtol": PARITY_RTOL,
            "output_tolerance": OUTPUT_TOLERANCE,
            "rpe_tolerance": RPE_TOLERANCE,
        },
        "variants": variants,
    }
    result["chosen"] = choose(result)
    return result
