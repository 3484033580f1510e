"""Process setup before anything is built: log handlers, warnings, threads, seeds, config checks."""

from __future__ import annotations

import logging
import math
import os
import re
import warnings
from pathlib import Path

from omegaconf import DictConfig

from egofusion.hardware import available_cores
from egofusion.metrics.odometry import ROTATION_ANGLES

log = logging.getLogger("egofusion")


def quiet_lightning() -> None:
    """One line per message: Lightning's records go through the root (Hydra's) handlers only.

    Lightning attaches its own stream handler to ``lightning.pytorch`` and
    ``lightning.fabric``; with propagation on as well, every line appeared twice. Its tips
    (litlogger), numexpr's thread count and the warnings that don't concern a user of this
    project are dropped, and Python warnings become one-line log records.
    """
    for name in (
        "lightning",
        "lightning.pytorch",
        "lightning.fabric",
        "lightning_fabric",
        "pytorch_lightning",
    ):
        logger = logging.getLogger(name)
        for handler in list(logger.handlers):
            logger.removeHandler(handler)
        logger.propagate = True
    for name in (
        "lightning.pytorch.utilities.rank_zero",
        "lightning.fabric.utilities.rank_zero",
    ):
        logging.getLogger(name).addFilter(_drop_tips)
    # pandas imports numexpr, which logs its thread count at INFO on import.
    logging.getLogger("numexpr.utils").setLevel(logging.WARNING)
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\).*")
    warnings.filterwarnings("ignore", message=r".*does not have many workers.*")
    warnings.filterwarnings("ignore", message=r".*litlogger.*")
    warnings.showwarning = _warning_as_log_line


# Lightning's lines that say nothing to a user of this project: its advertising tips
# (litlogger) and the accelerators a CPU or GPU machine lacks ("TPU available: False, ...").
_NOISE = re.compile(r"litlogger|💡|^Tip:|^(TPU|HPU|IPU|MPS) available: False")


def _drop_tips(record: logging.LogRecord) -> bool:
    """A ``logging`` filter: False for the lines of ``_NOISE``."""
    return _NOISE.search(record.getMessage()) is None


