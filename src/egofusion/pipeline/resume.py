"""Which checkpoint ``fit`` continues: ``ckpt_path``, or for ``resume=true`` the newest it can;
and whether a killed run's folder can be continued in place (``egofusion-reproduce``).

A resumed run continues the optimizer, the plateau scheduler, the best-checkpoint tracking and
the process's random streams (``training/random_state.py``) from ``last.ckpt``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("egofusion")


def find_last_checkpoint(
    outputs: Path, exclude: Path | None = None, config: Mapping[str, Any] | None = None
) -> Path | None:
    """The newest ``checkpoints/last.ckpt`` under ``outputs`` that this run can continue
    (``resume=true``).

    With ``config``, a checkpoint is skipped, with a line naming the differing keys, when its
    model or anything its training state depends on differs (``RESUME_KEYS``: optimizer,
    scheduler, loss, precision, the data keys that change what a step sees).
    """
    from egofusion.training.checkpoint import (
        RESUME_KEYS,
        CheckpointError,
        checkpoint_config,
        incompatibilities,
        load_checkpoint,
    )

    candidates = sorted(
        (
            p
            for p in Path(outputs).glob("**/checkpoints/last.ckpt")
            if exclude is None or exclude.resolve() not in p.resolve().parents
        ),
        key=lambda p: p.stat().st_mtime,
        reverse=True,
    )
    for path in candidates:
        if config is None:
            return path
        try:
            saved = checkpoint_config(load_checkpoint(path, mmap=True)) or {}
        except CheckpointError as err:
            log.warning("resume: skipped %s", err)
            continue
        reasons = incompatibilities(saved, config, RESUME_KEYS)
        if not reasons:
            return path
        log.warning("resume: skipped %s (differs in %s)", path, "; ".join(reasons))
    return None


def resolve_checkpoint(cfg: DictConfig, run_dir: Path) -> str | None:
    """The checkpoint ``fit`` continues from: ``ckpt_path``, or the newest for ``resume``.

    ``ckpt_path`` is refused, naming the differing keys, when it holds another model, or when
    it holds a full training state (``last.ckpt``) that this configuration can't continue.
    """
    from egofusion.training.checkpoint import (
        MODEL_KEYS,
        RESUME_KEYS,
        CheckpointError,
        checkpoint_config,
        incompatibilities,
        load_checkpoint,
    )

    current = OmegaConf.to_container(cfg, resolve=True)
    if cfg.get("ckpt_path"):
        path = Path(cfg.ckpt_path)
        ckpt = load_checkpoint(path, mmap=True)
        full_state = bool(ckpt.get("optimizer_states"))  # best.ckpt holds the weights only
        reasons = incompatibilities(
            checkpoint_config(ckpt), current, RESUME_KEYS if full_state else MODEL_KEYS
        )
        if reasons:
            raise CheckpointError(
                f"ckpt_path={path} can't be continued by this configuration: "
                + "; ".join(reasons)
                + ". Give the checkpoint's values on the command line, or start a new run."
            )
        return str(path)
    if cfg.get("resume"):
        found = find_last_checkpoint(Path("outputs"), exclude=run_dir, config=current)
        if found is None:
            log.warning(
                "resume=true but no compatible outputs/**/checkpoints/last.ckpt exists; "
                "starting fresh"
            )
            return None
        log.info("Resuming from %s", found)
        return str(found)
    return None


def in_place_checkpoint(run_dir: Path, config: Mapping[str, Any]) -> tuple[Path | None, str]:
    """The ``last.ckpt`` from which an unfinished (killed) run continues in its own folder
    ``run_dir``, or None; and why, in a few words for the log.

    ``config`` is the resolved config the new run trains with. The run continues only where it
    then ends as if it had not been killed: ``last.ckpt`` reads and holds a training state that
    this config can continue (``RESUME_KEYS``, and the same seed), and the folder's best
    checkpoint is the one that state tracks, so that ``best.ckpt`` ends as the best over both
    parts (Lightning restores the tracker in the same folder and overwrites only on a better
    epoch). That excludes a tracker of another folder, any other ``best*.ckpt`` (a fresh run
    over a killed one writes ``best-v1.ckpt``), and a ``best.ckpt`` written after ``last.ckpt``
    (a kill between the two saves of an epoch: the tracked best's weights are gone).
    """
    from egofusion.training.checkpoint import (
        RESUME_KEYS,
        CheckpointError,
        checkpoint_config,
        incompatibilities,
        load_checkpoint,
    )

    folder = Path(run_dir) / "checkpoints"
    last = folder / "last.ckpt"
    if not last.is_file():
        return None, "no checkpoints/last.ckpt"
    try:
        ckpt = load_checkpoint(last, mmap=True)
    except CheckpointError as err:
        return None, str(err)
    if not ckpt.get("optimizer_states"):
        return None, "last.ckpt holds no training state"
    reasons = incompatibilities(checkpoint_config(ckpt) or {}, config, (*RESUME_KEYS, "seed"))
    if reasons:
        return None, "last.ckpt differs in " + "; ".join(reasons)
    trackers = [
        state
        for state in (ckpt.get("callbacks") or {}).values()
        if isinstance(state, Mapping) and state.get("monitor") is not None
    ]
    for state in trackers:
        if Path(str(state.get("dirpath"))).resolve() != folder.resolve():
            return None, f"last.ckpt tracks its best checkpoint in {state.get('dirpath')}"
    tracked = {Path(s["best_model_path"]).name for s in trackers if s.get("best_model_path")}
    stale = sorted(p.name for p in folder.glob("best*.ckpt") if p.name not in tracked)
    if stale:
        return None, f"{', '.join(stale)}: not the best checkpoint last.ckpt tracks"
    for name in sorted(tracked):
        if not (folder / name).is_file():
            return None, f"the tracked {name} is missing"
        try:
            best = load_checkpoint(folder / name, mmap=True)
        except CheckpointError as err:
            return None, str(err)
        if best.get("global_step", 0) > ckpt.get("global_step", 0):
            return None, (
                f"{name} (epoch {best.get('epoch')}) was written after last.ckpt "
                f"(epoch {ckpt.get('epoch')})"
            )
    done = int(ckpt.get("epoch", 0)) + 1
    return last, f"last.ckpt ({done} epoch{'s' if done != 1 else ''} trained)"
