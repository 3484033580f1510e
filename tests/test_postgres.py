"""Optuna studies on a real PostgreSQL server, shared by sweeps started at the same moment.

Skipped unless ``EGOFUSION_TEST_PG_DSN`` names a server where the user may create databases,
e.g. ``postgresql+psycopg://egofusion@127.0.0.1:5433/postgres``; .ci/run starts a private one.
Each test gets a fresh database, because the race it checks is the creation of Optuna's tables.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

DSN = os.environ.get("EGOFUSION_TEST_PG_DSN")
pytestmark = pytest.mark.skipif(not DSN, reason="EGOFUSION_TEST_PG_DSN is not set")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO / "tests" / "optuna_app" / "shared_study.py"


@pytest.fixture
def fresh_db() -> str:
    """The SQLAlchemy URL of a new, empty database on the DSN's server; dropped afterwards."""
    psycopg = pytest.importorskip("psycopg", reason="pip install 'egofusion[postgres]'")
    from sqlalchemy.engine import make_url

    server = make_url(DSN)
    name = f"egofusion_test_{uuid.uuid4().hex[:10]}"
    conninfo = server.set(drivername="postgresql").render_as_string(hide_password=False)
    with psycopg.connect(conninfo, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    yield server.set(database=name).render_as_string(hide_password=False)
    with psycopg.connect(conninfo, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _shared_study(url: str, work: Path, *overrides: str, app="toy", n_trials=4) -> dict:
    import json

    command = [sys.executable, str(SHARED), "--storage", url, "--work", str(work)]
    command += ["--app", app, "--n-trials", str(n_trials), "--", *overrides]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-6000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    print(report)  # wall time and trial counts, for the CI log (pytest -s or -rA)
    return report


def test_schema_creation_survives_simultaneous_starts(fresh_db):
    """Plain Optuna fails here with UniqueViolation on pg_type_typname_nsp_index."""
    start = time.time() + 2.0
    code = (
        "import sys, time; from hydra_plugins.egofusion_optuna_sweeper.storage import "
        "open_storage; time.sleep(max(0, float(sys.argv[2]) - time.time())); "
        "open_storage(sys.argv[1])"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, fresh_db, str(start)], stderr=subprocess.PIPE, text=True
        )
        for _ in range(4)
    ]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, "\n".join(errors)[-3000:]


def test_two_toy_sweeps_share_a_fresh_postgres_study(fresh_db, tmp_path):
    report = _shared_study(fresh_db, tmp_path, "sleep_s=1.5")
    assert report["states"] == {"COMPLETE": 4}
    assert all(report["trials_per_sweep"]), report


@pytest.mark.slow
def test_two_train_sweeps_share_a_fresh_postgres_study(
    fresh_db, tmp_path, tiny_cache_dir, tiny_overrides
):
    """Two `python train.py -m hparams_search=optuna` on the tiny preset, one study."""
    overrides = [o for o in tiny_overrides(tiny_cache_dir, tmp_path) if not o.startswith("hydra.")]
    overrides += ["encoder=test_tiny", "evaluation.baselines=[mean_motion]"]
    report = _shared_study(fresh_db, tmp_path / "work", *overrides, app="train", n_trials=4)
    assert report["counted"] == 4 and not report["states"].get("RUNNING"), report
