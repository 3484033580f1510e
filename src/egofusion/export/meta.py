"""What an exported model must carry to be run without the training code: its input contract.

A deployed model is only usable together with the preprocessing it was trained on (flow method
and preset, minimum depth, Eigen crop size) and the training split's normalisation constants.
:class:`EngineMeta` holds all of that as plain JSON-friendly values. It is read from a
Lightning checkpoint (:func:`read_checkpoint`) and written into every exported file (ONNX
``metadata_props``, TorchScript ``_extra_files``, and a sidecar ``<file>.json``).

The checkpoint contract (training/module.py): ``ckpt["state_dict"]`` (the network under
``model.``, the output scaling under ``target_mean``/``target_std``), the resolved run
config under ``ckpt["hyper_parameters"]["config"]`` or, in older checkpoints,
``ckpt["egofusion_config"]``, and ``ckpt["egofusion"]`` (version 1) with the normalisation
statistics and the preprocessing. Older checkpoints lack ``ckpt["egofusion"]``; then
:attr:`Checkpoint.meta` is None and the caller recomputes the statistics from the training data
(:func:`meta_from_parts`; the ``egofusion-export`` command does this through the data module).

No torch, Lightning or Hydra at import time.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "META_VERSION",
    "META_KEY",
    "EngineMeta",
    "Checkpoint",
    "CheckpointFormatError",
    "NotExportable",
    "EXPORTABLE_MODALITIES",
    "export_refusal",
    "check_exportable",
    "read_checkpoint",
    "meta_from_parts",
]

META_VERSION = 1
# Key of the JSON document in ONNX metadata_props and the TorchScript extra file name.
META_KEY = "egofusion"

PathLike = str | os.PathLike


class CheckpointFormatError(ValueError):
    """A checkpoint or exported file lacks what the export needs; the message says what."""


class NotExportable(CheckpointFormatError):
    """The checkpoint's model is of a kind the export does not handle (yet); the message says
    which input or setting, and what can be exported instead."""


#: The inputs a deployed model can be fed: what the runner (runner.py) computes from raw frames.
EXPORTABLE_MODALITIES = ("rgb", "flow", "depth")


def _window(node: Any) -> int:
    try:
        return int((node or {}).get("window", 1) or 1)
    except (AttributeError, TypeError, ValueError):
        return 1


def export_refusal(config: dict[str, Any], meta: EngineMeta | None = None) -> str | None:
    """Why the model of a run ``config`` (and its checkpoint ``meta``) cannot be exported, or
    None. Read from the config alone, so the export refuses before it builds anything.

    Refused: a modality the runner cannot compute from raw frames (the imu: its windows come
    from oxts/, which neither the exported graph's inputs nor the runner serve yet), and any
    model that reads windows of more than one frame pair (``window > 1``: DeepVO and the
    temporal models; the exported graph maps one pair to one pose).
    """
    data = dict(config.get("data") or {})
    fusion = dict(config.get("fusion") or {})
    modalities = [str(m) for m in (meta.modalities if meta else data.get("modalities") or ())]
    other = [m for m in modalities if m not in EXPORTABLE_MODALITIES]
    if other:
        kinds = ", ".join(f"the {m} modality" for m in other)
        return (
            f"{kinds} is not exportable yet: an exported graph takes {list(EXPORTABLE_MODALITIES)}"
            f", the inputs egofusion-export run computes from raw frames, and this model reads "
            f"{modalities}. Export a model trained without it, e.g. data.modalities="
            f"[{','.join(m for m in modalities if m in EXPORTABLE_MODALITIES) or 'rgb,flow,depth'}]"
        )
    temporal = fusion.get("temporal") if isinstance(fusion.get("temporal"), dict) else None
    window = max(_window(data), _window(fusion), _window(temporal), meta.window if meta else 1)
    if window > 1:
        node = temporal or fusion
        model = str(node.get("_target_", "the model")).rsplit(".", 1)[-1]
        return (
            f"{model} reads windows of window={window} frame pairs, and export supports "
            "frame-pair models only (window=1: fusion=early, intermediate or late); temporal "
            "models and DeepVO are not exportable yet"
        )
    return None


def check_exportable(
    config: dict[str, Any], meta: EngineMeta | None = None, where: str = ""
) -> None:
    """Raise :class:`NotExportable` with :func:`export_refusal`'s reason, if any."""
    why = export_refusal(config, meta)
    if why is not None:
        raise NotExportable(f"{where}: {why}" if where else why)


@dataclass(frozen=True)
class EngineMeta:
    """The input contract of an exported network.

    norm_stats: ``NormStats.as_dict()`` of the training split (flow/depth affine maps).
    target_mean, target_std: ``(3,)`` output scaling, ``pose = mean + std * raw``; the
        exported graph already applies it (its output is metres and radians).
    prep: ``PrepConfig`` as a dict (flow method and preset, min depth, ...).
    modalities: the inputs the network reads, canonical order (rgb, flow, depth).
    window, pair_rgb: ``window`` is 1 for the frame-pair models (the only ones exported;
        DeepVO's windows are not); ``pair_rgb`` adds frame t+1's image as the input
        ``"rgb_next"`` (the RGB-only arm: one 6-channel branch over frames t and t+1).
    crop_hw: ``(h, w)`` of the network input (the Eigen crop at the data's scale).
    depth_invalid: "affine" or "zero" (see data/datasets.py).
    """

    norm_stats: dict[str, Any]
    target_mean: tuple[float, float, float]
    target_std: tuple[float, float, float]
    prep: dict[str, Any]
    modalities: tuple[str, ...]
    crop_hw: tuple[int, int]
    window: int = 1
    pair_rgb: bool = False
    depth_invalid: str = "affine"
    version: int = META_VERSION
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # JSON-normal form (lists, no tuples; no degradation object), so that metadata read
        # back from a file compares equal to the metadata it was written from.
        prep = {k: v for k, v in dict(self.prep).items() if k != "degradation"}
        for name, value in (("norm_stats", self.norm_stats), ("prep", prep)):
            object.__setattr__(self, name, json.loads(json.dumps(dict(value))))
        object.__setattr__(self, "modalities", tuple(str(m) for m in self.modalities))
        object.__setattr__(self, "crop_hw", tuple(int(v) for v in self.crop_hw))
        object.__setattr__(self, "target_mean", tuple(float(v) for v in self.target_mean))
        object.__setattr__(self, "target_std", tuple(float(v) for v in self.target_std))

    @property
    def feed_names(self) -> tuple[str, ...]:
        """The exported graph's inputs, in order: the modalities, then ``"rgb_next"``."""
        return self.modalities + (("rgb_next",) if self.pair_rgb else ())

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["modalities"] = list(self.modalities)
        d["crop_hw"] = list(self.crop_hw)
        d["target_mean"] = list(self.target_mean)
        d["target_std"] = list(self.target_std)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "metadata") -> EngineMeta:
        """Parse an exported file's metadata or a checkpoint's ``ckpt["egofusion"]`` block.

        Two checkpoint layouts are read: the flat one (``norm_stats``, ``target_mean``, ...,
        ``prep``, ``crop_hw`` at the top) and the data-module one (an ``inputs`` block with
        ``norm_stats``, ``train_target_mean``/``_std``, ``prep_config`` and the cropped
        ``image_size`` ``(w, h)``, as ``EgoMotionDataModule.checkpoint_metadata`` writes it).
        """
        version = int(d.get("version", META_VERSION))
        if version > META_VERSION:
            raise CheckpointFormatError(
                f"{where}: egofusion metadata version {version} is newer than this code "
                f"({META_VERSION}); update egofusion"
            )
        if "inputs" in d and "norm_stats" not in d:
            d = _flatten_inputs(d["inputs"] or {})
        need = ("norm_stats", "target_mean", "target_std", "prep", "modalities", "crop_hw")
        missing = [k for k in need if d.get(k) is None]
        if missing:
            raise CheckpointFormatError(
                f"{where}: egofusion metadata lacks {missing}; expected the keys {list(need)} "
                "(see egofusion/export/meta.py)"
            )
        return cls(
            norm_stats=dict(d["norm_stats"]),
            target_mean=tuple(float(v) for v in d["target_mean"]),
            target_std=tuple(float(v) for v in d["target_std"]),
            prep=dict(d["prep"]),
            modalities=tuple(str(m) for m in d["modalities"]),
            crop_hw=tuple(int(v) for v in d["crop_hw"]),
            window=int(d.get("window", 1)),
            pair_rgb=bool(d.get("pair_rgb", False)),
            depth_invalid=str(d.get("depth_invalid", "affine")),
            version=version,
            extra=dict(d.get("extra", {})),
        )

    @classmethod
    def from_json(cls, text: str, where: str = "metadata") -> EngineMeta:
        try:
            return cls.from_dict(json.loads(text), where)
        except json.JSONDecodeError as err:
            raise CheckpointFormatError(f"{where}: metadata is not JSON ({err})") from err

    def norm(self):
        """The :class:`~egofusion.data.datasets.NormStats` of ``norm_stats``."""
        from egofusion.data.datasets import NormStats

        return NormStats.from_dict(self.norm_stats)

    def prep_config(self):
        """The :class:`~egofusion.data.cache.PrepConfig` the network's inputs were made with."""
        from egofusion.data.cache import PrepConfig

        known = set(PrepConfig.__dataclass_fields__) - {"degradation", "max_frames"}
        return PrepConfig(**{k: v for k, v in self.prep.items() if k in known})


