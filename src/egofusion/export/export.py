"""Export a trained fusion network as one self-contained graph: ONNX or TorchScript.

Where it sits: after training (a checkpoint) and before the deployment runner (runner.py).
The exported graph is :class:`DeployModel`: it takes the *unnormalised* preprocessed inputs,
exactly what the preprocessing cache stores, and returns the pose in physical units:

- inputs (only the model's modalities, in the order rgb, flow, depth):
  ``rgb (B, 3, h, w) uint8`` (image_2, Eigen-cropped), ``flow (B, 2, h, w) float32`` pixels
  (t -> t+1, u right, v down), ``depth (B, 1, h, w) float32`` metres (0 = no return);
- output ``pose (B, 3) float32`` = (dx [m], dz [m], dyaw [rad]) from frame t to t+1.

So the normalisation (RGB /255 and ImageNet mean/std, the training split's flow and depth
affine maps, as data/datasets.py applies them) and the output scaling of
training/module.py (``pose = target_mean + target_std * raw``) are *inside the graph*; the
runner only reads, computes flow and depth, and crops. The input contract (flow method,
crop size, statistics) travels with the file as JSON (:class:`~egofusion.export.meta.EngineMeta`):
ONNX ``metadata_props["egofusion"]``, TorchScript ``_extra_files["egofusion.json"]``, and a
sidecar ``<file>.json`` for both.

Frame-pair models only (intermediate, early, late fusion, and the RGB-only arm, whose one
6-channel branch reads frames t and t+1 as ``rgb`` and ``rgb_next``); DeepVO's windows are not
exported.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from egofusion.atomic import atomic_write, atomic_write_text
from egofusion.data.datasets import IMAGENET_MEAN, IMAGENET_STD
from egofusion.export.meta import (
    EXPORTABLE_MODALITIES,
    META_KEY,
    CheckpointFormatError,
    EngineMeta,
    NotExportable,
)

__all__ = [
    "FORMATS",
    "INPUT_DTYPES",
    "DeployModel",
    "build_deploy_model",
    "example_inputs",
    "export_onnx",
    "export_torchscript",
    "export_model",
    "read_onnx_meta",
    "read_torchscript_meta",
    "sidecar_path",
    "describe_meta",
    "set_onnx_meta",
]

FORMATS = ("onnx", "torchscript")
INPUT_CHANNELS = {"rgb": 3, "flow": 2, "depth": 1, "rgb_next": 3}
INPUT_DTYPES = {
    "rgb": torch.uint8,
    "flow": torch.float32,
    "depth": torch.float32,
    "rgb_next": torch.uint8,
}
TS_EXTRA_FILE = f"{META_KEY}.json"

PathLike = str | os.PathLike


class DeployModel(nn.Module):
    """Normalisation -> fusion network -> output scaling, as one module (see the module doc).

    Args:
        network: a frame-pair fusion network, ``network(batch) -> PoseOutput``.
        meta: its input contract; ``meta.feed_names`` fixes the positional inputs (the
            modalities, then ``rgb_next`` for the RGB-only arm, frame t+1's image).
    """

    def __init__(self, network: nn.Module, meta: EngineMeta) -> None:
        super().__init__()
        if meta.window != 1:
            raise NotImplementedError(
                f"export supports frame-pair models only; this one reads windows of "
                f"window={meta.window} pairs (DeepVO's recurrent model)"
            )
        other = [m for m in meta.modalities if m not in EXPORTABLE_MODALITIES]
        if other:
            raise NotExportable(
                f"the {', '.join(other)} modality is not exportable yet; an exported graph "
                f"takes {list(EXPORTABLE_MODALITIES)} (egofusion/export/meta.py: export_refusal)"
            )
        if int(getattr(network, "window", 1)) > 1:
            raise NotImplementedError(
                f"export supports frame-pair models only; {type(network).__name__} reads "
                f"windows of window={network.window} pairs"
            )
        self.network = network.eval()
        self.modalities = tuple(meta.feed_names)
        self.depth_zero_invalid = meta.depth_invalid == "zero"
        norm = meta.norm()
        fa, fb = norm.flow_affine
        da, db = norm.depth_affine
        # RGB: (x / 255 - mean) / std, written as the dataset computes it (same rounding).
        self.register_buffer("rgb_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("rgb_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
        self.register_buffer("flow_a", torch.from_numpy(fa).view(1, 2, 1, 1))
        self.register_buffer("flow_b", torch.from_numpy(fb).view(1, 2, 1, 1))
        self.register_buffer("depth_ab", torch.tensor([da, db], dtype=torch.float32))
        self.register_buffer("target_mean", torch.tensor(meta.target_mean, dtype=torch.float32))
        self.register_buffer("target_std", torch.tensor(meta.target_std, dtype=torch.float32))

    def normalise(self, inputs: tuple[Tensor, ...]) -> dict[str, Tensor]:
        batch: dict[str, Tensor] = {}
        for name, x in zip(self.modalities, inputs, strict=True):
            if name in ("rgb", "rgb_next"):
                batch[name] = (x.float() / 255.0 - self.rgb_mean) / self.rgb_std
            elif name == "flow":
                batch["flow"] = x * self.flow_a + self.flow_b
            else:
                z = x * self.depth_ab[0] + self.depth_ab[1]
                if self.depth_zero_invalid:
                    z = torch.where(x > 0, z, torch.zeros_like(z))
                batch["depth"] = z
        return batch

    def forward(self, *inputs: Tensor) -> Tensor:  # -> (B, 3) metres, radians
        raw = self.network(self.normalise(inputs)).pose  # (B, 3) standardised
        return self.target_mean + self.target_std * raw


def build_deploy_model(network: nn.Module, meta: EngineMeta) -> DeployModel:
    """:class:`DeployModel` in eval mode on the CPU, float32."""
    return DeployModel(network.float().cpu(), meta).eval()


def example_inputs(meta: EngineMeta, batch: int = 1, seed: int = 0) -> tuple[Tensor, ...]:
    """Plausible random inputs in the model's order (for tracing, parity and benchmarks)."""
    g = torch.Generator().manual_seed(seed)
    h, w = meta.crop_hw
    out = []
    for name in meta.feed_names:
        shape = (batch, INPUT_CHANNELS[name], h, w)
        if name in ("rgb", "rgb_next"):
            out.append(torch.randint(0, 256, shape, generator=g, dtype=torch.uint8))
        elif name == "flow":
            out.append(torch.randn(shape, generator=g) * 5.0)
        else:  # sparse depth: ~10 % returns between 2 and 80 m
            d = torch.rand(shape, generator=g) * 78.0 + 2.0
            out.append(torch.where(torch.rand(shape, generator=g) < 0.1, d, torch.zeros(shape)))
    return tuple(out)


def sidecar_path(path: PathLike) -> Path:
    """``model.onnx`` -> ``model.onnx.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def describe_meta(meta: EngineMeta, fmt: str) -> dict[str, Any]:
    """The metadata document every exported file carries: the contract, format, input names."""
    h, w = meta.crop_hw
    doc = meta.to_dict()
    doc["format"] = fmt
    doc["normalisation"] = "in_graph"
    doc["inputs"] = {
        m: {"shape": ["B", INPUT_CHANNELS[m], h, w], "dtype": str(INPUT_DTYPES[m]).split(".")[-1]}
        for m in meta.feed_names
    }
    doc["outputs"] = {"pose": {"shape": ["B", 3], "units": ["m", "m", "rad"]}}
    return doc


def export_onnx(
    model: DeployModel, meta: EngineMeta, out: PathLike, opset: int = 17, check: bool = True
) -> Path:
    """Write ``model`` as ONNX (batch axis dynamic) with the metadata; returns the path."""
    import onnx

    out = Path(out)
    inputs = example_inputs(meta)
    names = list(meta.feed_names)

    def write(tmp: Path) -> None:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")  # tracer warnings on the shape checks in forward
            torch.onnx.export(
                model,
                inputs,
                str(tmp),
                input_names=names,
                output_names=["pose"],
                dynamic_axes={**{n: {0: "batch"} for n in names}, "pose": {0: "batch"}},
                opset_version=opset,
                # The TorchScript-based exporter: deprecated since torch 2.9 but shipped by
                # every torch this project allows (<2.15), and 10x faster than dynamo=True on
                # the default network here (3 s vs 30 s). Both give the same graph to 1e-7;
                # dynamo=True (needs onnxscript) takes dynamic_shapes=(({0: batch},) * k,).
                dynamo=False,
            )
        proto = onnx.load(str(tmp))
        set_onnx_meta(proto, meta)
        if check:
            onnx.checker.check_model(proto)
        onnx.save(proto, str(tmp))

    atomic_write(out, write)
    atomic_write_text(sidecar_path(out), json.dumps(describe_meta(meta, "onnx"), indent=1) + "\n")
    return out


def set_onnx_meta(proto: Any, meta: EngineMeta) -> None:
    """Put :func:`describe_meta` into an ONNX model's metadata_props (replacing an old one)."""
    keep = [p for p in proto.metadata_props if p.key != META_KEY]
    del proto.metadata_props[:]
    proto.metadata_props.extend(keep)
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(describe_meta(meta, "onnx"), sort_keys=True)
    proto.producer_name = "egofusion"


def read_onnx_meta(path: PathLike) -> EngineMeta:
    """The :class:`EngineMeta` stored in an ONNX file's ``metadata_props``."""
    import onnx

    proto = onnx.load(str(path), load_external_data=False)
    for p in proto.metadata_props:
        if p.key == META_KEY:
            return EngineMeta.from_json(p.value, where=str(path))
    raise CheckpointFormatError(
        f"{path}: no metadata_props[{META_KEY!r}]; export it with egofusion-export"
    )


def export_torchscript(model: DeployModel, meta: EngineMeta, out: PathLike) -> Path:
    """Write ``model`` traced to TorchScript with the metadata as an extra file."""
    out = Path(out)
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(model, example_inputs(meta), check_trace=False)
    doc = json.dumps(describe_meta(meta, "torchscript"), sort_keys=True)
    atomic_write(out, lambda tmp: torch.jit.save(traced, str(tmp), {TS_EXTRA_FILE: doc}))
    atomic_write_text(
        sidecar_path(out), json.dumps(describe_meta(meta, "torchscript"), indent=1) + "\n"
    )
    return out


def read_torchscript_meta(path: PathLike) -> EngineMeta:
    """The :class:`EngineMeta` stored in a TorchScript file's extra files."""
    extra = {TS_EXTRA_FILE: ""}
    torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    if not extra[TS_EXTRA_FILE]:
        raise CheckpointFormatError(f"{path}: no {TS_EXTRA_FILE} extra file")
    return EngineMeta.from_json(extra[TS_EXTRA_FILE], where=str(path))


def export_model(network: nn.Module, meta: EngineMeta, out: PathLike, fmt: str) -> Path:
    """Export ``network`` with ``meta`` as ``fmt`` ("onnx" or "torchscript") to ``out``."""
    if fmt not in FORMATS:
        raise ValueError(f"format={fmt!r}: expected one of {FORMATS}")
    model = build_deploy_model(network, meta)
    if fmt == "onnx":
        return export_onnx(model, meta, out)
    return export_torchscript(model, meta, out)
