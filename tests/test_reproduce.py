"""egofusion-reproduce: one command per published folder, one pool of runs (issue 26 item 2)."""

from __future__ import annotations

import json

import pytest

from egofusion import reproduce


def test_shared_arms_are_one_set_of_runs():
    """The defaults with seeds 1-3 are in four studies and trained once."""
    pool = reproduce.plan(["optimizer", "batch_size", "fusion_vs_deepvo"])
    assert len(pool) == 6 + 9 + 6 - 2 * 3
    assert {"seed=1", "seed=2", "seed=3"} <= set(pool)
    assert pool["optimizer=sgd,seed=2"] == ["optimizer=sgd", "seed=2"]
    assert reproduce.run_name({"data.batch_size": "12", "seed": "1"}) == "seed=1"
    # The robustness study evaluates the shared default runs; it trains nothing of its own.
    assert set(reproduce.plan(["robustness"])) == {"seed=1", "seed=2", "seed=3"}
    evals = reproduce.evaluations(["robustness"])
    assert evals["robustness__seed=2"][0] == "seed=2"
    assert any(o.startswith("degrade=") for o in evals["robustness__seed=2"][1])
    # An evaluation pass carries its run's overrides, so the report groups it by arm and seed.
    aug = reproduce.evaluations(["augmentation"])["augmentation__augment=strong,seed=3"]
    assert aug[0] == "augment=strong,seed=3"
    assert aug[1][:2] == ["augment=strong", "seed=3"] and "degrade_scales=[1,2]" in aug[1]
    # The default arm is one set of runs in every study that has it.
    both = reproduce.plan(["augmentation", "imu", "temporal", "optimizer"])
    assert len(both) == 3 + 3 * (3 + 2 + 2 + 1)  # augmentation: none, strong, randomized world


def test_list_and_dry_run_name_every_folder(capsys, tmp_path):
    assert reproduce.main(["--list"]) == 0
    listing = capsys.readouterr().out
    for study in reproduce.STUDIES:
        assert f"docs/results/{study}/" in listing and f"egofusion-reproduce {study}" in listing
    assert "docs/results/bench/" in listing
    argv = ["optimizer", "--dry-run", "--pool", str(tmp_path / "pool"), "+debug=tiny"]
    assert reproduce.main(argv) == 0
    out = capsys.readouterr().out
    assert "6 runs in the pool, 0 complete, 6 to run" in out
    assert "optimizer=sgd seed=3" in out and "+debug=tiny" in out and "threads=1" in out
    assert "egofusion-report" in out and "--group-by optimizer" in out
    assert not (tmp_path / "pool").exists()  # a dry run writes nothing


def test_study_without_its_hardware_is_skipped(monkeypatch, capsys, tmp_path):
    from egofusion import hardware

    monkeypatch.setattr(hardware, "cpu_flags", lambda: frozenset({"avx2"}))
    assert reproduce.main(["precision", "--dry-run", "--pool", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "skip precision: needs native bf16" in out and "0 runs in the pool" in out


@pytest.mark.slow
def test_reproduce_runs_then_reports_and_resumes(tiny_cache_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = [
        "optimizer",
        "--seeds",
        "1,2",
        "--pool",
        "pool",
        "--out",
        "results",
        "+debug=tiny",
        f"data.cache_dir={tiny_cache_dir}",
        "evaluation.baselines=[mean_motion]",
        "encoder=test_tiny",
    ]
    assert reproduce.main(argv) == 0
    text = (tmp_path / "results" / "optimizer" / "report.md").read_text()
    assert "Grouped by (--group-by): `optimizer` (adamw, sgd)" in text
    assert "## Provenance" in text
    record = json.loads((tmp_path / "results" / "optimizer" / "provenance.json").read_text())
    assert all(b is not None for b in record["runs"].values()) and len(record["runs"]) == 4
    assert reproduce.main([*argv, "--dry-run"]) == 0  # everything is there: nothing to run
