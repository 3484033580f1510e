"""``egofusion-export``: checkpoint -> deployable model, and the runner on KITTI sequences.

Three commands, ``key=value`` arguments (as the other egofusion commands take overrides)::

    egofusion-export ckpt_path=<run>/checkpoints/best.ckpt format=onnx|torchscript [out=...]
        [int8=true] [calib_frames=64] [data.cache_dir=...] [data.root=...]
    egofusion-export run model=model.onnx root=<kitti root> sequences=09,10 out=<folder>
        [backend=auto|onnxruntime|openvino|torchscript] [precision=fp32|bf16] [threads=N]
    egofusion-export accuracy ckpt_path=<run>/checkpoints/best.ckpt [out=<ckpt>.accuracy.json]
        [calib_frames=64] [max_frames=N] [data.cache_dir=...] [data.root=...]

``out`` defaults to the checkpoint's name with ``.onnx`` / ``.pt``. ``int8=true`` also writes
``<out stem>.int8.onnx``, calibrated on training frames of the checkpoint's own data config.
A checkpoint without ``ckpt["egofusion"]`` metadata (older runs) gets its normalisation
statistics recomputed from that data config (the data module's training split); ``data.*``
arguments override the stored data config (e.g. a different ``data.cache_dir``). ``accuracy``
runs every (engine, precision) on the checkpoint's test sequences and writes which may deploy
it and the fastest of those (export/accuracy.py: a two-sided rule on outputs and test RPE).

This is the only module of egofusion.export that touches Hydra: it instantiates the network
from the checkpoint's config. The library functions take the network and the metadata.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any

log = logging.getLogger("egofusion.export")

USAGE = "\n\n".join(__doc__.split("\n\n")[1:4])
_TRUE = {"1", "true", "yes", "on"}


def parse_args(argv: list[str]) -> tuple[str, dict[str, str]]:
    """``[command] key=value ...`` -> (command, {key: value}); command is "export" or "run"."""
    command = "export"
    if argv and "=" not in argv[0]:
        command = argv[0]
        argv = argv[1:]
    if command not in ("export", "run", "accuracy"):
        raise SystemExit(f"egofusion-export: unknown command {command!r}\n{USAGE}")
    args: dict[str, str] = {}
    for a in argv:
        if "=" not in a:
            raise SystemExit(f"egofusion-export: expected key=value, got {a!r}\n{USAGE}")
        k, v = a.split("=", 1)
        args[k.strip()] = v.strip()
    return command, args


def _data_config(config: dict[str, Any], args: dict[str, str]) -> dict[str, Any]:
    import yaml

    data = dict(config["data"])
    for k, v in args.items():
        if k.startswith("data."):
            data[k[len("data.") :]] = yaml.safe_load(v)
    data["progress"] = False
    data["num_workers"] = 0
    data["persistent_workers"] = False
    return data


def build_network(config: dict[str, Any]):
    """The fusion network of a run config (weights not loaded)."""
    import hydra
    from omegaconf import OmegaConf

    cfg = OmegaConf.create(config)
    fusion = cfg.fusion
    if "encoder" in fusion and fusion.encoder is not None and "pretrained" in fusion.encoder:
        fusion.encoder.pretrained = False  # the weights come from the checkpoint
    return hydra.utils.instantiate(fusion, _convert_="all")


def refuse_unexportable(ckpt: Any) -> None:
    """Stop (SystemExit, naming the reason) before any work on a model export cannot handle:
    a modality the runner cannot compute (imu) or windows of several pairs."""
    from egofusion.export.meta import export_refusal

    why = export_refusal(ckpt.config, ckpt.meta)
    if why is not None:
        raise SystemExit(f"egofusion-export: {ckpt.path}: {why}")


def load_datamodule(config: dict[str, Any], args: dict[str, str]):
    """The checkpoint's data module, set up (caches built or reused), for stats and calibration."""
    import hydra

    dm = hydra.utils.instantiate(_data_config(config, args), _convert_="all")
    dm.prepare_data()
    dm.setup("fit")
    return dm