def _flatten_inputs(inputs: dict[str, Any]) -> dict[str, Any]:
    """The data-module layout of ``ckpt["egofusion"]["inputs"]`` in the flat form.

    ``EgoMotionDataModule.checkpoint_metadata``: the constructor arguments at the top level,
    ``prep`` (the full PrepConfig; ``prep_config`` in early versions), ``image_size`` and
    ``target_size`` (both the cropped ``[W, H]``). Keys nested under ``datamodule_kwargs``
    (early versions) are read too.
    """
    d = {**(inputs.get("datamodule_kwargs") or {}), **inputs}
    size = d.get("image_size") or d.get("target_size")  # cropped (w, h)
    prep = d.get("prep") or d.get("prep_config")
    if prep is not None:
        prep = dict(prep)
        for k in ("flow_method", "flow_preset", "raft_weights", "image_scale"):
            if k in d and k not in prep:
                prep[k] = d[k]
    return {
        "norm_stats": d.get("norm_stats"),
        "target_mean": d.get("train_target_mean"),
        "target_std": d.get("train_target_std"),
        "prep": prep,
        "modalities": d.get("modalities"),
        "crop_hw": None if size is None else (int(size[1]), int(size[0])),
        "window": d.get("window", 1),
        "pair_rgb": d.get("pair_rgb", False),
        "depth_invalid": d.get("depth_invalid", "affine"),
    }


