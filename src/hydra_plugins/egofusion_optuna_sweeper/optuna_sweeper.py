"""Hydra sweeper that drives a durable Optuna study through the ask-and-tell API.

Flow of one ``python train.py -m hparams_search=optuna``:

1. ``hydra.sweeper.params`` and the command line's sweep overrides (``optimizer.lr=interval(...)``)
   are parsed with Hydra's override parser into Optuna distributions (:func:`parse_search_space`),
   as hydra-optuna-sweeper does: ``interval(a, b)`` is a float range, ``int(interval(a, b))`` an
   integer one, ``tag(log, ...)`` makes either log-scaled; ``choice``/``a,b,c`` are categorical
   and ``range`` a stepped int or float range. Plain overrides go unchanged to every trial.
2. The study is created or loaded from ``storage`` (see ``storage.py``: SQLite, PostgreSQL,
   journal file, memory). Several sweep processes, on one machine or many, may share a study.
3. Under the study lock, trials left RUNNING by a dead sweeper are told FAIL and tagged
   ``interrupted=True`` (they don't count, so fresh samples replace them), the budget is counted
   (COMPLETE + PRUNED + FAIL + RUNNING, interrupted ones excluded) and at most ``n_jobs`` trials
   are asked, each stamped at once with its owner (host, pid) and a heartbeat. A RUNNING trial is
   dead when its owner runs on this host and its pid is gone, or when its heartbeat (refreshed
   every ``heartbeat_interval`` s while it runs) is older than ``grace_period`` s. The study thus
   ends with exactly ``n_trials`` counted trials however many sweeps share it.
4. The batch is launched by the configured launcher, job number = Optuna trial number (so
   ``trial_${hydra.job.num}`` names the trial's folder), and each trial is told its outcome: the
   objective, PRUNED if the job raised ``optuna.TrialPruned``, FAIL for an exception or a
   non-finite objective. A failed job never aborts the sweep. A trial whose job overrides equal
   those of a COMPLETE trial is not rerun: it gets that trial's value and ``duplicate_of``. Each
   trial keeps its ``overrides`` and ``output_dir`` in its user attrs.
5. A summary is logged and ``optimization_results.yaml`` is written in this sweep's folder.

With Hydra's basic launcher, each job runs in this process and gets its live ``optuna.Trial``
through ``egofusion.training.pruning.set_current_trial`` (for the pruning callback).
"""

import logging
import math
import os
import re
import socket
import threading
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import optuna
from hydra._internal.core_plugins.basic_launcher import BasicLauncher
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import (
    ChoiceSweep,
    IntervalSweep,
    Override,
    RangeSweep,
)
from hydra.core.plugins import Plugins
from hydra.core.utils import JobReturn, JobStatus
from hydra.plugins.launcher import Launcher
from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, TaskFunction
from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf
from optuna.distributions import (
    BaseDistribution,
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)
from optuna.trial import FrozenTrial, TrialState

from egofusion.atomic import atomic_write_text
from egofusion.training import pruning
from hydra_plugins.egofusion_optuna_sweeper.storage import (
    StudyLock,
    open_storage,
    resolve_storage_url,
    retry_integrity,
)

log = logging.getLogger(__name__)

__all__ = [
    "EgofusionOptunaSweeper",
    "SearchSpace",
    "format_value",
    "n_counted",
    "n_taken",
    "parse_search_space",
    "resolve_storage_url",
    "to_distribution",
]

_PLAIN_STRING = re.compile(r"[A-Za-z_][\w./\-]*")
_HYDRA_KEYWORDS = {"true", "false", "null", "nan", "inf"}
_COUNTED_STATES = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
_TAKEN_STATES = (*_COUNTED_STATES, TrialState.RUNNING)


# --- search space ------------------------------------------------------------------------