def export_checkpoint(args: dict[str, str]) -> dict[str, Any]:
    from egofusion.export.export import FORMATS, export_model
    from egofusion.export.meta import meta_from_parts, read_checkpoint

    if "ckpt_path" not in args:
        raise SystemExit(f"egofusion-export: ckpt_path= is required\n{USAGE}")
    fmt = args.get("format", "onnx")
    if fmt not in FORMATS:
        raise SystemExit(f"egofusion-export: format={fmt!r}; expected one of {FORMATS}")
    ckpt = read_checkpoint(args["ckpt_path"])
    refuse_unexportable(ckpt)
    network = build_network(ckpt.config)
    network.load_state_dict(ckpt.network_state)
    network.eval()
    int8 = args.get("int8", "false").lower() in _TRUE
    dm = None
    meta = ckpt.meta
    if meta is None:
        log.warning(
            "%s has no egofusion metadata: recomputing statistics from its data config", ckpt.path
        )
        dm = load_datamodule(ckpt.config, args)
        w, h = dm.image_size
        meta = meta_from_parts(
            ckpt.config, dm.norm_stats, ckpt.target_mean, ckpt.target_std, (h, w)
        )
    default_out = ckpt.path.with_suffix(".onnx" if fmt == "onnx" else ".pt")
    out = Path(args.get("out", default_out))
    written = {fmt: str(export_model(network, meta, out, fmt))}
    if int8:
        if fmt != "onnx":
            raise SystemExit("egofusion-export: int8=true needs format=onnx")
        from egofusion.export.quantize import cache_feeds, calibration_indices, quantize_int8

        dm = dm or load_datamodule(ckpt.config, args)
        idx = calibration_indices(dm.splits["train"], int(args.get("calib_frames", 64)))
        q_out = out.with_name(out.stem + ".int8.onnx")
        feeds = cache_feeds(dm.entries, idx, meta.feed_names)
        written["int8"] = str(quantize_int8(out, q_out, feeds, meta))
    return written


def run_sequences(args: dict[str, str]) -> dict[str, Any]:
    from egofusion.export.runner import load_engine, predict_sequence

    for key in ("model", "root"):
        if key not in args:
            raise SystemExit(f"egofusion-export run: {key}= is required\n{USAGE}")
    engine = load_engine(
        args["model"],
        backend=args.get("backend", "auto"),
        threads=int(args["threads"]) if "threads" in args else None,
        precision=args.get("precision", "fp32"),
    )
    seqs = [s.strip().strip("[]") for s in args.get("sequences", "09,10").split(",")]
    seqs = [s.zfill(2) for s in seqs if s]
    out = Path(args.get("out", "predictions"))
    result = {}
    for s in seqs:
        r = predict_sequence(engine, args["root"], s, out_dir=out)
        result[s] = {"poses": str(r.path), "frames": len(r.poses), "fps": round(r.fps, 2)}
    return result


def check_accuracy(args: dict[str, str]) -> dict[str, Any]:
    """``egofusion-export accuracy``: the accuracy study of one checkpoint, written as JSON."""
    import tempfile

    from egofusion.atomic import atomic_write_text
    from egofusion.export.accuracy import accuracy_study

    if "ckpt_path" not in args:
        raise SystemExit(f"egofusion-export accuracy: ckpt_path= is required\n{USAGE}")
    from egofusion.export.meta import read_checkpoint

    ckpt = Path(args["ckpt_path"])
    refuse_unexportable(read_checkpoint(ckpt))
    out = Path(args.get("out", ckpt.with_suffix(".accuracy.json")))
    overrides = {k: v for k, v in args.items() if k.startswith("data.")}
    with tempfile.TemporaryDirectory(prefix="egofusion-accuracy-") as work:
        study = accuracy_study(
            ckpt,
            Path(work),
            calib_frames=int(args.get("calib_frames", 64)),
            data_overrides=overrides,
            max_frames=int(args["max_frames"]) if "max_frames" in args else None,
        )
    atomic_write_text(out, json.dumps(study, indent=1) + "\n")
    for name, v in study["variants"].items():
        log.info("%-18s %7.1f ms  %s", name, v["ms"], v["why"])
    return {"accuracy": str(out), "chosen": study["chosen"], "frames": study["frames"]}


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0
    command, args = parse_args(argv)
    commands = {"export": export_checkpoint, "run": run_sequences, "accuracy": check_accuracy}
    result = commands[command](args)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