def _warning_as_log_line(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning``: one log line (first line of the message, category, file:line),
    once per message and place. Python's own once-per-place registry is reset whenever a
    library enters ``warnings.catch_warnings`` (Lightning, matplotlib), so it repeated them."""
    where = f"{Path(filename).parent.name}/{Path(filename).name}:{lineno}"
    text = str(message).strip().splitlines()[0] if str(message).strip() else category.__name__
    key = (text, category.__name__, where)
    if key in _WARNED:
        return
    _WARNED.add(key)
    logging.getLogger("egofusion.warnings").warning("%s (%s, %s)", text, category.__name__, where)


_WARNED: set[tuple[str, str, str]] = set()


def parallel_jobs(cfg: DictConfig) -> int:
    """How many jobs of this sweep run at once on this machine (launcher n_jobs, else 1)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        launcher = HydraConfig.get().launcher
        return max(1, int(launcher.get("n_jobs", 1) or 1))
    except Exception:  # noqa: BLE001 - no Hydra context, or a launcher without n_jobs
        return 1


def launcher_cpus_per_task() -> int | None:
    """``hydra.launcher.cpus_per_task`` of a submitit launcher, when set."""
    try:
        from hydra.core.hydra_config import HydraConfig

        value = HydraConfig.get().launcher.get("cpus_per_task")
        return int(value) if value else None
    except Exception:  # noqa: BLE001 - no Hydra context, or another launcher
        return None


def resolve_threads(cfg: DictConfig) -> int:
    """``threads``: an int, or ``auto``: OMP_NUM_THREADS if set, else the submitit launcher's
    ``cpus_per_task``, else the cores this process may use divided by the jobs that run at
    once (the joblib launcher's ``n_jobs``), so parallel jobs don't oversubscribe the CPU."""
    value = cfg.get("threads", "auto")
    if value not in (None, "auto"):
        return max(1, int(value))
    if os.environ.get("OMP_NUM_THREADS"):
        return max(1, int(os.environ["OMP_NUM_THREADS"]))
    cpus = launcher_cpus_per_task()
    if cpus is not None:
        return max(1, min(cpus, available_cores()))
    return max(1, available_cores() // parallel_jobs(cfg))


def configure_runtime(cfg: DictConfig) -> None:
    """Quiet logs, threads per job (torch, OpenCV) and seeds, before anything is built."""
    import cv2
    import lightning.pytorch as pl
    import torch

    quiet_lightning()
    threads = resolve_threads(cfg)
    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    log.info("Threads: %d (torch, OpenCV; `threads=N` to change)", threads)
    pl.seed_everything(int(cfg.seed), workers=True, verbose=False)


def resolve_branch_threads(cfg: DictConfig, network, threads: int) -> tuple[int, str]:
    """``branch_threads``: how many encoder branches run side by side (0: none), and why not.

    ``auto`` (the default) turns them on for an intermediate-fusion network with at least two
    encoders and at least as many threads as encoders, trained on the CPU in one process in
    float32 (``32-true``), without ``trainer.deterministic`` and ``compile``; ``true`` asks for them (a warning names what
    stands in the way), ``false`` keeps one branch after the other (models/parallel.py)."""
    from egofusion.models.fusion import IntermediateFusion

    value = cfg.get("branch_threads", "auto")
    if value in (False, None, "false"):
        return 0, "branch_threads=false"
    if value not in (True, "true", "auto"):
        raise ValueError(f"branch_threads={value!r}: expected auto, true or false")
    trainer = cfg.get("trainer") or {}
    branches = len(network.encoders) if isinstance(network, IntermediateFusion) else 0
    why = ""
    if branches < 2:
        why = "the network has no two encoder branches (intermediate fusion)"
    elif str(trainer.get("accelerator", "cpu")) != "cpu":
        why = f"trainer.accelerator={trainer.get('accelerator')} (branch threads are for the CPU)"
    elif str(trainer.get("devices", 1)) != "1":
        why = f"trainer.devices={trainer.get('devices')} (one process only)"
    elif str(trainer.get("precision", "32-true")) not in ("32-true", "32"):
        # auto may become bf16-mixed (pipeline.builders.resolve_precision)
        why = f"trainer.precision={trainer.get('precision')} (autocast stays in its own thread)"
    elif trainer.get("deterministic"):
        why = "trainer.deterministic=true"
    elif cfg.get("compile"):
        why = "compile=true (torch.compile traces one thread)"
    elif threads < branches:
        why = f"{threads} thread(s) for {branches} branches"
    if why:
        if value in (True, "true"):
            log.warning("branch_threads=true, but off: %s", why)
        return 0, why
    return branches, ""


def configure_branch_threads(cfg: DictConfig, network) -> None:
    """Run the network's encoders side by side where ``branch_threads`` allows it, torch and
    OpenCV (the loader's) at threads / branches threads each: an OpenCV pool as wide as the
    job competes with the branches for the cores (``benchmarks/bench_epoch.py``'s
    ``fit_cv2_one_thread``)."""
    import cv2
    import torch

    threads = torch.get_num_threads()
    branches, _ = resolve_branch_threads(cfg, network, threads)
    if not branches:
        return
    network.branch_threads = True
    torch.set_num_threads(max(1, threads // branches))
    cv2.setNumThreads(torch.get_num_threads())
    log.info(
        "Branch threads: %d encoders side by side, %d torch and OpenCV thread(s) each "
        "(`branch_threads=false`: one after the other at %d threads)",
        branches,
        torch.get_num_threads(),
        threads,
    )


def validate_config(cfg: DictConfig) -> None:
    """Check the values that would otherwise fail deep inside Lightning; one line each."""
    try:
        int(cfg.seed)
    except (TypeError, ValueError):
        raise ValueError(f"seed={cfg.seed!r}: expected an integer") from None
    lr = cfg.optimizer.get("lr")
    if lr is not None:
        try:
            lr_value = float(lr)
        except (TypeError, ValueError):
            raise ValueError(f"optimizer.lr={lr!r}: expected a positive number") from None
        if not math.isfinite(lr_value) or lr_value <= 0:
            raise ValueError(f"optimizer.lr={lr}: expected a positive, finite number")
    epochs = cfg.trainer.get("max_epochs")
    if epochs is not None and int(epochs) == 0:
        log.warning(
            "trainer.max_epochs=0: nothing is trained; the test stage evaluates the "
            "untrained network"
        )
    val_fraction = cfg.data.get("val_fraction")
    if val_fraction is not None and not 0.0 < float(val_fraction) < 1.0:
        raise ValueError(f"data.val_fraction={val_fraction}: expected a fraction in (0, 1)")
    angle = (cfg.get("evaluation") or {}).get("rotation_angle", "atan2")
    if angle not in ROTATION_ANGLES:
        raise ValueError(
            f"evaluation.rotation_angle={angle!r}: expected one of {', '.join(ROTATION_ANGLES)} "
            "(trace: kitti-odom-eval's RPE rotation angle)"
        )
    check_pretrained_weights(cfg)


ENCODER_TARGET = "egofusion.models.encoders.build_encoder"


def _encoder_nodes(node, path: str = ""):
    """``(dotted key, node)`` of every ``build_encoder`` node in the config (``encoder``,
    ``fusion.encoder``, ``fusion.branch_encoders.*``, ...); keys that do not resolve outside a
    Hydra run are skipped."""
    from omegaconf import DictConfig, ListConfig

    if isinstance(node, DictConfig):
        if node.get("_target_", None) == ENCODER_TARGET:
            yield path, node
        for key in node:
            if path == "" and key == "hydra":
                continue
            try:
                child = node[key]
            except Exception:  # noqa: BLE001 - an interpolation only Hydra's run resolves
                continue
            yield from _encoder_nodes(child, f"{path}.{key}" if path else str(key))
    elif isinstance(node, ListConfig):
        for i, child in enumerate(node):
            yield from _encoder_nodes(child, f"{path}[{i}]")


def check_pretrained_weights(cfg: DictConfig) -> None:
    """Stop at startup, before the world, the cache or the network is built, where an encoder
    asks for pretrained weights that are not in the local torch hub cache and downloads are off
    (``encoder.pretrained=true``, as ``experiment=paper`` sets it, on a fresh machine).

    The error (:class:`~egofusion.models.encoders.PretrainedWeightsMissing`) names the expected
    file, ``TORCH_HOME`` and ``encoder.allow_download=true``. Nothing is read or downloaded.
    """
    wanted = {}
    for key, node in _encoder_nodes(cfg):
        if node.get("pretrained", False):
            wanted.setdefault((str(node.name), bool(node.get("allow_download", False))), key)
    if not wanted:
        return
    from egofusion.models.encoders import require_pretrained_weights

    for (name, allow_download), key in wanted.items():
        path = require_pretrained_weights(name, allow_download=allow_download)
        if path is not None:
            log.info("Pretrained weights of %s (%s): %s", name, key, path)


def is_multirun() -> bool:
    """Whether this process runs a job of a Hydra multirun (a sweep)."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except Exception:  # noqa: BLE001 - outside Hydra
        return False
