"""Hydra sweeper that drives a durable Optuna study through the ask-and-tell API.

Flow of one ``python train.py -m hparams_search=optuna``:

1. ``hydra.sweeper.params`` and the command line's sweep overrides (``optimizer.lr=interval(...)``)
   are parsed with Hydra's override parser into Optuna distributions (:func:`parse_search_space`);
   plain overrides are passed unchanged to every trial.
2. The study is created or loaded from ``storage`` (``load_if_exists``). Trials left RUNNING by a
   sweep that died are told FAIL and tagged ``interrupted=True``; they do not count, so the rerun
   replaces them with fresh samples (a sampler ``seed`` is offset by the stored trial count so
   the rerun does not replay the first run). A RUNNING trial whose sweeper process is still alive
   on this host is left alone; RUNNING trials from other hosts are taken as dead, so do not sweep
   one study from several machines at once (use ``n_jobs`` with a parallel launcher instead).
3. Until the study holds ``n_trials`` finished trials (COMPLETE + PRUNED + FAIL, interrupted ones
   excluded), ``n_jobs`` trials are asked, launched as one batch by the configured launcher and
   told their outcome: the objective, PRUNED if the job raised ``optuna.TrialPruned``, FAIL for an
   exception or a non-finite objective. A failed job never aborts the sweep. A trial whose job
   overrides equal those of a COMPLETE trial is not rerun: it gets that trial's value and
   ``duplicate_of``. Each trial keeps its ``overrides`` and ``output_dir`` in its user attrs.
4. A summary is logged and ``optimization_results.yaml`` is written in the sweep dir.

Trials running in this process (Hydra's basic launcher) can reach their live ``optuna.Trial``
through :func:`current_trial`, which ``egofusion.training.pruning`` wraps for pruning.
"""

import logging
import math
import os
import re
import socket
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna
from hydra.core.hydra_config import HydraConfig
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

log = logging.getLogger(__name__)

# Trials of the batch being launched, by hydra.job.num, for tasks run in this process.
_LIVE_TRIALS: dict[int, optuna.Trial] = {}
_LIVE_PID: int | None = None

# Hydra's interval() casts its bounds to float; integer literals in the text mean an int range.
_INT_INTERVAL = re.compile(r"interval\(\s*[-+]?\d+\s*,\s*[-+]?\d+\s*\)")
_PLAIN_STRING = re.compile(r"[A-Za-z_][\w./\-]*")
_HYDRA_KEYWORDS = {"true", "false", "null", "nan", "inf"}
_COUNTED_STATES = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)


