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
    aug = reproduce.evaluations(["augmentation"])["augmentation__augment=none,seed=3"]
    assert aug[0] == "augment=none,seed=3"
    assert aug[1][:2] == ["augment=none", "seed=3"] and "degrade_scales=[1,2]" in aug[1]
    # strong is the default: its runs are the default runs
    assert "augmentation__seed=3" in reproduce.evaluations(["augmentation"])
    deepvo = reproduce.plan(["deepvo_augmentation", "fusion_vs_deepvo"])
    assert len(deepvo) == 3 * 3 and "fusion=deepvo,seed=1" in deepvo
    # The default arm is one set of runs in every study that has it.
    both = reproduce.plan(["augmentation", "imu", "temporal", "optimizer"])
    assert len(both) == 3 + 3 * (3 + 2 + 2 + 1)  # augmentation: none, dissertation, randomized


def test_list_and_dry_run_name_every_folder(capsys, tmp_path):
    assert reproduce.main(["--list"]) == 0
    listing = capsys.readouterr().out
    for study in reproduce.STUDIES:
        assert f"docs/results/{study}/" in listing and f"egofusion-reproduce {study}" in listing
    assert "docs/results/bench/" in listing
    argv = ["optimizer", "--dry-run", "--pool", str(tmp_path / "pool"), "+debug=tiny"]
    argv += ["--records", str(tmp_path / "records")]
    assert reproduce.main(argv) == 0
    out = capsys.readouterr().out
    assert "6 runs in the pool, 0 complete, 6 to run" in out
    assert "optimizer=sgd seed=3" in out and "+debug=tiny" in out and "threads=1" in out
    assert "egofusion-report" in out and "--group-by optimizer" in out
    assert not (tmp_path / "pool").exists() and not (tmp_path / "records").exists()


def test_study_without_its_hardware_is_skipped(monkeypatch, capsys, tmp_path):
    from egofusion import hardware

    monkeypatch.setattr(hardware, "cpu_flags", lambda: frozenset({"avx2"}))
    assert reproduce.main(["precision", "--dry-run", "--pool", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "skip precision: needs native bf16" in out and "0 runs in the pool" in out


def _finished(folder, eval_pass=False, ckpt=False):
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text("{}")
    (folder / ("provenance.json" if eval_pass else "summary.json")).write_text("{}")
    if ckpt:
        (folder / "checkpoints").mkdir()
        (folder / "checkpoints" / "best.ckpt").write_bytes(b"weights")


def test_recorded_runs_are_not_run_again_and_passes_retrain_without_checkpoint(tmp_path):
    pool, records = tmp_path / "pool", tmp_path / "records"
    runs = reproduce.plan(["robustness"], seeds=[1, 2, 3])
    evals = reproduce.evaluations(["robustness"], seeds=[1, 2, 3])
    # seed 1: recorded with its pass; seed 2: recorded, its pass missing, checkpoint gone;
    # seed 3: trained in the pool (checkpoint there), nothing recorded
    _finished(records / "seed=1")
    _finished(records / "robustness__seed=1", eval_pass=True)
    _finished(records / "seed=2")
    _finished(pool / "seed=3", ckpt=True)
    jobs = {j.name: j for j in reproduce._jobs(runs, evals, pool, records, 2, [])}
    assert set(jobs) == {"seed=2", "seed=3"}
    assert jobs["seed=2"].train is not None, "its pass needs the checkpoint: train again"
    assert jobs["seed=3"].train is None and list(jobs["seed=3"].evals) == ["robustness__seed=3"]
    # A record is the run folder without its checkpoints, replacing an older one atomically.
    reproduce.record(pool / "seed=3", records, "seed=3")
    (pool / "seed=3" / "metrics.json").write_text('{"new": 1}')
    dest = reproduce.record(pool / "seed=3", records, "seed=3")
    assert (dest / "metrics.json").read_text() == '{"new": 1}'
    assert not (dest / "checkpoints").exists()
    assert sorted(p.name for p in records.iterdir()) == [
        "robustness__seed=1", "seed=1", "seed=2", "seed=3"
    ]  # fmt: skip


def test_an_unfinished_run_folder_is_moved_aside_before_its_rerun(tmp_path, capsys):
    pool = tmp_path / "pool"
    (pool / "seed=1" / "checkpoints").mkdir(parents=True)
    (pool / "seed=1" / "checkpoints" / "best.ckpt").write_bytes(b"a killed run's")
    runs = {"seed=1": ["seed=1"]}
    failed = reproduce._run_all(runs, pool, 1, ["--this-flag-makes-train-fail"], False, print)
    assert failed == ["seed=1"]
    (aside,) = pool.glob("seed=1.killed-*")
    assert (aside / "checkpoints" / "best.ckpt").read_bytes() == b"a killed run's"
    assert not (pool / "seed=1" / "checkpoints").exists()


@pytest.mark.slow
def test_reproduce_runs_then_reports_and_resumes(tiny_cache_dir, tmp_path, monkeypatch, capsys):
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
    # each run recorded without its checkpoints, the report made from the records
    records = tmp_path / "docs" / "results" / "runs"
    assert sorted(p.name for p in records.iterdir()) == [
        "optimizer=sgd,seed=1", "optimizer=sgd,seed=2", "seed=1", "seed=2"
    ]  # fmt: skip
    assert not list(records.rglob("*.ckpt")) and not list(records.rglob("*.png"))
    from egofusion.report.runs import read_scalars

    pool_curves, curves = (
        read_scalars(tmp_path / "pool" / "seed=1"),
        read_scalars(records / "seed=1"),
    )
    assert set(curves) == set(pool_curves) and "val/score" in curves  # images left out only
    text = (tmp_path / "results" / "optimizer" / "report.md").read_text()
    assert "Grouped by (--group-by): `optimizer` (adamw, sgd)" in text
    assert "## Provenance" in text
    record = json.loads((tmp_path / "results" / "optimizer" / "provenance.json").read_text())
    assert all(b is not None for b in record["runs"].values()) and len(record["runs"]) == 4
    # The pool gone (a new session's checkout), the records alone say nothing is left to run.
    import shutil

    shutil.rmtree(tmp_path / "pool")
    assert reproduce.main([*argv, "--dry-run", "--no-report"]) == 0
    assert "4 runs in the pool, 4 complete, 0 to run" in capsys.readouterr().out