def format_value(value: Any) -> str:
    """A Python value written in Hydra's override syntax, such that parsing gives it back."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        if _PLAIN_STRING.fullmatch(value) and value.lower() not in _HYDRA_KEYWORDS:
            return value
        escaped = value.replace("\\", "\\\\").replace("'", "\\'")
        return f"'{escaped}'"
    if isinstance(value, DictConfig | ListConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if isinstance(value, Sequence):
        return "[" + ",".join(format_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{format_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} ({type(value).__name__}) as a Hydra override")


@dataclass
class SearchSpace:
    """The sweep, split into what Optuna samples and what every trial gets unchanged."""

    distributions: dict[str, BaseDistribution] = field(default_factory=dict)
    # Optuna parameter name -> override key (keeps a `+`/`++` prefix and `@package`).
    keys: dict[str, str] = field(default_factory=dict)
    fixed: list[str] = field(default_factory=list)

    def overrides(self, params: Mapping[str, Any]) -> list[str]:
        """The job's overrides, as "key=value" strings, for one trial's sampled params."""
        sampled = [f"{self.keys[name]}={format_value(params[name])}" for name in self.keys]
        return self.fixed + sampled


def _param_name(override: Override) -> str:
    name = override.key_or_group
    return f"{name}@{override.package}" if override.package else name


def to_distribution(override: Override) -> BaseDistribution:
    """Optuna distribution for one sweep override (choice, range or interval, with tags)."""
    sweep = override.value()
    tags = sweep.tags if hasattr(sweep, "tags") else set()
    log_scale = "log" in tags
    try:
        if isinstance(sweep, ChoiceSweep):
            bad = [c for c in sweep.list if not isinstance(c, None | bool | int | float | str)]
            if bad:
                raise ValueError(f"choices must be numbers, strings or booleans, got {bad}")
            return CategoricalDistribution(list(sweep.list))
        if isinstance(sweep, RangeSweep):
            values = list(sweep.range())
            if not values:
                raise ValueError("the range is empty")
            low, high, step = min(values), max(values), abs(sweep.step)
            if all(isinstance(v, int) for v in values + [step]):
                return IntDistribution(low, high, log=log_scale, step=step)
            return FloatDistribution(
                low, high, log=log_scale, step=None if log_scale else float(step)
            )
        if isinstance(sweep, IntervalSweep):
            assert sweep.start is not None and sweep.end is not None
            # As hydra-optuna-sweeper: Hydra's interval() casts its bounds to float, and only
            # int(interval(...)) gives integer bounds, hence an integer distribution.
            if isinstance(sweep.start, int) and isinstance(sweep.end, int):
                return IntDistribution(sweep.start, sweep.end, log=log_scale)
            return FloatDistribution(float(sweep.start), float(sweep.end), log=log_scale)
    except ValueError as err:
        raise ValueError(
            f"Optuna sweeper: cannot turn '{override.input_line}' into a search dimension: {err}"
        ) from err
    raise ValueError(
        f"Optuna sweeper: '{override.input_line}' is a {override.value_type} sweep; use "
        "choice(...), a,b,c, range(start, stop, step=...) interval(low, high), int(interval(low, high)), each optionally in tag(log, ...)."
    )


def parse_search_space(
    params: Mapping[str, Any] | None, arguments: Sequence[str], parser: OverridesParser
) -> SearchSpace:
    """Merge ``hydra.sweeper.params`` and the command line (which wins) into a search space."""
    lines = [
        f"{key}={value if isinstance(value, str) else format_value(value)}"
        for key, value in (params or {}).items()
    ]
    merged: dict[str, Override] = {}
    for override in parser.parse_overrides(lines + list(arguments)):
        merged[_param_name(override)] = override
    space = SearchSpace()
    for name, override in merged.items():
        if override.is_sweep_override():
            space.distributions[name] = to_distribution(override)
            space.keys[name] = override.get_key_element()
        else:
            space.fixed.append(override.input_line or str(override))
    return space


# --- study helpers -----------------------------------------------------------------------


def n_counted(study: optuna.Study) -> int:
    """Finished trials that count toward ``n_trials``: interrupted ones are excluded."""
    trials = study.get_trials(deepcopy=False, states=_COUNTED_STATES)
    return sum(1 for t in trials if not t.user_attrs.get("interrupted"))


def n_taken(study: optuna.Study) -> int:
    """Trials that use up the budget: counted ones plus those running now (in any sweep)."""
    trials = study.get_trials(deepcopy=False, states=_TAKEN_STATES)
    return sum(1 for t in trials if not t.user_attrs.get("interrupted"))


def _pid_alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _last_beat(trial: FrozenTrial) -> float:
    """Unix time of the trial's last heartbeat; its start when it never beat."""
    beat = trial.user_attrs.get("heartbeat")
    if isinstance(beat, int | float):
        return float(beat)
    start = trial.datetime_start or datetime.now()
    return start.timestamp()


