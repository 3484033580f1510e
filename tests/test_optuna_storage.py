"""Optuna storages shared by several sweeps: locks, race-free creation, stale trials, budgets.

The shared-study tests start sweeps at the same moment through tests/optuna_app/shared_study.py,
which also checks the study (exactly n_trials counted trials, one folder per trial, one
optimization_results.yaml per sweep). PostgreSQL has its own file, tests/test_postgres.py.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from omegaconf import OmegaConf
from optuna.trial import TrialState

from hydra_plugins.egofusion_optuna_sweeper.optuna_sweeper import stale_reason
from hydra_plugins.egofusion_optuna_sweeper.storage import (
    StudyLock,
    open_storage,
    resolve_storage_url,
    retry_integrity,
)

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO / "tests" / "optuna_app" / "shared_study.py"
APP = REPO / "tests" / "optuna_app" / "my_app.py"
# The tiny training run of a trial: tiny encoder, no KISS-ICP baseline.
TRAIN_TRIAL = ("encoder=test_tiny", "evaluation.baselines=[mean_motion]")


def run_shared_study(storage: str, work: Path, *overrides: str, app="toy", n_trials=4) -> dict:
    """Two sweeps on one study started together; the checker's report (asserted ok)."""
    command = [sys.executable, str(SHARED), "--storage", storage, "--work", str(work)]
    command += ["--app", app, "--n-trials", str(n_trials), "--", *overrides]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-6000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    print(report)  # wall time and trial counts, for the CI log (pytest -rA)
    return report


# --- unit tier ---------------------------------------------------------------------------


def test_journal_storage_keeps_a_study_across_processes(tmp_path):
    url = resolve_storage_url("journal://j/optuna.log", tmp_path)
    study = optuna.create_study(study_name="s", storage=open_storage(url))
    study.tell(study.ask({"x": optuna.distributions.FloatDistribution(0, 1)}), 1.0)
    code = (
        "import optuna; from hydra_plugins.egofusion_optuna_sweeper.storage import open_storage; "
        f"print(len(optuna.load_study(study_name='s', storage=open_storage({url!r})).trials))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stdout.strip() == "1", proc.stderr


@pytest.mark.parametrize("scheme", ["sqlite", "journal"])
def test_file_lock_excludes_other_processes(tmp_path, scheme):
    url = f"sqlite:///{tmp_path}/o.db" if scheme == "sqlite" else f"journal://{tmp_path}/o.log"
    code = (
        "import fcntl, sys; f = open(sys.argv[1], 'a+b')\n"
        "try: fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)\n"
        "except BlockingIOError: sys.exit(3)\n"
    )
    lock = StudyLock(url, "study:s")
    assert lock.kind == "file"
    with lock, lock:  # re-entrant within the process
        held = subprocess.run([sys.executable, "-c", code, str(lock._file)])
    free = subprocess.run([sys.executable, "-c", code, str(lock._file)])
    assert (held.returncode, free.returncode) == (3, 0)


def test_integrity_errors_are_retried_then_reported():
    import sqlalchemy.exc

    calls = []

    def flaky():
        calls.append(1)
        if len(calls) < 3:
            raise sqlalchemy.exc.IntegrityError("INSERT", {}, Exception("duplicate key"))
        return "created"

    assert retry_integrity(flaky, "creating it") == "created" and len(calls) == 3

    def always():
        raise sqlalchemy.exc.IntegrityError("INSERT", {}, Exception("duplicate key"))

    with pytest.raises(RuntimeError, match="creating it: still failing after 2 attempts"):
        retry_integrity(always, "creating it", attempts=2)


def _running_trial(study: optuna.Study, **attrs) -> optuna.trial.FrozenTrial:
    trial = study.ask()
    for key, value in attrs.items():
        trial.set_user_attr(key, value)
    return study._storage.get_trial(trial._trial_id)


def test_only_dead_owners_or_old_heartbeats_make_a_trial_stale():
    study = optuna.create_study()
    host, now, grace = socket.gethostname(), time.time(), 60.0
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        alive_here = _running_trial(study, sweeper={"host": host, "pid": live.pid})
        assert stale_reason(alive_here, host, grace, now) is None
        # On its own host the pid decides, even with a fresh heartbeat.
        gone_here = _running_trial(study, sweeper={"host": host, "pid": dead.pid}, heartbeat=now)
        assert "is gone" in stale_reason(gone_here, host, grace, now)
        ours = _running_trial(study, sweeper={"host": host, "pid": os.getpid()})
        assert "is gone" in stale_reason(ours, host, grace, now)  # a reused pid
        beating = _running_trial(study, sweeper={"host": "node7", "pid": 1}, heartbeat=now - 10)
        assert stale_reason(beating, host, grace, now) is None
        silent = _running_trial(study, sweeper={"host": "node7", "pid": 1}, heartbeat=now - 61)
        assert "no heartbeat for 61 s" in stale_reason(silent, host, grace, now)
        ownerless = _running_trial(study)  # e.g. from an older sweeper: judged by its start
        assert stale_reason(ownerless, host, grace, now) is None
        assert "no recorded owner" in stale_reason(ownerless, host, grace, now + 120)
    finally:
        live.kill()
        live.wait()


def test_schema_creation_survives_simultaneous_starts(tmp_path):
    """Three processes create the tables of one fresh SQLite file in the same instant."""
    url = f"sqlite:///{tmp_path}/fresh.db"
    start = time.time() + 2.0
    code = (
        "import sys, time; from hydra_plugins.egofusion_optuna_sweeper.storage import "
        "open_storage; time.sleep(max(0, float(sys.argv[2]) - time.time())); "
        "open_storage(sys.argv[1])"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, url, str(start)], stderr=subprocess.PIPE, text=True
        )
        for _ in range(3)
    ]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 3, "\n".join(errors)[-3000:]


