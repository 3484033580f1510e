"""Checkpoints that survive kills, resume without losing the best, and refuse the wrong model.

- ``AtomicCheckpointIO`` writes every checkpoint to a temporary file in the checkpoint's own
  folder and renames it into place, so a kill while ``last.ckpt`` is written leaves the
  previous good file (a temporary file on another file system, as ``TMPDIR`` on tmpfs, could
  not be renamed atomically). A checkpoint that can't be read names the file.
- ``BestCheckpoint`` is Lightning's ``ModelCheckpoint`` that keeps tracking the best score
  across a resume into a new run folder: the score, and the best file itself, come along.
- ``load_checkpoint`` reads a checkpoint (the one reader: eval, resume and export use it);
  ``incompatibilities`` says why a checkpoint does not fit the configured model
  (``MODEL_KEYS``), or why ``fit`` can't continue it (``RESUME_KEYS``).
"""

from __future__ import annotations

import logging
import os
import pickle
import shutil
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch.callbacks import ModelCheckpoint

from egofusion.training.module import CHECKPOINT_KEY

log = logging.getLogger(__name__)

__all__ = [
    "AtomicCheckpointIO",
    "BestCheckpoint",
    "CheckpointError",
    "load_checkpoint",
    "checkpoint_config",
    "incompatibilities",
    "MODEL_KEYS",
    "RESUME_KEYS",
]

# Config entries that define the network's parameters: a checkpoint whose values differ can't
# be loaded into the configured model.
MODEL_KEYS = ("fusion", "encoder", "data.modalities", "data.window", "data.pair_rgb")

# Config entries that the rest of a full training state depends on: optimizer and scheduler
# state (an AdamW run can't load SGD's moments: Lightning fails with KeyError 'step'), the loss,
# the precision plugin, and the data keys that change what a step sees (split, preprocessing,
# normalisation, augmentation, batches per epoch). ``fit`` can continue a checkpoint only when
# these and ``MODEL_KEYS`` match; the paths (root, cache_dir), the loaders' workers and the test
# sequences may differ.
RESUME_KEYS = (
    *MODEL_KEYS,
    "optimizer",
    "scheduler",
    "loss",
    "aux_loss_weight",
    "trainer.precision",
    *(
        f"data.{key}"
        for key in (
            "source",
            "preset",
            "synth_seed",
            "train_sequences",
            "val_split",
            "val_fraction",
            "val_blocks",
            "batch_size",
            "flow_method",
            "flow_preset",
            "raft_weights",
            "image_scale",
            "target_size",
            "augment",  # the augment= arm, resolved (color_jitter folded in): _augmentation
            "missing_modality",
            "max_frames_per_sequence",
            "norm_stats",
            "train_target_mean",
            "train_target_std",
        )
    ),
)


class CheckpointError(RuntimeError):
    """A checkpoint that can't be read or doesn't fit the configured model."""


def _read(path: Path, mmap: bool = False) -> dict[str, Any]:
    try:
        return torch.load(path, map_location="cpu", weights_only=False, mmap=mmap)
    except (EOFError, RuntimeError, pickle.UnpicklingError, OSError, ValueError) as err:
        size = path.stat().st_size if path.exists() else 0
        raise CheckpointError(
            f"{path}: cannot read this checkpoint ({type(err).__name__}: {err}; {size} bytes). "
            "It is truncated or not a checkpoint; use another one, e.g. best.ckpt of the run."
        ) from err


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning checkpoint I/O with write-to-temporary-then-rename in the target folder."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | os.PathLike, storage_options: Any = None
    ) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:
            torch.save(checkpoint, tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    def load_checkpoint(
        self, path: str | os.PathLike, map_location: Any = None, weights_only: bool | None = None
    ) -> dict[str, Any]:
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"{path}: no such checkpoint")
        return _read(path)


class BestCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` whose best score survives a resume into another run folder.

    Lightning restores the best score only when the checkpoint folder is unchanged; egofusion
    resumes into a new run folder, so best.ckpt would be overwritten by the first epoch after the
    resume even when it is worse. Here the score is always restored, and the previous best file
    is copied into the new folder so ``test_ckpt=best`` still finds it.
    """

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        previous_dir = state_dict.get("dirpath")
        with warnings.catch_warnings():  # "dirpath has changed ... won't be reloaded": it is, below
            warnings.filterwarnings("ignore", message=".*dirpath has changed.*")
            super().load_state_dict(state_dict)
        if self.monitor is None or previous_dir is None or previous_dir == self.dirpath:
            return
        score = state_dict.get("best_model_score")
        old_best = Path(str(state_dict.get("best_model_path", "")))
        if score is None or not old_best.is_file() or self.dirpath is None:
            return
        new_best = Path(self.dirpath) / old_best.name
        new_best.parent.mkdir(parents=True, exist_ok=True)
        if not new_best.exists():
            shutil.copy2(old_best, new_best)
        self.best_model_score = score
        self.best_model_path = str(new_best)
        self.best_k_models = {str(new_best): score}
        self.kth_best_model_path = str(new_best)
        self.kth_value = score
        log.info("Resumed best-checkpoint tracking: %s = %.6g (%s)", self.monitor, score, old_best)


def load_checkpoint(path: str | os.PathLike, mmap: bool = False) -> dict[str, Any]:
    """Read an egofusion checkpoint, any version; errors name the file and what is wrong.

    The project's one checkpoint reader: training (resume), eval.py, the DDP history recovery
    and the export (``export.meta.read_checkpoint``, which adds what an engine needs) use it.
    ``mmap``: map the tensors instead of reading them (to look at the config only).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(
            f"ckpt_path={path} does not exist (expected <run>/checkpoints/best.ckpt)"
        )
    ckpt = _read(path, mmap=mmap)
    if not isinstance(ckpt, Mapping) or checkpoint_config(ckpt) is None:
        raise CheckpointError(
            f"{path} is not an egofusion checkpoint (no stored run config); use one written "
            "by egofusion's train.py, e.g. <run>/checkpoints/best.ckpt"
        )
    return ckpt


def checkpoint_config(ckpt: Mapping[str, Any]) -> dict[str, Any] | None:
    """The resolved run config stored in a checkpoint (any egofusion version), or None.

    Current checkpoints keep it in the egofusion block; older ones in ``egofusion_config`` or
    Lightning's ``hyper_parameters.config``.
    """
    block = ckpt.get(CHECKPOINT_KEY)
    if isinstance(block, Mapping) and block.get("config"):
        return dict(block["config"])
    legacy = ckpt.get("egofusion_config") or (ckpt.get("hyper_parameters") or {}).get("config")
    return dict(legacy) if legacy else None


def checkpoint_inputs(ckpt: Mapping[str, Any]) -> dict[str, Any]:
    """The input metadata (normalisation, preprocessing, modalities, window) of a checkpoint."""
    block = ckpt.get(CHECKPOINT_KEY)
    return dict(block.get("inputs") or {}) if isinstance(block, Mapping) else {}


def _select(tree: Mapping[str, Any], dotted: str) -> Any:
    node: Any = tree
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


# Keys that change neither the parameters nor the saved state: the initial weights' source,
# dropout rates, and how an optimizer steps (fused/foreach kernels keep the same state).
_NEUTRAL = ("pretrained", "dropout", "conv_dropout", "fused", "foreach")


def _strip(node: Any) -> Any:
    """A config node without the ``_NEUTRAL`` keys."""
    if isinstance(node, Mapping):
        return {k: _strip(v) for k, v in node.items() if k not in _NEUTRAL}
    if isinstance(node, list | tuple):
        return [_strip(v) for v in node]
    return node


def _differences(key: str, a: Any, b: Any) -> list[str]:
    """The dotted leaves under ``key`` where ``a`` (saved) and ``b`` (configured) differ."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        out = []
        for sub in sorted(set(a) | set(b), key=str):
            out += _differences(f"{key}.{sub}", a.get(sub), b.get(sub))
        return out
    return [] if a == b else [f"{key}: checkpoint {a!r} != configured {b!r}"]


def incompatibilities(
    saved: Mapping[str, Any], current: Mapping[str, Any], keys: tuple[str, ...] = MODEL_KEYS
) -> list[str]:
    """``key: checkpoint <saved> != configured <current>`` for each of ``keys`` that differs,
    named down to the leaf (``optimizer._target_``, ``data.batch_size``).

    ``MODEL_KEYS`` (the default): can the weights be loaded? ``RESUME_KEYS``: can ``fit``
    continue the checkpoint's full training state?
    """
    saved, current = _augmentation(saved), _augmentation(current)
    out = []
    for key in keys:
        out += _differences(key, _strip(_select(saved, key)), _strip(_select(current, key)))
    return out


def _augmentation(config: Mapping[str, Any]) -> Mapping[str, Any]:
    """``config`` with ``data.augment`` in the normal form of the arm the run trained with.

    Checkpoints written before the ``augment=`` group hold ``data.color_jitter`` only (the
    ``dissertation`` arm at its default); a current config may still set the deprecated
    ``data.color_jitter``. Both fold into ``data.augment``, so an old checkpoint of the default
    resumes under ``augment=dissertation`` and is refused under ``augment=strong``.
    """
    from egofusion.modalities.augmentation import resolve_augment

    data = config.get("data") if isinstance(config, Mapping) else None
    if not isinstance(data, Mapping):
        return config
    data = dict(data)
    jitter = data.pop("color_jitter", None)
    data["augment"] = resolve_augment(data.get("augment"), jitter)
    return {**config, "data": data}
