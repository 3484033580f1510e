"""The egofusion Optuna sweeper: search-space parsing, and real sweeps of tests/optuna_app.

The sweeps run ``python my_app.py -m ...`` in a temporary folder against a temporary SQLite
study; the app's objective is (x - 2)^2 + y and needs no torch, so a sweep takes seconds.
"""

import subprocess
import sys
from collections import Counter
from pathlib import Path

import optuna
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution
from optuna.trial import TrialState

from egofusion.constants import MONITOR
from egofusion.training import pruning
from hydra_plugins.egofusion_optuna_sweeper.optuna_sweeper import (
    _objective_values,
    format_value,
    parse_search_space,
    resolve_storage_url,
)

REPO = Path(__file__).resolve().parents[1]
APP = REPO / "tests" / "optuna_app" / "my_app.py"
PARSER = OverridesParser.create()


# --- unit tier ---------------------------------------------------------------------------


def test_params_map_to_optuna_distributions():
    params = {
        "lr": "tag(log, interval(1e-5, 1e-2))",
        "dropout": "interval(0.0, 0.5)",
        "dropout_int_literals": "interval(0, 1)",
        "layers": "int(interval(1, 4))",
        "width": "tag(log, int(interval(16, 64)))",
        "optimizer": "choice(adamw, sgd)",
        "batch": "range(8, 17, step=4)",
        "frac": "range(0.0, 1.0, 0.25)",
        "act": "relu,gelu",
        "epochs": 3,
        "name": "fixed",
    }
    space = parse_search_space(params, [], PARSER)
    d = space.distributions
    assert d["lr"] == FloatDistribution(1e-5, 1e-2, log=True)
    assert d["dropout"] == FloatDistribution(0.0, 0.5)
    # As hydra-optuna-sweeper: interval() is float even with integer literals.
    assert d["dropout_int_literals"] == FloatDistribution(0.0, 1.0)
    assert d["layers"] == IntDistribution(1, 4)
    assert d["width"] == IntDistribution(16, 64, log=True)
    assert d["optimizer"] == CategoricalDistribution(["adamw", "sgd"])
    assert d["batch"] == IntDistribution(8, 16, step=4)
    assert d["frac"] == FloatDistribution(0.0, 0.75, step=0.25)
    assert d["act"] == CategoricalDistribution(["relu", "gelu"])
    assert space.fixed == ["epochs=3", "name=fixed"]


def test_command_line_sweeps_merge_with_and_override_params():
    space = parse_search_space(
        {"optimizer.lr": "interval(0.1, 0.2)", "seed": 1},
        ["optimizer.lr=tag(log, interval(1e-4, 1e-1))", "+extra=choice(1, 2)", "seed=2"],
        PARSER,
    )
    assert space.distributions["optimizer.lr"] == FloatDistribution(1e-4, 1e-1, log=True)
    assert space.fixed == ["seed=2"]
    overrides = space.overrides({"optimizer.lr": 0.001, "extra": 2})
    assert overrides == ["seed=2", "optimizer.lr=0.001", "+extra=2"]


@pytest.mark.parametrize(
    "line",
    ["x=glob(*)", "x=tag(log, range(1, 10, step=2))", "x=choice([1, 2], [3])"],
)
def test_unsupported_sweeps_are_reported_with_the_override(line):
    with pytest.raises(ValueError, match="Optuna sweeper"):
        parse_search_space(None, [line], PARSER)


@pytest.mark.parametrize(
    "value", [1, -2.5e-7, "adamw", "a b", "true", "null", None, False, [1, "x"]]
)
def test_format_value_round_trips_through_the_override_parser(value):
    assert PARSER.parse_override(f"k={format_value(value)}").value() == value