# --- sweeps of tests/optuna_app ----------------------------------------------------------


@pytest.mark.e2e
@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_trial_folders_are_numbered_by_trial_when_duplicates_are_skipped(tmp_path, launcher):
    extra = ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"] if launcher == "joblib" else []
    command = [
        sys.executable,
        str(APP),
        "-m",
        f"hydra.sweeper.storage=sqlite:///{tmp_path}/o.db",
        f"hydra.sweep.dir={tmp_path}/multirun",
        "hydra.sweep.subdir=trial_${hydra.job.num}",
        "hydra.sweeper.n_trials=6",
        "hydra.sweeper.n_jobs=3",
        "x=choice(1.0, 3.0, 5.0)",
        "y=0",
        *extra,
    ]
    proc = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    trials = optuna.load_study(study_name="test", storage=f"sqlite:///{tmp_path}/o.db").trials
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 6
    ran = [t for t in trials if "duplicate_of" not in t.user_attrs]
    skipped = [t for t in trials if "duplicate_of" in t.user_attrs]
    # Batches of 3 trials (0-2, 3-5): some batch skips a trial and then runs a later one, where
    # launching the batch as consecutive job numbers would shift that trial's folder.
    assert any(
        s.number < r.number and s.number // 3 == r.number // 3 for s in skipped for r in ran
    ), [(t.number, t.params) for t in trials]
    folders = sorted(p.name for p in (tmp_path / "multirun").glob("trial_*"))
    assert folders == sorted(f"trial_{t.number}" for t in ran)
    for t in ran:
        folder = tmp_path / "multirun" / f"trial_{t.number}"
        assert t.user_attrs["output_dir"] == str(folder)
        assert sorted(OmegaConf.load(folder / ".hydra" / "overrides.yaml")) == sorted(
            t.user_attrs["overrides"]
        )
    for t in skipped:  # points at the folder of the trial it repeats
        assert (
            t.user_attrs["output_dir"]
            == trials[t.user_attrs["duplicate_of"]].user_attrs["output_dir"]
        )


@pytest.mark.e2e
@pytest.mark.parametrize("scheme", ["sqlite", "journal"])
def test_two_sweeps_started_together_share_the_budget(tmp_path, scheme):
    storage = {"sqlite": f"sqlite:///{tmp_path}/o.db", "journal": f"journal://{tmp_path}/o.log"}
    # Each trial sleeps 1.5 s, so the two sweeps overlap and both take trials.
    report = run_shared_study(storage[scheme], tmp_path / "work", "sleep_s=1.5")
    assert report["states"] == {"COMPLETE": 4}
    assert all(report["trials_per_sweep"]), report


# --- train.py sweeps ---------------------------------------------------------------------


def _train_overrides(tiny_overrides, cache_dir: Path, work: Path) -> list[str]:
    return [o for o in tiny_overrides(cache_dir, work) if not o.startswith("hydra.run")] + list(
        TRAIN_TRIAL
    )


@pytest.mark.slow
def test_train_sweep_prunes_trials_in_their_own_folders(tmp_path, tiny_cache_dir, tiny_overrides):
    """`train.py -m hparams_search=optuna` on the tiny preset, with a pruner that prunes."""
    db = f"sqlite:///{tmp_path}/optuna.db"
    command = [
        sys.executable,
        str(REPO / "train.py"),
        "-m",
        "hparams_search=optuna",
        *_train_overrides(tiny_overrides, tiny_cache_dir, tmp_path),
        f"hydra.sweeper.storage={db}",
        "hydra.sweeper.n_trials=3",
        f"hydra.sweep.dir={tmp_path}/multirun",
        # Prunes at the first validation whose val/score exceeds 0 (the tiny runs score ~0.7):
        # every trial, deterministically, one epoch before its end (max_epochs=2).
        "hydra.sweeper.pruner={_target_:optuna.pruners.ThresholdPruner,upper:0.0}",
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    proc = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    trials = optuna.load_study(study_name="optuna", storage=db).trials
    print({t.number: (t.state.name, t.intermediate_values) for t in trials})
    assert [t.state for t in trials] == [TrialState.PRUNED] * 3
    for t in trials:
        # The pruning callback reported val/score once, at epoch 0, then training stopped.
        assert list(t.intermediate_values) == [0] and t.intermediate_values[0] > 0, t
        assert "epoch 0" in t.user_attrs["prune_reason"]
        if "duplicate_of" not in t.user_attrs:
            folder = Path(t.user_attrs["output_dir"])
            assert folder == tmp_path / "multirun" / f"trial_{t.number}" and folder.is_dir()
    results = OmegaConf.load(tmp_path / "multirun" / "optimization_results.yaml")
    assert sorted(results.trials_run_here) == [
        t.number for t in trials if "duplicate_of" not in t.user_attrs
    ]


@pytest.mark.slow
def test_two_train_sweeps_share_one_journal_study(tmp_path, tiny_cache_dir, tiny_overrides):
    report = run_shared_study(
        f"journal://{tmp_path}/optuna.log",
        tmp_path / "work",
        *_train_overrides(tiny_overrides, tiny_cache_dir, tmp_path),
        app="train",
        n_trials=4,
    )
    assert report["counted"] == 4 and not report["states"].get("RUNNING"), report