def stale_reason(trial: FrozenTrial, host: str, grace_period: float, now: float) -> str | None:
    """Why a RUNNING trial is taken as dead, or None while its sweeper may still run it.

    On this host the owner's pid decides (a pid equal to ours is a reused one: this process
    runs no trial while it checks). Elsewhere only the heartbeat can tell.
    """
    owner = trial.user_attrs.get("sweeper") or {}
    if owner.get("host") == host:
        if _pid_alive(owner.get("pid")):
            return None
        return f"its sweeper (pid {owner.get('pid')} on {host}) is gone"
    age = now - _last_beat(trial)
    if age > grace_period:
        where = f"on {owner['host']}" if owner.get("host") else "with no recorded owner"
        return f"no heartbeat for {age:.0f} s > grace_period {grace_period:.0f} s ({where})"
    return None


class _Heartbeat:
    """Refreshes the ``heartbeat`` user attr of running trials every ``interval`` seconds."""

    def __init__(self, study: optuna.Study, trials: Sequence[optuna.Trial], interval: float):
        self._study, self._trials, self._interval = study, list(trials), interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="optuna-heartbeat", daemon=True)

    def __enter__(self) -> "_Heartbeat":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            now = time.time()
            for trial in self._trials:
                try:
                    self._study._storage.set_trial_user_attr(trial._trial_id, "heartbeat", now)
                except Exception as err:  # a finished trial, or a storage hiccup: next beat
                    log.debug(f"Heartbeat of trial {trial.number} not written: {err}")


def _consecutive_runs(items: Sequence[Any], number: Any) -> list[list[Any]]:
    """``items`` split where ``number(item)`` does not follow the previous one by 1."""
    runs: list[list[Any]] = []
    for item in items:
        if runs and number(item) == number(runs[-1][-1]) + 1:
            runs[-1].append(item)
        else:
            runs.append([item])
    return runs


def _objective_values(value: Any, n_objectives: int) -> tuple[list[float] | None, str | None]:
    """The job's return value as floats, or None and why it is not a usable objective."""
    if isinstance(value, ListConfig):
        value = list(value)
    items = list(value) if isinstance(value, list | tuple) else [value]
    if len(items) != n_objectives:
        return None, f"expected {n_objectives} objective value(s), the task returned {value!r}"
    try:
        values = [float(v) for v in items]
    except (TypeError, ValueError):
        return None, f"the task returned {value!r}, not a number"
    if not all(math.isfinite(v) for v in values):
        return None, f"non-finite objective {values}"
    return values, None


@dataclass
class _Outcome:
    state: TrialState
    values: list[float] | None = None
    reason: str | None = None


