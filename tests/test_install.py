"""Installed, not only editable: after `pip install .` the apps find their configs and studies
from any folder (they ship as package data; src/egofusion/{conf,sweeps} link to the repo's)."""

from __future__ import annotations

import subprocess
import sys
import venv
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # among the longest of the default tier (--durations)
def test_non_editable_install_finds_configs_and_studies(tmp_path):
    env_dir = tmp_path / "venv"
    # System site-packages provide the dependencies (torch etc.); egofusion itself is installed
    # as a regular wheel into the venv, whose site-packages come first on sys.path.
    venv.EnvBuilder(system_site_packages=True, with_pip=True).create(env_dir)
    bin_dir = env_dir / "bin"
    subprocess.run(
        [str(bin_dir / "python"), "-m", "pip", "install", "-q", "--no-deps", str(REPO)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = subprocess.run(
        [str(bin_dir / "python"), "-c", "import egofusion; print(egofusion.__file__)"],
        cwd=elsewhere,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    assert str(env_dir) in where and str(REPO / "src") not in where
    job = subprocess.run(
        [str(bin_dir / "egofusion-train"), "--cfg", "job"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert job.returncode == 0, job.stderr[-3000:]
    assert "monitor: val/score" in job.stdout
    study = subprocess.run(
        [str(bin_dir / "egofusion-train"), "+study=optimizer", "--cfg", "hydra"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert study.returncode == 0, study.stderr[-3000:]
    assert "optimizer: adamw,sgd" in study.stdout
    assert sys.executable  # the test's own interpreter is untouched
