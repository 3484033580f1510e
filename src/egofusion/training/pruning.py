"""Optuna pruning for training runs launched by an Optuna sweeper.

The sweeper (``hydra_plugins.egofusion_optuna_sweeper``) registers the live trial here with
:func:`set_current_trial` around each job it runs in its own process; egofusion never imports
the sweeper, so the layers point one way (the plugin depends on egofusion, not the reverse).

The training entry point asks for a callback and adds it to the Trainer when there is one::

    callback = make_pruning_callback(monitor=cfg.optimized_metric)  # e.g. "val/score"
    callbacks += [callback] if callback is not None else []
    trainer.fit(model, datamodule)
    check_pruned(callback)  # DDP: raises optuna.TrialPruned if rank 0 pruned; else a no-op

The callback reports the monitored metric after every validation epoch and, in a single
process, raises ``optuna.TrialPruned`` when the pruner (``hydra.sweeper.pruner``, Optuna's
MedianPruner by default) says so; the exception leaves ``trainer.fit`` and the sweeper tells the
trial PRUNED. Under DDP the callback only stops the trainer and records the decision in the
trial's storage (RDB storages only), so ``check_pruned`` must run right after ``fit`` in the
launching process to raise it there.

Pruning works only when the trial runs in the sweeper's own process, i.e. with Hydra's basic
launcher (the default). Launchers that run jobs in other processes (``hydra/launcher=joblib``,
submitit) cannot carry the trial over: there ``current_trial()`` is None,
``make_pruning_callback`` returns None and every trial trains to the end. Outside a sweep (a
plain run) it is None as well.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import optuna
    from optuna_integration import PyTorchLightningPruningCallback

__all__ = ["check_pruned", "current_trial", "make_pruning_callback", "set_current_trial"]

# (trial, pid of the process that registered it): a forked worker inherits the module state
# but must not report to a trial object that lives in its parent.
_current: tuple[optuna.Trial, int] | None = None


def set_current_trial(trial: optuna.Trial | None) -> None:
    """Register the trial of the job about to run in this process (None clears it).

    Called by the sweeper around each in-process job, never by training code.
    """
    global _current
    _current = None if trial is None else (trial, os.getpid())


def current_trial() -> optuna.Trial | None:
    """The Optuna trial of the running job, or None (no sweep, or a worker process)."""
    if _current is None or _current[1] != os.getpid():
        return None
    return _current[0]


def make_pruning_callback(monitor: str) -> PyTorchLightningPruningCallback | None:
    """A Lightning callback pruning the current trial on ``monitor``, or None without a trial.

    ``monitor`` is a key of ``trainer.callback_metrics`` logged at validation, e.g. "val/score".
    """
    trial = current_trial()
    if trial is None:
        return None
    # Imported here: it pulls in Lightning, which the sweeper itself does not need.
    from optuna_integration import PyTorchLightningPruningCallback

    return PyTorchLightningPruningCallback(trial, monitor)


def check_pruned(callback: PyTorchLightningPruningCallback | None) -> None:
    """Raise ``optuna.TrialPruned`` after ``fit`` if a DDP run was pruned (no-op otherwise).

    Call it right after ``trainer.fit`` in the process that built the callback.
    """
    if callback is not None:
        callback.check_pruned()