def current_trial() -> optuna.Trial | None:
    """The live trial of the task running now, if it runs in the sweeper's process.

    None outside an Optuna sweep and in launcher worker processes (joblib), where the trial
    object cannot follow the job.
    """
    if not _LIVE_TRIALS or os.getpid() != _LIVE_PID:
        return None
    try:
        job_num = HydraConfig.get().job.num
    except ValueError:  # HydraConfig not set: not inside a Hydra job
        return None
    return _LIVE_TRIALS.get(job_num)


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
            if "int" in tags or _INT_INTERVAL.search(override.input_line or ""):
                return IntDistribution(int(sweep.start), int(sweep.end), log=log_scale)
            return FloatDistribution(float(sweep.start), float(sweep.end), log=log_scale)
    except ValueError as err:
        raise ValueError(
            f"Optuna sweeper: cannot turn '{override.input_line}' into a search dimension: {err}"
        ) from err
    raise ValueError(
        f"Optuna sweeper: '{override.input_line}' is a {override.value_type} sweep; use "
        "choice(...), a,b,c, range(start, stop, step=...) or [tag(log, )]interval(low, high)."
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


def resolve_storage_url(storage: str | None, base_dir: str | Path) -> str | None:
    """A relative SQLite path taken from ``base_dir`` (and its folder created); others as given."""
    prefix = "sqlite:///"
    if storage is None or not storage.startswith(prefix):
        return storage
    path, sep, query = storage[len(prefix) :].partition("?")
    if path in ("", ":memory:"):
        return storage
    db = Path(path) if Path(path).is_absolute() else Path(base_dir) / path
    db.parent.mkdir(parents=True, exist_ok=True)
    return f"{prefix}{db}{sep}{query}"


def n_counted(study: optuna.Study) -> int:
    """Finished trials that count toward ``n_trials``: interrupted ones are excluded."""
    trials = study.get_trials(deepcopy=False, states=_COUNTED_STATES)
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
        params: Mapping[str, Any] | None = None,
        search_space: Mapping[str, Any] | None = None,
        custom_search_space: str | None = None,
    ) -> None:
        super().__init__()
        if n_trials < 0 or n_jobs < 1:
            raise ValueError(
                f"hydra.sweeper: need n_trials >= 0 and n_jobs >= 1, got {n_trials}, {n_jobs}"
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
        self.params = params
        self.hydra_context: HydraContext | None = None
        self.config: DictConfig | None = None
        self.launcher: Launcher | None = None
        self._host = socket.gethostname()
        self._url: str | None = None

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
        self._fail_interrupted(study)
        returns: list[Sequence[JobReturn]] = []
        while (remaining := self.n_trials - n_counted(study)) > 0:
            returns.append(self._run_batch(study, space, min(self.n_jobs, remaining)))
        self._report(study, sweep_dir)
        return returns

    # --- study ---

    def _load_study(self) -> optuna.Study:
        assert self.config is not None
        name = self.study_name or self.config.hydra.job.name
        url = resolve_storage_url(self.storage, self.config.hydra.runtime.cwd)
        if url is None:
            log.warning("hydra.sweeper.storage is null: the study lives in memory only.")
        storage = optuna.storages.InMemoryStorage() if url is None else url
        # A throwaway sampler: the real one is seeded from the stored trial count below.
        study = optuna.create_study(
            storage=storage,
            study_name=name,
            directions=self.directions,
            load_if_exists=True,
            sampler=optuna.samplers.RandomSampler(),
        )
        stored = [d.name.lower() for d in study.directions]
        if stored != self.directions:
            raise ValueError(
                f"Study '{name}' in {url} was created with direction(s) {stored}, not "
                f"{self.directions}; choose another hydra.sweeper.study_name or storage."
            )
        n_stored = len(study.get_trials(deepcopy=False))
        study = optuna.load_study(
            study_name=name,
            storage=storage,
            sampler=self._build_sampler(n_stored),
            pruner=self._build(self.pruner_cfg),
        )
        log.info(f"Study '{name}' in {url or 'memory'}: {n_stored} stored trial(s).")
        self._url = url
        return study

    @staticmethod
    def _build(cfg: Any) -> Any:
        """Instantiate a `_target_` config; anything else (None, a built object) is kept."""
        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
        return instantiate(cfg) if isinstance(cfg, Mapping) else cfg

    def _build_sampler(self, n_stored: int) -> optuna.samplers.BaseSampler:
        cfg = self.sampler_cfg
        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
        if isinstance(cfg, Mapping) and cfg.get("seed") is not None and n_stored:
            # Same seed on a resumed study would replay the first run's samples: offset it.
            cfg = {**cfg, "seed": int(cfg["seed"]) + n_stored}
            log.info(f"Resuming: sampler seed offset by {n_stored} to {cfg['seed']}.")
        sampler = self._build(cfg) if cfg is not None else optuna.samplers.TPESampler()
        if not isinstance(sampler, optuna.samplers.BaseSampler):
            raise TypeError(f"hydra.sweeper.sampler built {sampler!r}, not an Optuna sampler")
        return sampler

    def _fail_interrupted(self, study: optuna.Study) -> None:
        """Fail trials left RUNNING by a dead sweep, unless their sweeper still runs here.

        The owner is the (host, pid) recorded at ask time; a reused pid equal to ours is stale.
        """
        for frozen in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            owner = frozen.user_attrs.get("sweeper") or {}
            if owner.get("host") == self._host and _pid_alive(owner.get("pid")):
                log.warning(f"Trial {frozen.number} is running in live sweep {owner}: kept.")
                continue
            log.warning(f"Trial {frozen.number} was interrupted ({owner}): told FAIL.")
            optuna.Trial(study, frozen._trial_id).set_user_attr("interrupted", True)
            study.tell(frozen.number, state=TrialState.FAIL, skip_if_finished=True)

    # --- one batch ---

    def _run_batch(self, study: optuna.Study, space: SearchSpace, size: int) -> Sequence[JobReturn]:
        global _LIVE_PID
        assert self.launcher is not None
        trials = [study.ask(space.distributions) for _ in range(size)]
        told: set[int] = set()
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
                trial.set_user_attr("sweeper", {"host": self._host, "pid": os.getpid()})
                trial.set_user_attr("overrides", overrides)
                key = tuple(sorted(overrides))
                source = completed.get(key) or leaders.get(key)
                if source is not None:  # same job as a finished or batch-mate trial: no rerun
                    copies.append((trial, source))
                else:
                    leaders[key] = trial
                    launched.append((trial, overrides))

            batch = [overrides for _, overrides in launched]
            results: Sequence[JobReturn] = []
            if batch:
                self.validate_batch_is_legal(batch)
                first = launched[0][0].number
                _LIVE_TRIALS.clear()
                _LIVE_TRIALS.update({first + i: t for i, (t, _) in enumerate(launched)})
                _LIVE_PID = os.getpid()
                try:
                    results = self.launcher.launch(batch, initial_job_idx=first)
                finally:
                    _LIVE_TRIALS.clear()

            outcomes: dict[int, _Outcome] = {}
            for (trial, _), ret in zip(launched, results, strict=True):
                outcomes[trial.number] = outcome = self._outcome(trial, ret)
                output_dir = OmegaConf.select(ret.hydra_cfg or {}, "hydra.runtime.output_dir")
                if output_dir is not None:
                    trial.set_user_attr("output_dir", str(output_dir))
                self._tell(study, trial, outcome)
                told.add(trial.number)
            for trial, source in copies:
                if isinstance(source, FrozenTrial):
                    outcome = _Outcome(TrialState.COMPLETE, list(source.values))
                else:
                    outcome = outcomes[source.number]
                trial.set_user_attr("duplicate_of", source.number)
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
        OmegaConf.save(OmegaConf.create(results), sweep_dir / "optimization_results.yaml")