@dataclass
class Checkpoint:
    """What :func:`read_checkpoint` returns.

    config: the resolved run config (``fusion``, ``encoder``, ``data`` nodes with ``_target_``).
    network_state: the fusion network's state dict (the ``model.`` prefix removed).
    target_mean, target_std: the output-scaling buffers ``(3,)``.
    meta: the checkpoint's ``ckpt["egofusion"]`` or None (older checkpoints).
    """

    path: Path
    config: dict[str, Any]
    network_state: dict[str, Any]
    target_mean: tuple[float, float, float]
    target_std: tuple[float, float, float]
    meta: EngineMeta | None


def read_checkpoint(path: PathLike) -> Checkpoint:
    """An egofusion Lightning checkpoint (current and older layouts) as the export needs it.

    The file is read by ``training.checkpoint.load_checkpoint``, the project's one reader
    (missing, unreadable or config-less files raise its ``CheckpointError``); this adds the
    checks and parts an engine needs: the network's weights, the output scaling, the metadata.
    """
    import torch

    from egofusion.training.checkpoint import checkpoint_config, load_checkpoint

    path = Path(path)
    ckpt = load_checkpoint(path)
    if "state_dict" not in ckpt:
        raise CheckpointFormatError(f"{path}: not a Lightning checkpoint (no 'state_dict')")
    block = dict(ckpt.get(META_KEY) or {})
    config = checkpoint_config(ckpt) or {}
    if "fusion" not in config:
        raise CheckpointFormatError(
            f"{path}: its run config has no 'fusion' node; was it written by egofusion's train.py?"
        )
    state = ckpt["state_dict"]
    network_state = {k[len("model.") :]: v for k, v in state.items() if k.startswith("model.")}
    if not network_state:
        raise CheckpointFormatError(f"{path}: state_dict has no 'model.*' keys")
    mean = tuple(float(v) for v in state.get("target_mean", torch.zeros(3)).tolist())
    std = tuple(float(v) for v in state.get("target_std", torch.ones(3)).tolist())
    meta = None
    if "inputs" in block and "norm_stats" not in block:
        block = {"version": block.get("version", META_VERSION)} | _flatten_inputs(
            block["inputs"] or {}
        )
    if block.get("norm_stats"):  # older checkpoints: no block, or one without statistics
        block["target_mean"] = block.get("target_mean") or list(mean)
        block["target_std"] = block.get("target_std") or list(std)
        meta = EngineMeta.from_dict(block, where=f"{path} [{META_KEY!r}]")
    return Checkpoint(path, dict(config), network_state, mean, std, meta)


def meta_from_parts(
    config: dict[str, Any],
    norm_stats: dict[str, Any],
    target_mean: Any,
    target_std: Any,
    crop_hw: tuple[int, int],
) -> EngineMeta:
    """Metadata for an older checkpoint from its config and recomputed statistics."""
    data = config.get("data", {})
    prep = {
        "flow": "flow" in data.get("modalities", ()),
        "flow_method": data.get("flow_method", "dis"),
        "flow_preset": data.get("flow_preset", "medium"),
        "raft_weights": None,
        "depth": "depth" in data.get("modalities", ()),
        "min_depth": 0.1,
    }
    return EngineMeta(
        norm_stats=dict(norm_stats),
        target_mean=tuple(float(v) for v in target_mean),
        target_std=tuple(float(v) for v in target_std),
        prep=prep,
        modalities=tuple(data.get("modalities", ("rgb", "flow", "depth"))),
        crop_hw=(int(crop_hw[0]), int(crop_hw[1])),
        window=int(data.get("window", 1)),
        pair_rgb=bool(data.get("pair_rgb", False)),
        depth_invalid=str(data.get("depth_invalid", "affine")),
    )
