"""egofusion-reproduce: one command per published folder, one pool of runs (issue 26 item 2)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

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


def test_list_and_dry_run_name_every_folder(capsys, tmp_path, monkeypatch):
    repo = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(repo)
    assert reproduce.main(["--list"]) == 0
    listing = capsys.readouterr().out
    for study in reproduce.STUDIES:
        assert f"docs/results/{study}/" in listing and f"egofusion-reproduce {study}" in listing
    # every measurement file with the command it records
    assert "docs/results/bench/" in listing and "docs/results/imu_drift/" in listing
    for path in (repo / "docs/results/bench").glob("*.json"):
        assert f"    {path.name}: " in listing
    assert "main_job_amd-epyc-avx2_2026-12-17.json: python benchmarks/bench_main_job.py" in listing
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
    # A record is the run folder without its checkpoints, replacing an older one atomically,
    # and it names no machine's folders.
    (pool / "seed=3" / "config_resolved.yaml").write_text(
        f"dirpath: {(pool / 'seed=3').resolve()}/checkpoints\ncache_dir: {tmp_path.resolve()}/c\n"
    )
    reproduce.record(pool / "seed=3", records, "seed=3", root=tmp_path)
    text = (records / "seed=3" / "config_resolved.yaml").read_text()
    assert text == "dirpath: ./checkpoints\ncache_dir: <checkout>/c\n"
    (pool / "seed=3" / "metrics.json").write_text('{"new": 1}')
    dest = reproduce.record(pool / "seed=3", records, "seed=3")
    assert (dest / "metrics.json").read_text() == '{"new": 1}'
    assert not (dest / "checkpoints").exists()
    assert sorted(p.name for p in records.iterdir()) == [
        "robustness__seed=1", "seed=1", "seed=2", "seed=3"
    ]  # fmt: skip


def test_an_unfinished_run_folder_is_moved_aside_before_its_rerun(tmp_path, monkeypatch):
    pool = tmp_path / "pool"
    (pool / "seed=1" / "checkpoints").mkdir(parents=True)
    (pool / "seed=1" / "checkpoints" / "best.ckpt").write_bytes(b"a killed run's")
    seen = []

    def failing_train(cmd, **kwargs):  # the rerun starts in a clean folder, then fails
        seen.append(sorted(p.name for p in (pool / "seed=1").iterdir()))
        return subprocess.CompletedProcess(cmd, 2)

    monkeypatch.setattr(reproduce.subprocess, "run", failing_train)
    failed = reproduce._run_all({"seed=1": ["seed=1"]}, pool, 1, [], False, print)
    assert failed == ["seed=1"]
    assert seen == [["reproduce.log"]]
    (aside,) = pool.glob("seed=1.killed-*")
    assert (aside / "checkpoints" / "best.ckpt").read_bytes() == b"a killed run's"
    assert not (pool / "seed=1" / "checkpoints").exists()


# A killed run's folder, written as train.py leaves it after its first epoch: last.ckpt (the
# training state, with the best-checkpoint tracker of this folder) and best.ckpt (weights).
_TINY = ["+debug=tiny"]


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory):
    """The resolved config of ``train.py seed=1 +debug=tiny``, as a checkpoint stores it."""
    return reproduce._train_config(["seed=1", *_TINY], tmp_path_factory.mktemp("cfg"))


def _killed(run_dir, config):
    import torch

    folder = run_dir / "checkpoints"
    folder.mkdir(parents=True)
    state = {
        "monitor": "val/score",
        "dirpath": str(folder),
        "best_model_path": str(folder / "best.ckpt"),
        "best_model_score": torch.tensor(0.5),
    }
    block = {"config": config}
    last = {"epoch": 0, "global_step": 2, "egofusion": block, "optimizer_states": [{}]}
    last["callbacks"] = {"BestCheckpoint{'monitor': 'val/score'}": state}
    torch.save(last, folder / "last.ckpt")
    torch.save({"epoch": 0, "global_step": 2, "egofusion": block}, folder / "best.ckpt")
    return folder


def test_a_killed_run_continues_from_its_last_checkpoint_in_place(
    tmp_path, tiny_config, monkeypatch
):
    pool = tmp_path / "pool"
    _killed(pool / "seed=1", tiny_config)
    calls = []

    def fake_run(cmd, **kwargs):
        calls.append(cmd)
        return subprocess.CompletedProcess(cmd, 0)

    monkeypatch.setattr(reproduce.subprocess, "run", fake_run)
    lines = []
    assert reproduce._run_all({"seed=1": ["seed=1"]}, pool, 1, _TINY, False, lines.append) == []
    ((cmd,),) = [calls]
    assert cmd[-1] == f"ckpt_path='{pool / 'seed=1' / 'checkpoints' / 'last.ckpt'}'"
    assert "1 to run (1 continuing a killed run)" in lines[0]
    assert any(
        "continuing the killed run seed=1" in line and "1 epoch trained" in line for line in lines
    )
    assert not list(pool.glob("*.killed-*"))  # the folder stays, its best.ckpt with it
    assert (pool / "seed=1" / "checkpoints" / "best.ckpt").is_file()


@pytest.mark.parametrize(
    "spoil, why",
    [
        (lambda d, c: (d / "best-v1.ckpt").write_bytes(b"x"), "best-v1.ckpt: not the best"),
        (lambda d, c: (d / "best.ckpt").unlink(), "the tracked best.ckpt is missing"),
        (lambda d, c: _rewrite(d / "best.ckpt", global_step=4), "written after last.ckpt"),
        (lambda d, c: _rewrite(d / "last.ckpt", optimizer_states=[]), "no training state"),
        (lambda d, c: _rewrite_config(d, c, seed=2), "seed: checkpoint 2 != configured 1"),
        (
            lambda d, c: _rewrite_config(d, c, optimizer={**c["optimizer"], "lr": 0.5}),
            "optimizer.lr",
        ),
        (lambda d, c: _retrack(d, dirpath="/elsewhere/checkpoints"), "tracks its best"),
        (lambda d, c: (d / "last.ckpt").write_bytes(b"truncated"), "cannot read"),
    ],
    ids=[
        "stale-best-v1",
        "best-missing",
        "best-after-last",
        "weights-only-last",
        "other-seed",
        "other-lr",
        "tracker-elsewhere",
        "truncated-last",
    ],
)
def test_a_killed_run_that_cannot_continue_exactly_is_moved_aside(
    tmp_path, tiny_config, spoil, why
):
    run_dir = tmp_path / "seed=1"
    spoil(_killed(run_dir, tiny_config), tiny_config)
    last, reason = reproduce._continuation(run_dir, ["seed=1", *_TINY])
    assert last is None and why in reason
    jobs = reproduce._jobs({"seed=1": ["seed=1"]}, {}, tmp_path, tmp_path, 1, _TINY)
    assert not jobs[0].resume and not any(a.startswith("ckpt_path=") for a in jobs[0].train)


def test_an_unfinished_folder_without_last_ckpt_is_moved_aside_and_says_why(tmp_path):
    pool = tmp_path / "pool"
    (pool / "seed=1" / "checkpoints").mkdir(parents=True)
    lines = []
    reproduce._run_all({"seed=1": ["seed=1"]}, pool, 1, _TINY, True, lines.append)
    assert any("aside" in line and "(no checkpoints/last.ckpt)" in line for line in lines)
    assert (pool / "seed=1").is_dir()  # a dry run moves nothing


def _rewrite(path, **changes):
    import torch

    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    torch.save({**ckpt, **changes}, path)


def _rewrite_config(folder, config, **changes):
    _rewrite(folder / "last.ckpt", egofusion={"config": {**config, **changes}})


def _retrack(folder, **changes):
    import torch

    ckpt = torch.load(folder / "last.ckpt", map_location="cpu", weights_only=False)
    for state in ckpt["callbacks"].values():
        state.update(changes)
    torch.save(ckpt, folder / "last.ckpt")


@pytest.mark.slow
def test_a_killed_tiny_run_continues_to_the_uninterrupted_end(
    tiny_cache_dir, tmp_path, run_train, monkeypatch
):
    """A real run killed after its first epoch's checkpoints (here: a 1-epoch run whose
    results are removed) continues to 2 epochs in its folder: one best.ckpt, the best over
    both parts, and the test stage's outputs."""
    import torch

    monkeypatch.chdir(tmp_path)  # the runs write outputs/latest.txt
    pool = tmp_path / "pool"
    extra = [
        *_TINY,
        f"data.cache_dir={tiny_cache_dir}",
        "evaluation.baselines=[mean_motion]",
        "encoder=test_tiny",
    ]
    first = ["seed=1", *extra, "trainer.max_epochs=1", f"hydra.run.dir='{pool / 'seed=1'}'"]
    run_train(first, tmp_path)
    for name in ("metrics.json", "summary.json"):
        (pool / "seed=1" / name).unlink()
    lines = []
    assert reproduce._run_all({"seed=1": ["seed=1"]}, pool, 1, extra, False, lines.append) == []
    assert any("continuing the killed run seed=1" in line for line in lines), lines
    run = pool / "seed=1"
    assert reproduce._complete(run) and not list(pool.glob("*.killed-*"))
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["best.ckpt", "last.ckpt"]
    last = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    history = last["egofusion"]["val_history"]
    assert [h["epoch"] for h in history] == [0, 1]
    best = torch.load(run / "checkpoints" / "best.ckpt", map_location="cpu", weights_only=False)
    assert best["epoch"] == min(history, key=lambda h: h["score"])["epoch"]
    assert json.loads((run / "summary.json").read_text())["best_epoch"] == best["epoch"]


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
    missing = set(pool_curves) - set(curves)
    assert not missing and "metrics/val/score" in curves, missing  # images left out only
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


def test_an_evaluation_pass_reports_the_val_score_of_the_run_it_evaluated(tmp_path):
    trained, copy = tmp_path / "seed=1", tmp_path / "report" / "seed=1"
    _finished(trained)
    (trained / "summary.json").write_text('{"val": {"score": 0.25}}')
    (trained / "events.out.tfevents.1.host.0").write_bytes(b"curves")
    _finished(copy, eval_pass=True)
    reproduce._with_training(trained, copy)
    assert (copy / "summary.json").read_text() == '{"val": {"score": 0.25}}'
    assert (copy / "training" / "events.out.tfevents.1.host.0").read_bytes() == b"curves"
