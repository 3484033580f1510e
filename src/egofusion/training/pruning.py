"""Optuna pruning for training runs launched by the egofusion Optuna sweeper.

``train.py`` asks for a callback and adds it to the Trainer when there is one::

    callback = make_pruning_callback(cfg.optimized_metric)  # e.g. "val/loss"
    callbacks += [callback] if callback is not None else []
    trainer.fit(model, datamodule)
    check_pruned(callback)  # DDP only: raises optuna.TrialPruned if rank 0 pruned

The callback reports the monitored metric after every validation epoch and raises
``optuna.TrialPruned`` when the pruner (``hydra.sweeper.pruner``, Optuna's MedianPruner by
default) says so; the exception leaves ``trainer.fit`` and the sweeper tells the trial PRUNED.
A task may instead catch it and return None: the sweeper then asks the trial's pruner again and
tells PRUNED too.

Pruning works only when the trial runs in the sweeper's own process, i.e. with Hydra's basic
launcher (the default), where the sweeper exposes the live ``optuna.Trial``. Launchers that run
jobs in other processes (``hydra/launcher=joblib``) cannot carry the trial over: there
``current_trial()`` is None, ``make_pruning_callback`` returns None and every trial trains to the
end. Outside a sweep (a plain run) it is None as well.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hydra_plugins.egofusion_optuna_sweeper.optuna_sweeper import (
    current_trial as _sweeper_trial,
)

if TYPE_CHECKING:
    import optuna
    from optuna_integration import PyTorchLightningPruningCallback


def current_trial() -> optuna.Trial | None:
    """The Optuna trial of the running job, or None (no sweep, or a worker process)."""
    return _sweeper_trial()


def make_pruning_callback(monitor: str) -> PyTorchLightningPruningCallback | None:
    """A Lightning callback pruning the current trial on ``monitor``, or None without a trial.

    ``monitor`` is a key of ``trainer.callback_metrics`` logged at validation, e.g. "val/loss".
    """
    trial = current_trial()
    if trial is None:
        return None
    # Imported here: it pulls in Lightning, which the sweeper itself does not need.
    from optuna_integration import PyTorchLightningPruningCallback

    return PyTorchLightningPruningCallback(trial, monitor)


def check_pruned(callback: PyTorchLightningPruningCallback | None) -> None:
    """Raise ``optuna.TrialPruned`` after ``fit`` if a DDP run was pruned (no-op otherwise)."""
    if callback is not None:
        callback.check_pruned()