class EgofusionOptunaSweeper(Sweeper):
    """Durable Optuna sweeper; see the module docstring and ``config.py`` for the keys."""

    def __init__(
        self,
        sampler: Any = None,
        pruner: Any = None,
        direction: Any = "minimize",
        storage: str | None = "sqlite:///outputs/optuna.db",
        study_name: str | None = None,
        n_trials: int = 20,
        n_jobs: int = 1,
        heartbeat_interval: float = 60.0,
        grace_period: float | None = None,
        params: Mapping[str, Any] | None = None,
        search_space: Mapping[str, Any] | None = None,
        custom_search_space: str | None = None,
    ) -> None:
        super().__init__()
        if n_trials < 0 or n_jobs < 1:
            raise ValueError(
                f"hydra.sweeper: need n_trials >= 0 and n_jobs >= 1, got {n_trials}, {n_jobs}"
            )
        if heartbeat_interval <= 0 or (grace_period is not None and grace_period <= 0):
            raise ValueError(
                "hydra.sweeper: heartbeat_interval and grace_period must be positive, got "
                f"{heartbeat_interval}, {grace_period}"
            )
        if search_space or custom_search_space:
            log.warning(
                "hydra.sweeper.search_space / custom_search_space are not supported and are "
                "ignored; write the search space in hydra.sweeper.params."
            )
        directions = [direction] if isinstance(direction, str) else list(direction)
        if not directions or any(d not in ("minimize", "maximize") for d in directions):
            raise ValueError(
                f"hydra.sweeper.direction: expected minimize, maximize or a list of them, "
                f"got {direction!r}"
            )
        self.sampler_cfg = sampler
        self.pruner_cfg = pruner
        self.directions = directions
        self.storage = storage
        self.study_name = study_name
        self.n_trials = n_trials
        self.n_jobs = n_jobs
        self.heartbeat_interval = float(heartbeat_interval)
        self.grace_period = float(grace_period or 5 * heartbeat_interval)
        self.params = params
        self.hydra_context: HydraContext | None = None
        self.config: DictConfig | None = None
        self.launcher: Launcher | None = None
        self._host = socket.gethostname()
        self._url: str | None = None
        self._lock = StudyLock(None, "memory")
        self._ran: list[int] = []

    def setup(
        self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig
    ) -> None:
        self.hydra_context = hydra_context
        self.config = config
        self.launcher = Plugins.instance().instantiate_launcher(
            hydra_context=hydra_context, task_function=task_function, config=config
        )

    def sweep(self, arguments: list[str]) -> list[Sequence[JobReturn]]:
        assert self.config is not None and self.hydra_context is not None
        parser = OverridesParser.create(config_loader=self.hydra_context.config_loader)
        space = parse_search_space(self.params, arguments, parser)
        if not space.distributions:
            raise ValueError(
                "Optuna sweeper: nothing to search; set hydra.sweeper.params or pass sweep "
                "overrides such as 'optimizer.lr=tag(log, interval(1e-5, 1e-2))'."
            )
        sweep_dir = Path(self.config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(self.config, sweep_dir / "multirun.yaml")

        study = self._load_study()
        returns: list[Sequence[JobReturn]] = []
        while trials := self._ask_batch(study, space):
            returns.append(self._run_batch(study, space, trials))
        self._report(study, sweep_dir)
        return returns

    # --- study ---

    def _load_study(self) -> optuna.Study:
        assert self.config is not None
        name = self.study_name or self.config.hydra.job.name
        url = resolve_storage_url(self.storage, self.config.hydra.runtime.cwd)
        if url is None:
            log.warning("hydra.sweeper.storage is null: the study lives in memory only.")
        storage = open_storage(url)
        self._lock = StudyLock(url, f"study:{name}")
        with self._lock:
            # A throwaway sampler: the real one is seeded from the stored trial count below.
            study = retry_integrity(
                lambda: optuna.create_study(
                    storage=storage,
                    study_name=name,
                    directions=self.directions,
                    load_if_exists=True,
                    sampler=optuna.samplers.RandomSampler(),
                ),
                f"creating study '{name}'",
            )
            stored = [d.name.lower() for d in study.directions]
            if stored != self.directions:
                raise ValueError(
                    f"Study '{name}' in {url} was created with direction(s) {stored}, not "
                    f"{self.directions}; choose another hydra.sweeper.study_name or storage."
                )
            n_stored = len(study.get_trials(deepcopy=False))
            # Sweeps started together see the same stored count: number them, so that a seeded
            # sampler draws a different sequence in each.
            attrs = study._storage.get_study_system_attrs(study._study_id)
            n_sweeps = int(attrs.get("egofusion:sweeps", 0))
            study._storage.set_study_system_attr(study._study_id, "egofusion:sweeps", n_sweeps + 1)
        study = optuna.load_study(
            study_name=name,
            storage=storage,
            sampler=self._build_sampler(n_stored + n_sweeps),
            pruner=self._build(self.pruner_cfg),
        )
        log.info(
            f"Study '{name}' in {url or 'memory'}: {n_stored} stored trial(s), "
            f"sweep #{n_sweeps + 1} on it."
        )
        self._url = url
        return study

    @staticmethod
    def _build(cfg: Any) -> Any:
        """Instantiate a `_target_` config; anything else (None, a built object) is kept."""
        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
        return instantiate(cfg) if isinstance(cfg, Mapping) else cfg

    def _build_sampler(self, offset: int) -> optuna.samplers.BaseSampler:
        cfg = self.sampler_cfg
        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
        if isinstance(cfg, Mapping) and cfg.get("seed") is not None and offset:
            # The same seed on a resumed or shared study would replay other sweeps' samples.
            cfg = {**cfg, "seed": int(cfg["seed"]) + offset}
            log.info(f"Sampler seed offset by {offset} to {cfg['seed']} (resumed/shared study).")
        sampler = self._build(cfg) if cfg is not None else optuna.samplers.TPESampler()
        if not isinstance(sampler, optuna.samplers.BaseSampler):
            raise TypeError(f"hydra.sweeper.sampler built {sampler!r}, not an Optuna sampler")
        return sampler

    def _fail_stale(self, study: optuna.Study) -> None:
        """Tell FAIL (``interrupted``) the RUNNING trials whose sweeper is dead; hold the lock."""
        now = time.time()
        for frozen in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            reason = stale_reason(frozen, self._host, self.grace_period, now)
            if reason is None:
                continue
            log.warning(f"Trial {frozen.number} was interrupted ({reason}): told FAIL.")
            study._storage.set_trial_user_attr(frozen._trial_id, "interrupted", True)
            study._storage.set_trial_user_attr(frozen._trial_id, "fail_reason", reason)
            study.tell(frozen.number, state=TrialState.FAIL, skip_if_finished=True)

    def _ask_batch(self, study: optuna.Study, space: SearchSpace) -> list[optuna.Trial]:
        """Up to ``n_jobs`` new trials, within the budget that all sweeps of the study share.

        Counting and asking happen under the study lock, and each trial gets its owner before
        the lock is released, so no other sweeper sees it RUNNING without one.
        """
        trials: list[optuna.Trial] = []
        with self._lock:
            try:
                self._fail_stale(study)
                room = self.n_trials - n_taken(study)
                for _ in range(max(0, min(self.n_jobs, room))):
                    trial = study.ask(space.distributions)
                    trials.append(trial)
                    trial.set_user_attr("sweeper", {"host": self._host, "pid": os.getpid()})
                    trial.set_user_attr("heartbeat", time.time())
            except BaseException:
                for trial in trials:
                    trial.set_user_attr("interrupted", True)
                    study.tell(trial, state=TrialState.FAIL, skip_if_finished=True)
                raise
        if not trials and (running := n_taken(study) - n_counted(study)) > 0:
            log.info(f"Budget taken: {running} trial(s) still run in other sweeps; done here.")
        return trials

    # --- one batch ---

    def _run_batch(
        self, study: optuna.Study, space: SearchSpace, trials: Sequence[optuna.Trial]
    ) -> Sequence[JobReturn]:
        assert self.launcher is not None
        told: set[int] = set()
        results: list[JobReturn] = []
        try:
            completed = {
                tuple(sorted(t.user_attrs["overrides"])): t
                for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
                if "overrides" in t.user_attrs
            }
            launched: list[tuple[optuna.Trial, list[str]]] = []
            copies: list[tuple[optuna.Trial, FrozenTrial | optuna.Trial]] = []
            leaders: dict[tuple[str, ...], optuna.Trial] = {}
            for trial in trials:
                overrides = space.overrides(trial.params)
                trial.set_user_attr("overrides", overrides)
                key = tuple(sorted(overrides))
                source = completed.get(key) or leaders.get(key)
                if source is not None:  # same job as a finished or batch-mate trial: no rerun
                    copies.append((trial, source))
                else:
                    leaders[key] = trial
                    launched.append((trial, overrides))

            # Job number = trial number, so the `trial_${hydra.job.num}` folder is the trial's:
            # launch runs of consecutive trial numbers (a skipped duplicate, or a trial asked by
            # another sweep, breaks a run). The basic launcher runs jobs one by one anyway, and
            # one job per launch lets it see its live trial.
            if isinstance(self.launcher, BasicLauncher):
                groups = [[item] for item in launched]
            else:
                groups = _consecutive_runs(launched, lambda item: item[0].number)
            outcomes: dict[int, _Outcome] = {}
            with _Heartbeat(study, trials, self.heartbeat_interval):
                for group in groups:
                    batch = [overrides for _, overrides in group]
                    self.validate_batch_is_legal(batch)
                    pruning.set_current_trial(group[0][0] if len(group) == 1 else None)
                    try:
                        returns = self.launcher.launch(batch, initial_job_idx=group[0][0].number)
                    finally:
                        pruning.set_current_trial(None)
                    for (trial, _), ret in zip(group, returns, strict=True):
                        outcomes[trial.number] = outcome = self._outcome(trial, ret)
                        output_dir = OmegaConf.select(
                            ret.hydra_cfg or {}, "hydra.runtime.output_dir"
                        )
                        if output_dir is not None:
                            trial.set_user_attr("output_dir", str(output_dir))
                        self._tell(study, trial, outcome)
                        told.add(trial.number)
                        self._ran.append(trial.number)
                    results.extend(returns)
            for trial, source in copies:
                if isinstance(source, FrozenTrial):
                    outcome = _Outcome(TrialState.COMPLETE, list(source.values))
                    output_dir = source.user_attrs.get("output_dir")
                else:
                    outcome = outcomes[source.number]
                    output_dir = study._storage.get_trial(source._trial_id).user_attrs.get(
                        "output_dir"
                    )
                trial.set_user_attr("duplicate_of", source.number)
                if output_dir is not None:
                    trial.set_user_attr("output_dir", output_dir)
                log.info(f"Trial {trial.number} repeats trial {source.number}: not rerun.")
                self._tell(study, trial, outcome)
                told.add(trial.number)
        except BaseException:
            # Launcher crash, bad config or Ctrl-C: the untold trials must not stay RUNNING.
            for trial in trials:
                if trial.number not in told:
                    trial.set_user_attr("interrupted", True)
                    study.tell(trial, state=TrialState.FAIL, skip_if_finished=True)
            raise
        return results

    def _outcome(self, trial: optuna.Trial, ret: JobReturn) -> _Outcome:
        # Read _return_value: JobReturn.return_value re-raises a failed job's exception.
        value = ret._return_value
        if ret.status == JobStatus.FAILED:
            if isinstance(value, optuna.TrialPruned):
                return _Outcome(TrialState.PRUNED, reason=str(value) or "pruned")
            log.error(
                f"Trial {trial.number} failed ({' '.join(ret.overrides or [])}): "
                f"{type(value).__name__}: {value}",
                exc_info=value if isinstance(value, BaseException) else None,
            )
            return _Outcome(TrialState.FAIL, reason=f"{type(value).__name__}: {value}")
        if ret.status != JobStatus.COMPLETED:
            return _Outcome(TrialState.FAIL, reason=f"job status {ret.status.name}")
        if isinstance(value, optuna.TrialPruned):
            return _Outcome(TrialState.PRUNED, reason=str(value) or "pruned")
        values, reason = _objective_values(value, len(self.directions))
        if values is not None:
            return _Outcome(TrialState.COMPLETE, values)
        # A task stopped by its pruning callback may return no metric instead of raising.
        if len(self.directions) == 1 and trial.should_prune():
            return _Outcome(TrialState.PRUNED, reason="reported values should prune")
        log.error(f"Trial {trial.number} failed: {reason}.")
        return _Outcome(TrialState.FAIL, reason=reason)

    @staticmethod
    def _tell(study: optuna.Study, trial: optuna.Trial, outcome: _Outcome) -> None:
        if outcome.reason is not None:
            key = "prune_reason" if outcome.state == TrialState.PRUNED else "fail_reason"
            trial.set_user_attr(key, outcome.reason)
        study.tell(trial, outcome.values, state=outcome.state, skip_if_finished=True)

    # --- summary ---

    def _report(self, study: optuna.Study, sweep_dir: Path) -> None:
        trials = study.get_trials(deepcopy=False)
        counts = Counter(t.state.name for t in trials)
        interrupted = sum(1 for t in trials if t.user_attrs.get("interrupted"))
        summary = ", ".join(f"{n} {state.lower()}" for state, n in sorted(counts.items()))
        log.info(
            f"Study '{study.study_name}': {len(trials)} trials ({summary}; "
            f"{interrupted} interrupted) in {self._url or 'memory'}"
        )
        results: dict[str, Any] = {"name": study.study_name}
        complete = [t for t in trials if t.state == TrialState.COMPLETE]
        if not complete:
            log.warning("No trial completed: no best value.")
            results.update(best_params=None, best_value=None)
        elif len(self.directions) == 1:
            best = study.best_trial
            results.update(
                best_params=dict(best.params),
                best_value=best.value,
                best_trial=best.number,
                best_overrides=list(best.user_attrs.get("overrides", [])),
            )
            log.info(f"Best value: {best.value} (trial {best.number})")
            log.info(f"Best params: {dict(best.params)}")
        else:
            results["solutions"] = [
                {"params": dict(t.params), "values": list(t.values), "trial": t.number}
                for t in study.best_trials
            ]
            log.info(f"Pareto front: {len(results['solutions'])} trial(s)")
        # This sweep's own trials: other sweeps of a shared study write their own file.
        results["trials_run_here"] = list(self._ran)
        results["n_trials"] = {"counted": n_counted(study), "target": self.n_trials}
        text = OmegaConf.to_yaml(OmegaConf.create(results))
        atomic_write_text(sweep_dir / "optimization_results.yaml", text)