def test_relative_sqlite_storage_is_taken_from_the_original_cwd(tmp_path):
    url = resolve_storage_url("sqlite:///outputs/optuna.db", tmp_path)
    assert url == f"sqlite:///{tmp_path}/outputs/optuna.db"
    assert (tmp_path / "outputs").is_dir()
    absolute = f"sqlite:///{tmp_path}/o.db"
    assert resolve_storage_url(absolute, "/elsewhere") == absolute
    assert resolve_storage_url("postgresql://u@h/db", tmp_path) == "postgresql://u@h/db"
    assert resolve_storage_url("journal://j/o.log", tmp_path) == f"journal://{tmp_path}/j/o.log"
    assert (tmp_path / "j").is_dir()
    assert resolve_storage_url("journal:///abs/o.log", tmp_path) == "journal:///abs/o.log"


class _Scalar:  # stands in for a 0-d tensor: convertible with float()
    def __float__(self) -> float:
        return 0.5


@pytest.mark.parametrize(
    ("value", "n", "expected"),
    [(1, 1, [1.0]), (_Scalar(), 1, [0.5]), ([1.0, 2], 2, [1.0, 2.0]), ((3,), 1, [3.0])],
)
def test_objective_values_accepts_numbers(value, n, expected):
    assert _objective_values(value, n) == (expected, None)


@pytest.mark.parametrize(
    ("value", "n", "reason"),
    [
        (float("nan"), 1, "non-finite"),
        (float("inf"), 1, "non-finite"),
        (None, 1, "not a number"),
        ("loss", 1, "not a number"),
        (1.0, 2, "expected 2"),
    ],
)
def test_objective_values_rejects_the_rest(value, n, reason):
    values, why = _objective_values(value, n)
    assert values is None and reason in why


def test_pruning_is_off_outside_a_sweep():
    assert pruning.current_trial() is None
    assert pruning.make_pruning_callback(monitor=MONITOR) is None
    pruning.check_pruned(None)


def test_registered_trial_is_seen_only_in_the_registering_process(monkeypatch):
    trial = optuna.create_study().ask()
    pruning.set_current_trial(trial)
    try:
        assert pruning.current_trial() is trial
        callback = pruning.make_pruning_callback(monitor=MONITOR)
        assert callback is not None and callback.monitor == MONITOR
        pruning.check_pruned(callback)  # not DDP: a no-op
        real_pid = pruning.os.getpid()
        monkeypatch.setattr(pruning.os, "getpid", lambda: real_pid + 1)  # a forked worker
        assert pruning.current_trial() is None
    finally:
        monkeypatch.undo()
        pruning.set_current_trial(None)
    assert pruning.current_trial() is None


def test_egofusion_does_not_import_the_sweeper_plugin():
    code = (
        "import sys, egofusion.training.pruning, egofusion.train; "
        "bad = [m for m in sys.modules if m.startswith('hydra_plugins.egofusion_optuna')]; "
        "assert not bad, bad"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


# --- config tier -------------------------------------------------------------------------


def test_hparams_search_optuna_composes_and_parses():
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=["hparams_search=optuna"], return_hydra_config=True)
    sweeper = cfg.hydra.sweeper
    assert sweeper._target_.endswith("EgofusionOptunaSweeper")
    assert (sweeper.study_name, sweeper.storage) == ("optuna", "sqlite:///outputs/optuna.db")
    assert cfg.optimized_metric == MONITOR
    space = parse_search_space(sweeper.params, [], PARSER)
    assert space.distributions["optimizer.lr"] == FloatDistribution(1e-5, 1e-2, log=True)
    assert space.distributions["data.batch_size"] == CategoricalDistribution([8, 12, 16])
    assert len(space.distributions) == 7 and not space.fixed


# --- sweeps of tests/optuna_app ----------------------------------------------------------


def _sweep(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess:
    command = [
        sys.executable,
        str(APP),
        "-m",
        f"hydra.sweeper.storage=sqlite:///{tmp_path}/o.db",
        f"hydra.sweep.dir={tmp_path}/multirun",
        *overrides,
    ]
    return subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=180)


def _trials(tmp_path: Path) -> list[optuna.trial.FrozenTrial]:
    return optuna.load_study(study_name="test", storage=f"sqlite:///{tmp_path}/o.db").trials


