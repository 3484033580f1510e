"""What a run hands back: the optimised metric, ``summary.json``, ``provenance.json``,
``outputs/latest.txt``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from egofusion.constants import MONITOR
from egofusion.evaluation.runner import write_json_atomic
from egofusion.pipeline.builders import method_name


def optimized_value(key: str, module, metrics: Mapping[str, Any]) -> float:
    """The value main() returns for ``optimized_metric`` (+inf when it is missing)."""
    value: float | None
    if key.startswith("val/"):
        field = key.split("/", 1)[1]
        best = module.best_validation("score" if key == MONITOR else field)
        value = None if best is None else best.get(field)
    elif key.startswith("test/"):
        # e.g. test/mean/rpe_trans or test/09/t_rel
        _, seq, metric = key.split("/")
        value = metrics.get(method_name(module.model), {}).get(seq, {}).get(metric)
    else:
        raise ValueError(f"optimized_metric={key}: expected val/<metric> or test/<seq>/<metric>")
    if value is None or not math.isfinite(float(value)):
        return math.inf
    return float(value)


def tested_checkpoint(trainer, module, ckpt_path: str | None) -> dict[str, Any]:
    """Which weights the test stage used: ``{"checkpoint": path or None, "epoch": int or None}``.

    ``ckpt_path`` (best.ckpt) records its own epoch. Without one (``evaluation.test_ckpt=last``,
    ``callbacks=none``) the test used the weights fit ended with: the last epoch trained, from
    the trainer, or (the launching process of a ``ddp_spawn`` fit, whose loop did not run) the
    last validated epoch.
    """
    if ckpt_path:
        from egofusion.training.checkpoint import load_checkpoint

        epoch = load_checkpoint(ckpt_path, mmap=True).get("epoch")
        return {"checkpoint": str(ckpt_path), "epoch": None if epoch is None else int(epoch)}
    trained = int(getattr(trainer, "current_epoch", 0) or 0) - 1
    validated = [int(h["epoch"]) for h in getattr(module, "val_history", [])]
    last = max([trained, *validated])
    return {"checkpoint": None, "epoch": last if last >= 0 else None}


_VAL_KEYS = ("rpe_trans", "rpe_rot", "score")


def _two_world_digest(datamodule, root, test_root, memo_dir) -> dict[str, Any]:
    """The data digest of a run that trains in one synthetic world and tests in another
    (``data.world`` != ``data.test_world``): each world's digest, and one sha256 over both."""
    import hashlib

    from egofusion.provenance import content_digest

    parts = {
        "train": content_digest(root, datamodule.train_sequences, memo_dir=memo_dir),
        "test": content_digest(test_root, datamodule.test_sequences, memo_dir=memo_dir),
    }
    both = hashlib.sha256((parts["train"]["sha256"] + parts["test"]["sha256"]).encode())
    return {
        "sha256": both.hexdigest(),
        "files": sum(d["files"] for d in parts.values()),
        "bytes": sum(d["bytes"] for d in parts.values()),
        "sequences": sorted([*datamodule.train_sequences, *datamodule.test_sequences]),
        "worlds": parts,
    }


def run_provenance(cfg, datamodule, started: float) -> dict[str, Any]:
    """The run's provenance block (:func:`egofusion.provenance.provenance`): commit, command and
    the job's overrides, a hash of the resolved config, the content digest of the sequences the
    run read, machine, versions, start, end and wall time."""
    from omegaconf import OmegaConf

    from egofusion.provenance import content_digest, provenance

    config = OmegaConf.to_container(cfg, resolve=True)
    config.pop("hydra", None)
    digest = None
    root = getattr(datamodule, "dataset_root", None)
    test_root = getattr(datamodule, "test_root", root)
    if root is not None and test_root != root:
        digest = _two_world_digest(datamodule, root, test_root, cfg.data.get("cache_dir"))
    elif root is not None:
        seqs = list(dict.fromkeys([*datamodule.train_sequences, *datamodule.test_sequences]))
        digest = content_digest(root, seqs, memo_dir=cfg.data.get("cache_dir"))
    block = provenance(started=started, config=config, data_digest=digest)
    try:
        from hydra.core.hydra_config import HydraConfig

        block["overrides"] = list(HydraConfig.get().overrides.task)
    except ValueError:  # not inside a Hydra app
        pass
    return block


def write_summary(
    run_dir: Path,
    optimized_metric: str,
    value: float,
    module,
    tested: Mapping[str, Any] | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """``<run>/summary.json``: the optimised metric, the best epoch, and the checkpoint the test
    stage used (``tested``, see :func:`tested_checkpoint`) with its validation figures; with
    ``provenance`` (:func:`run_provenance`), also ``<run>/provenance.json`` and the same block
    under ``summary["provenance"]``.

    ``val`` holds the figures of the tested epoch (None where that epoch was not validated);
    without ``tested`` the best epoch is taken to be the tested one (``test_ckpt=best``). The
    tested checkpoint is named relative to the run folder.
    """
    best = module.best_validation("score")
    best_epoch = None if best is None else int(best["epoch"])
    if tested is None:
        tested = {"checkpoint": None, "epoch": best_epoch}
    epoch = tested.get("epoch")
    row = next((h for h in module.val_history if int(h["epoch"]) == epoch), None)
    summary = {
        "optimized_metric": optimized_metric,
        "value": value,
        "best_epoch": best_epoch,
        "tested_epoch": epoch,
        "tested_checkpoint": _relative(tested.get("checkpoint"), Path(run_dir)),
        "val": {k: (None if row is None else row[k]) for k in _VAL_KEYS},
    }
    if provenance is not None:
        summary["provenance"] = dict(provenance)
        write_json_atomic(dict(provenance), Path(run_dir) / "provenance.json")
    write_json_atomic(summary, Path(run_dir) / "summary.json")
    return summary


def _relative(path: str | None, run_dir: Path) -> str | None:
    """``path`` relative to the run folder where it lies inside it (no machine's folders)."""
    if path is None:
        return None
    try:
        return Path(path).resolve().relative_to(run_dir.resolve()).as_posix()
    except ValueError:
        return str(path)


def record_latest(run_dir: Path) -> None:
    """``outputs/latest.txt`` names the newest run folder.

    A text file, not a ``latest`` symlink: TensorBoard follows links while walking ``--logdir
    outputs``, so a link made the newest run appear twice in every tab.
    """
    from egofusion.atomic import atomic_write_text

    outputs = Path("outputs")
    try:
        if (outputs / "latest").is_symlink():
            (outputs / "latest").unlink()  # left by earlier egofusion versions
        atomic_write_text(outputs / "latest.txt", str(Path(run_dir).resolve()) + "\n")
    except OSError:
        pass


class RunResult(dict):
    """What a run produced: ``metrics``, ``summary`` and ``run_dir`` (a plain dict)."""
