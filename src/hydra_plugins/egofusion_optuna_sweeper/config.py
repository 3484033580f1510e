"""Structured config of the egofusion Optuna sweeper (``hydra/sweeper=egofusion_optuna``).

The keys follow hydra-optuna-sweeper's so that its YAML files keep working; the differences are
a durable default storage, a ``pruner`` key and ``_recursive_: false`` (the sweeper builds the
sampler and pruner itself, after it knows how many trials the stored study already holds).
"""

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore


@dataclass
class EgofusionOptunaSweeperConf:
    _target_: str = "hydra_plugins.egofusion_optuna_sweeper.optuna_sweeper.EgofusionOptunaSweeper"
    # Keep `sampler` and `pruner` as configs until the sweeper builds them.
    _recursive_: bool = False

    # Instantiable sampler; a `seed` is offset by the number of stored trials on resume so a
    # rerun does not replay the first run's samples.
    sampler: Any = field(
        default_factory=lambda: {"_target_": "optuna.samplers.TPESampler", "seed": None}
    )
    # Instantiable pruner, e.g. {_target_: optuna.pruners.MedianPruner, n_warmup_steps: 2};
    # null is Optuna's default (MedianPruner). Pruning only acts under the basic launcher.
    pruner: Any = None
    # "minimize" | "maximize", or a list of them for a multi-objective study.
    direction: Any = "minimize"
    # sqlite:///path.db, postgresql+psycopg://USER@HOST:PORT/DB (extra `postgres`), any other
    # SQLAlchemy URL, journal:///path/optuna.log (Optuna's JournalStorage on a file), or null
    # (memory). Relative SQLite and journal paths are taken from the original working directory.
    # Several sweeps may share one study: see storage.py.
    storage: str | None = "sqlite:///outputs/optuna.db"
    # null: the task name (hydra.job.name).
    study_name: str | None = None
    # Total trials of the study, over every sweep sharing it (COMPLETE + PRUNED + FAIL,
    # interrupted trials excluded).
    n_trials: int = 20
    # Trials asked per batch and handed to the launcher at once.
    n_jobs: int = 1
    # Seconds between heartbeats of running trials, and the silence after which a RUNNING trial
    # of a sweeper on another host is taken as dead (null: 5 x heartbeat_interval). On the same
    # host the owner's pid decides.
    heartbeat_interval: float = 60.0
    grace_period: float | None = None
    # Search space in Hydra's sweep override syntax, e.g. {optimizer.lr: "tag(log, interval(1e-5, 1e-2))"};
    # interval() is a float range, int(interval()) an integer one (as hydra-optuna-sweeper).
    params: dict[str, Any] | None = None
    # hydra-optuna-sweeper's deprecated keys: accepted and ignored with a warning.
    search_space: dict[str, Any] | None = None
    custom_search_space: str | None = None


ConfigStore.instance().store(
    group="hydra/sweeper",
    name="egofusion_optuna",
    node=EgofusionOptunaSweeperConf,
    provider="egofusion_optuna_sweeper",
)
