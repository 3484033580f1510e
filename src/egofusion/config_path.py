"""Where the Hydra configs live, in a checkout and in an installed package alike.

``conf/`` and ``sweeps/`` sit at the repository root, where users edit them;
``src/egofusion/conf`` and ``src/egofusion/sweeps`` are links to them, so an editable install
reads the checkout's files and ``pip install .`` ships them as package data (``*.yaml``).

Importing this module also registers the OmegaConf resolvers that the configs use. Both entry
points (``egofusion.train``, ``egofusion.eval``) import it at module level, and Hydra's plugin
scan imports it through ``hydra_plugins.egofusion_searchpath``, so the resolvers exist before
Hydra composes a config: in an app, in a sweeper's process and in every joblib or submitit job
(which unpickles the task function, and with it ``egofusion.train``).

- ``${pid:}``: the process id, in ``hydra.run.dir``/``hydra.sweep.dir`` (conf/config.yaml) so
  that two runs started in the same second get their own folders.
- ``${egofusion.devices:N}`` and ``${egofusion.gpus:ACCELERATOR,N}``: the tasks per node
  (``trainer.devices`` as an integer) and the GPUs per node (``trainer.devices`` on GPU
  trainers, none on CPU ones) that ``hydra/launcher=slurm`` asks SLURM for.
"""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import OmegaConf

PACKAGE_DIR = Path(__file__).resolve().parent
CONFIG_DIR = str((PACKAGE_DIR / "conf").resolve())
SWEEPS_DIR = str((PACKAGE_DIR / "sweeps").resolve())

__all__ = ["CONFIG_DIR", "SWEEPS_DIR", "register_resolvers"]


def _pid() -> int:
    return os.getpid()


def _devices(devices: int | str) -> int:
    """Tasks per node of a SLURM job: ``trainer.devices``, which must be a count here."""
    try:
        count = int(devices)
    except (TypeError, ValueError):
        count = 0
    if count < 1:
        raise ValueError(
            f"trainer.devices={devices!r}: hydra/launcher=slurm needs the devices per node as "
            "an integer (e.g. trainer.devices=4), as SLURM starts one task per device"
        )
    return count


def _gpus(accelerator: str, devices: int | str) -> int | None:
    """GPUs per node of a SLURM job: ``devices`` on GPU trainers, None (no request) else."""
    return _devices(devices) if str(accelerator) in ("gpu", "cuda") else None


def register_resolvers() -> None:
    """Register egofusion's OmegaConf resolvers (idempotent)."""
    # pid is cached per config: Hydra copies a master config's resolver cache into each job's
    # config (ConfigLoader.load_sweep_config), so a job in another process (joblib, submitit)
    # resolves hydra.sweep.dir to its launcher's folder, not to one named after its own pid.
    resolvers = (
        ("pid", _pid, True),
        ("egofusion.devices", _devices, False),
        ("egofusion.gpus", _gpus, False),
    )
    for name, resolver, use_cache in resolvers:
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, resolver, use_cache=use_cache)


register_resolvers()
