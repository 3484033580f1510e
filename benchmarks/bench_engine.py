"""The exported inference engine: speed of every (engine, precision), and INT8/bf16 accuracy.

Speed (no checkpoint needed; random weights, the default network)::

    OMP_NUM_THREADS=2 python benchmarks/bench_engine.py [--quick] [--json engine.json]

prints ``egofusion.export.bench.measure_engine``'s dict: model ms of torch fp32/bf16, ONNX
Runtime fp32/int8 and OpenVINO fp32/bf16/int8 at 27x144 and 219x1152, the engine chosen, the
whole-pipeline latency and the overlapped throughput.

Accuracy (a trained checkpoint; the RPE rule for bf16 and INT8)::

    OMP_NUM_THREADS=2 python benchmarks/bench_engine.py --accuracy <run>/checkpoints/best.ckpt \
        [--calib-frames 64] [--write-accuracy]

exports the checkpoint, quantizes it to INT8 on training frames of its own data config, runs
every variant with the runner on the test sequences' raw frames (09 and 10 of the checkpoint's
data), and reports test RPE (3-DoF, metrics.odometry) per variant and its change against the
torch fp32 model on the same frames. ``--write-accuracy`` stores the verdicts in
``src/egofusion/export/accuracy.json``, which ``measure_engine`` uses to pick the precision.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def accuracy_study(
    ckpt_path: str, calib_frames: int, work: Path, overrides: list[str], percentile: bool = False
) -> dict:
    import torch

    from egofusion.data.kitti import open_sequence
    from egofusion.export.bench import RPE_TOLERANCE
    from egofusion.export.cli import build_network, load_datamodule
    from egofusion.export.export import build_deploy_model, export_onnx
    from egofusion.export.meta import meta_from_parts, read_checkpoint
    from egofusion.export.quantize import cache_feeds, calibration_indices, quantize_int8
    from egofusion.export.runner import FramePreprocessor, load_engine, relative_error
    from egofusion.geometry import integrate_targets
    from egofusion.metrics.odometry import evaluate_trajectory

    args = dict(o.split("=", 1) for o in overrides)
    ck = read_checkpoint(ckpt_path)
    net = build_network(ck.config)
    net.load_state_dict(ck.network_state)
    dm = load_datamodule(ck.config, args)
    meta = ck.meta
    if meta is None:
        w, h = dm.image_size
        meta = meta_from_parts(ck.config, dm.norm_stats, ck.target_mean, ck.target_std, (h, w))
    model = build_deploy_model(net, meta)
    fp32 = export_onnx(model, meta, work / "model.onnx")
    idx = calibration_indices(dm.splits["train"], calib_frames)
    int8 = {}
    for method in ("minmax", "percentile") if percentile else ("minmax",):
        feeds = cache_feeds(dm.entries, idx, meta.modalities)
        int8[method] = quantize_int8(
            fp32, work / f"model.int8-{method}.onnx", feeds, meta, method=method
        )

    def torch_runner(precision):
        def run(feeds):
            inputs = [torch.from_numpy(feeds[m]) for m in meta.modalities]
            with torch.inference_mode():
                if precision == "bf16":
                    with torch.autocast("cpu", dtype=torch.bfloat16):
                        return model(*inputs).float().numpy()
                return model(*inputs).numpy()

        return run

    variants = {
        "torch_fp32": torch_runner("fp32"),
        "torch_bf16": torch_runner("bf16"),
        "onnxruntime_fp32": load_engine(fp32, "onnxruntime"),
        "openvino_fp32": load_engine(fp32, "openvino"),
        "openvino_bf16": load_engine(fp32, "openvino", precision="bf16"),
    }
    for method, path in int8.items():
        suffix = "" if method == "minmax" else "_percentile"
        variants[f"onnxruntime_int8{suffix}"] = load_engine(path, "onnxruntime")
        variants[f"openvino_int8{suffix}"] = load_engine(path, "openvino")

    root = dm.dataset_root
    result: dict = {
        "checkpoint": str(ckpt_path),
        "calibration_frames": len(idx),
        "test_sequences": list(dm.test_sequences),
        "variants": {},
    }
    preds: dict[str, dict[str, np.ndarray]] = {k: {} for k in variants}
    gts = {}
    for seq_id in dm.test_sequences:
        seq = open_sequence(root, seq_id)
        gts[seq_id] = np.asarray(seq.poses)
        # The raw frames once through the runner's preprocessing; every variant on the same
        # inputs, so differences are the model's alone.
        all_feeds = [f for _, f in FramePreprocessor(seq, meta).pairs()]
        # Batches of 32 (OpenVINO, compiled for batch 1, runs them frame by frame): batch
        # size does not change a frame's result beyond float rounding.
        batches = [
            {m: np.concatenate([f[m] for f in all_feeds[i : i + 32]]) for m in meta.modalities}
            for i in range(0, len(all_feeds), 32)
        ]
        for name, run in variants.items():
            preds[name][seq_id] = np.concatenate([run(b) for b in batches]).astype(np.float64)
    for name in variants:
        per_seq = {}
        for seq_id, rel in preds[name].items():
            m = evaluate_trajectory(gts[seq_id], integrate_targets(rel), dof=3)
            per_seq[seq_id] = {"rpe_trans": m["rpe_trans"], "rpe_rot": m["rpe_rot"]}
        rpe_t = float(np.mean([v["rpe_trans"] for v in per_seq.values()]))
        rpe_r = float(np.mean([v["rpe_rot"] for v in per_seq.values()]))
        parity = max(relative_error(preds[name][s], preds["torch_fp32"][s]) for s in preds[name])
        result["variants"][name] = {
            "rpe_trans": rpe_t,
            "rpe_rot": rpe_r,
            "per_sequence": per_seq,
            "parity_vs_torch_fp32": parity,
        }
    base = result["variants"]["torch_fp32"]
    for v in result["variants"].values():
        change_t = v["rpe_trans"] / base["rpe_trans"] - 1.0
        change_r = v["rpe_rot"] / base["rpe_rot"] - 1.0
        v["rpe_change"] = max(change_t, change_r)  # the worse of translation and rotation
        v["rpe_trans_change"], v["rpe_rot_change"] = change_t, change_r
        v["passes"] = v["rpe_change"] <= RPE_TOLERANCE
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", type=Path)
    p.add_argument("--work", type=Path)
    p.add_argument("--accuracy", metavar="CKPT")
    p.add_argument("--calib-frames", type=int, default=64)
    p.add_argument("--write-accuracy", action="store_true")
    p.add_argument("--percentile", action="store_true", help="also percentile calibration")
    p.add_argument("overrides", nargs="*", help="data.key=value for the checkpoint's data")
    a = p.parse_args(argv)
    work = a.work or Path(tempfile.mkdtemp(prefix="bench-engine-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if a.accuracy:
        out = accuracy_study(a.accuracy, a.calib_frames, work, a.overrides, a.percentile)
        if a.write_accuracy:
            from egofusion.atomic import atomic_write_text
            from egofusion.export.bench import ACCURACY_FILE

            keep = ("rpe_change", "rpe_trans", "rpe_rot", "passes", "parity_vs_torch_fp32")
            verdicts = {k: {kk: v[kk] for kk in keep} for k, v in out["variants"].items()}
            verdicts["_source"] = {
                "command": "python benchmarks/bench_engine.py --accuracy " + a.accuracy,
                "checkpoint": out["checkpoint"],
                "test_sequences": out["test_sequences"],
                "calibration_frames": out["calibration_frames"],
            }
            atomic_write_text(ACCURACY_FILE, json.dumps(verdicts, indent=1) + "\n")
    else:
        from egofusion.export.bench import measure_engine

        out = measure_engine(quick=a.quick, work=work, log=lambda m: print(m, file=sys.stderr))
    out["seconds"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(out, indent=1, default=float)
    if a.json:
        a.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