def _states(trials) -> Counter:
    return Counter(t.state for t in trials)


def _check(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def test_killed_sweep_resumes_to_n_trials_without_duplicates(tmp_path):
    command = ("hydra.sweeper.n_trials=3", "kill_on_call=2")
    killed = _sweep(tmp_path, *command)
    assert killed.returncode != 0
    trials = _trials(tmp_path)
    assert [t.state for t in trials] == [TrialState.COMPLETE, TrialState.RUNNING]

    _check(_sweep(tmp_path, *command))  # the same command: resumes the study
    trials = _trials(tmp_path)
    assert _states(trials) == {TrialState.COMPLETE: 3, TrialState.FAIL: 1}
    interrupted = trials[1]
    assert interrupted.state == TrialState.FAIL and interrupted.user_attrs["interrupted"]
    param_sets = [tuple(sorted(t.params.items())) for t in trials]
    assert len(set(param_sets)) == len(param_sets)
    assert trials[0].value == pytest.approx(
        (trials[0].params["x"] - 2) ** 2 + trials[0].params["y"]
    )

    results = OmegaConf.load(tmp_path / "multirun" / "optimization_results.yaml")
    best = min((t for t in trials if t.state == TrialState.COMPLETE), key=lambda t: t.value)
    assert results.name == "test"
    assert results.best_value == pytest.approx(best.value)
    assert results.best_params == best.params


@pytest.mark.parametrize(
    ("fault", "reason"), [("nan_when_y=1", "non-finite"), ("raise_when_y=1", "RuntimeError")]
)
def test_nan_or_failing_trials_are_fail_and_the_sweep_goes_on(tmp_path, fault, reason):
    _check(_sweep(tmp_path, "hydra.sweeper.n_trials=4", fault))
    trials = _trials(tmp_path)
    assert len(trials) == 4
    for t in trials:
        if t.params["y"] == 1:
            assert t.state == TrialState.FAIL and reason in t.user_attrs["fail_reason"]
        else:
            assert t.state == TrialState.COMPLETE
    assert _states(trials)[TrialState.FAIL] >= 1  # seed 7 samples y=1 in trials 2 and 3


@pytest.mark.parametrize("mode", ["raise", "return"])
def test_trials_reporting_to_the_live_trial_are_pruned(tmp_path, mode):
    pruner = "hydra.sweeper.pruner={_target_:optuna.pruners.ThresholdPruner,upper:1.0}"
    _check(_sweep(tmp_path, "hydra.sweeper.n_trials=4", pruner, f"prune={mode}"))
    trials = _trials(tmp_path)
    assert len(trials) == 4
    for t in trials:
        expected = TrialState.PRUNED if t.intermediate_values[0] > 1.0 else TrialState.COMPLETE
        assert t.state == expected
    assert _states(trials)[TrialState.PRUNED] >= 1


def test_repeated_param_sets_are_not_rerun(tmp_path):
    _check(_sweep(tmp_path, "hydra.sweeper.n_trials=5", "x=choice(1.0, 3.0)", "y=0"))
    trials = _trials(tmp_path)
    assert _states(trials) == {TrialState.COMPLETE: 5}
    ran = [t for t in trials if "duplicate_of" not in t.user_attrs]
    assert len({t.params["x"] for t in ran}) == len(ran) <= 2
    job_dirs = [p for p in (tmp_path / "multirun").iterdir() if p.is_dir()]
    assert len(job_dirs) == len(ran)


def test_joblib_launcher_runs_batches_of_n_jobs(tmp_path):
    _check(
        _sweep(
            tmp_path,
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
            "hydra.sweeper.n_jobs=2",
            "hydra.sweeper.n_trials=4",
        )
    )
    trials = _trials(tmp_path)
    assert _states(trials) == {TrialState.COMPLETE: 4}
    assert len({tuple(sorted(t.params.items())) for t in trials}) == 4
    # Jobs ran in worker processes: no live trial there, so no intermediate values.
    assert all(not t.intermediate_values for t in trials)
