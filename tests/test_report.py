"""egofusion-report over fake run folders written here: Hydra's YAML, metrics.json, real
TensorBoard events (torch's SummaryWriter) and robustness.csv, in the layout train.py writes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from egofusion import report
from egofusion.constants import METRIC_KEYS

# conf/config.yaml: hydra.job.config.override_dirname.exclude_keys
EXCLUDE_KEYS = [
    "data.root",
    "ckpt_path",
    "resume",
    "hparams_search",
    "experiment",
    "trainer.max_epochs",
]
OPTIMIZERS = {"adamw": "torch.optim.AdamW", "sgd": "torch.optim.SGD"}
# fusion mean rpe_trans per (optimizer, seed); sgd seed 2 is the killed run
RPE = {("adamw", 1): 0.10, ("adamw", 2): 0.20, ("sgd", 1): 0.50}
T_REL = {("adamw", 1): 2.0, ("adamw", 2): 4.0, ("sgd", 1): 9.0}
VAL = {
    ("adamw", 1): [1.0, 0.5, 0.6],
    ("adamw", 2): [0.9, 0.3, 0.4],
    ("sgd", 1): [1.2, 1.0, 0.8],
    ("sgd", 2): [1.3, 1.1],  # killed during epoch 3
}


def _metrics(rpe: float, t_rel: float) -> dict:
    def block(scale: float) -> dict:
        seqs = {
            "09": {k: scale * (1.0 if k != "t_rel" else t_rel) * 0.5 for k in METRIC_KEYS},
            "10": {k: scale * (1.0 if k != "t_rel" else t_rel) * 1.5 for k in METRIC_KEYS},
        }
        seqs["09"]["rpe_trans"], seqs["10"]["rpe_trans"] = scale * rpe * 0.5, scale * rpe * 1.5
        seqs["mean"] = {k: (seqs["09"][k] + seqs["10"][k]) / 2 for k in METRIC_KEYS}
        return seqs

    out = {"fusion": block(1.0), "mean_motion": block(3.0), "kiss_icp": block(0.1)}
    out["kiss_icp"]["10"]["ate"] = None  # NaN is written as null
    return out


def make_run(
    run_dir: Path,
    overrides: list[str],
    *,
    choices: dict | None = None,
    config: dict | None = None,
    metrics: dict | None = None,
    val: list[float] | None = None,
    train: list[float] | None = None,
) -> Path:
    """A run folder as train.py leaves it (metrics=None: killed before the test stage)."""
    from torch.utils.tensorboard import SummaryWriter

    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    hydra_yaml = {
        "hydra": {
            "runtime": {"choices": choices or {}},
            "job": {"config": {"override_dirname": {"exclude_keys": EXCLUDE_KEYS}}},
        }
    }
    (run_dir / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump(hydra_yaml))
    (run_dir / "config_resolved.yaml").write_text(yaml.safe_dump(config or {}))
    if metrics is not None:
        (run_dir / "metrics.json").write_text(json.dumps(metrics))
    if val is not None:
        writer = SummaryWriter(log_dir=str(run_dir / "tensorboard"))
        for epoch, v in enumerate(val):
            step = 10 * (epoch + 1) - 1  # Lightning logs epoch scalars at the global step
            t = (train or [x + 0.1 for x in val])[epoch]
            writer.add_scalar("train/loss_epoch", t, step)
            writer.add_scalar("loss_epoch/train", t, step)
            writer.add_scalar("val/loss", v, step)
            writer.add_scalar("train/loss_step", t + 0.05, step)
        writer.close()
        (run_dir / "checkpoints").mkdir()
        (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"")
    return run_dir


@pytest.fixture(scope="module")
def multirun(tmp_path_factory) -> Path:
    """optimizer in {adamw, sgd} x seed in {1, 2}; `optimizer=sgd,seed=2` has no metrics.json.
    data.batch_size is 4 for seed 1 and 8 for seed 2 (only in the resolved config)."""
    root = tmp_path_factory.mktemp("multirun") / "2024-01-01" / "12-00-00"
    for opt in OPTIMIZERS:
        for seed in (1, 2):
            key = (opt, seed)
            config = {
                "seed": seed,
                "optimizer": {"_target_": OPTIMIZERS[opt], "lr": 1e-3},
                "data": {"batch_size": 4 * seed, "modalities": ["rgb", "flow"]},
            }
            make_run(
                root / f"optimizer={opt},seed={seed}",
                [f"optimizer={opt}", f"seed={seed}", "trainer.max_epochs=3"],
                choices={"optimizer": opt, "fusion": "intermediate"},
                config=config,
                metrics=_metrics(RPE[key], T_REL[key]) if key in RPE else None,
                val=VAL[key],
            )
    (root / "multirun.yaml").write_text("hydra: {}\n")
    return root


def _csv(path: Path) -> pd.DataFrame:
    return pd.read_csv(path, dtype={"seeds": str})


def test_report_over_half_finished_multirun(multirun, capsys):
    assert report.main([str(multirun)]) == 0
    md, csv = multirun / "report.md", multirun / "report.csv"
    assert md.is_file() and csv.is_file()

    df = _csv(csv)
    assert list(df.columns) == ["group", "optimizer", *report.SUMMARY_COLUMNS]
    assert list(df["optimizer"]) == ["adamw", "sgd"]  # one row per configuration, seeds pooled
    adamw, sgd = df.iloc[0], df.iloc[1]
    assert adamw["n"] == 2 and adamw["seeds"] == "1,2" and adamw["n_incomplete"] == 0
    assert sgd["n"] == 1 and sgd["n_incomplete"] == 1 and sgd["model"] == "fusion"

    # mean ± std (sample std) over seeds
    assert adamw["rpe_trans_mean"] == pytest.approx(0.15)
    assert adamw["rpe_trans_std"] == pytest.approx(np.std([0.10, 0.20], ddof=1))
    assert adamw["t_rel_mean"] == pytest.approx(3.0)
    assert adamw["t_rel_std"] == pytest.approx(math.sqrt(2.0))
    assert adamw["val_loss_best_mean"] == pytest.approx((0.5 + 0.3) / 2)
    assert adamw["val_loss_final_mean"] == pytest.approx((0.6 + 0.4) / 2)
    assert adamw["train_loss_final_mean"] == pytest.approx((0.7 + 0.5) / 2)
    assert adamw["mean_motion_rpe_trans_mean"] == pytest.approx(3.0 * 0.15)
    assert adamw["kiss_icp_rpe_trans_std"] == pytest.approx(0.1 * np.std([0.1, 0.2], ddof=1))
    assert sgd["rpe_trans_mean"] == pytest.approx(0.5)
    assert math.isnan(sgd["rpe_trans_std"])  # one seed: no std
    assert sgd["val_loss_best_mean"] == pytest.approx(0.8)  # the killed run is not averaged in
    assert sgd["epochs_mean"] == 3

    text = md.read_text()
    assert text.startswith("# egofusion report")
    # No machine's folders (issue 26): the folder by name, and a provenance section.
    assert str(multirun.resolve()) not in text and f"`{multirun.name}`" in text
    assert "## Provenance" in text and "This report: `" in text
    record = json.loads((md.parent / "provenance.json").read_text())
    assert record["report"]["machine"]["cpu_model"] and set(record["runs"]) >= {
        "optimizer=sgd,seed=2"
    }
    assert "4 runs: 3 complete, 1 incomplete" in text
    assert "Varied parameters: `optimizer` (adamw, sgd)" in text  # seed and max_epochs are not
    assert "`optimizer=sgd,seed=2`" in text and report.INCOMPLETE_REASON in text
    incomplete_row = next(line for line in text.splitlines() if "optimizer=sgd,seed=2" in line)
    assert "| 2 |" in incomplete_row  # epochs completed, from the events
    assert "0.15 ± 0.07071" in text  # summary cell of adamw rpe_trans
    assert "### optimizer=adamw (n=2)" in text  # per-sequence table per group
    assert "| fusion | 09 |" in text and "| kiss_icp | mean |" in text

    plots = multirun / "report_plots"
    for name in ("loss_curves.png", "test_metrics.png"):
        assert (plots / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"](report_plots/{name})" in text
    assert not list(plots.glob(".*.tmp"))  # atomic writes leave no temporaries
    assert "3 complete, 1 incomplete" in capsys.readouterr().out


def test_group_by_a_resolved_config_key(multirun, tmp_path):
    out = tmp_path / "report"
    assert report.main([str(multirun), "--group-by", "data.batch_size", "--out", str(out)]) == 0
    df = _csv(out / "report.csv")
    assert list(df["data.batch_size"]) == [4, 8]
    # batch 4 = seed 1 of both optimizers, batch 8 = adamw seed 2 (sgd seed 2 is incomplete)
    assert list(df["n"]) == [2, 1]
    assert df.iloc[0]["rpe_trans_mean"] == pytest.approx((0.10 + 0.50) / 2)
    assert df.iloc[1]["rpe_trans_mean"] == pytest.approx(0.20)
    assert "Grouped by (--group-by): `data.batch_size` (4, 8)" in (out / "report.md").read_text()
    assert (out / "report_plots" / "loss_curves.png").is_file()


def test_two_varied_keys_get_a_figure_each(tmp_path):
    for opt in OPTIMIZERS:
        for lr in ("0.1", "0.01"):
            make_run(
                tmp_path / f"lr={lr},optimizer={opt}",
                [f"optimizer={opt}", f"optimizer.lr={lr}"],
                metrics=_metrics(0.1, 1.0),
                val=[1.0, 0.5],
            )
    rep = report.write_report(tmp_path)
    assert rep.keys == ["optimizer", "optimizer.lr"]
    assert list(rep.summary["group"]) == [
        "optimizer=adamw,optimizer.lr=0.01",
        "optimizer=adamw,optimizer.lr=0.1",
        "optimizer=sgd,optimizer.lr=0.01",
        "optimizer=sgd,optimizer.lr=0.1",
    ]
    for name in ("loss_curves_optimizer.png", "loss_curves_optimizer.lr.png"):
        assert (tmp_path / "report_plots" / name).is_file()


def test_missing_override_falls_back_to_hydra_choice(tmp_path):
    """Single runs in outputs/: one overrides the optimizer, the other ran the default."""
    make_run(tmp_path / "a", [], choices={"optimizer": "adamw"}, metrics=_metrics(0.1, 1.0))
    make_run(
        tmp_path / "b", ["optimizer=sgd"], choices={"optimizer": "sgd"}, metrics=_metrics(0.3, 1.0)
    )
    runs = report.collect_runs(tmp_path)
    assert report.varied_keys(runs) == ["optimizer"]
    assert [r.value("optimizer") for r in runs] == ["adamw", "sgd"]


def test_one_configuration_many_seeds(tmp_path):
    for seed in (1, 2, 3):
        # keys Hydra keeps out of the job folder name (a checkpoint path) are not parameters
        overrides = [f"seed={seed}", f"ckpt_path=/runs/{seed}/best.ckpt"]
        make_run(tmp_path / f"seed={seed}", overrides, metrics=_metrics(0.1 * seed, 1.0))
    rep = report.write_report(tmp_path)
    assert rep.keys == [] and len(rep.summary) == 1
    assert rep.summary.iloc[0]["rpe_trans_mean"] == pytest.approx(0.2)
    assert rep.summary.iloc[0]["rpe_trans_std"] == pytest.approx(0.1)
    assert "Varied parameters: none" in rep.markdown.read_text()
    assert not [c for c in rep.figures if c.startswith("Loss curves")]  # no events


def test_robustness_tables_are_aggregated(tmp_path):
    for seed, noise in ((1, 0.2), (2, 0.4)):
        run = make_run(tmp_path / f"seed={seed}", [f"seed={seed}"], metrics=_metrics(0.1, 1.0))
        rows = [
            {"degradation": "clean", "sequence": "09", "RPE (m)": 0.1, "Δ RPE (m)": 0.0},
            {"degradation": "noise", "sequence": "09", "RPE (m)": 0.1 + noise, "Δ RPE (m)": noise},
        ]
        pd.DataFrame(rows).to_csv(run / "robustness.csv", index=False)
        # a robustness pass writes its own metrics.json below the run: not a run of its own
        make_run(run / "noise", [], metrics=_metrics(9.0, 9.0))
    rep = report.write_report(tmp_path)
    assert len(rep.runs) == 2
    table = report.robustness_summary(rep.runs)
    assert list(table.index) == [("clean", "09"), ("noise", "09")]
    assert table.loc[("noise", "09"), "Δ RPE (m) mean"] == pytest.approx(0.3)
    assert table.loc[("noise", "09"), "n"] == 2
    text = rep.markdown.read_text()
    assert "## Robustness" in text and "| noise | 09 | 2 |" in text
    # the same table as a file, per configuration (what docs/ is generated from)
    written = pd.read_csv(tmp_path / "report_robustness.csv", dtype={"sequence": str})
    assert list(written.columns[:4]) == ["group", "degradation", "sequence", "n"]
    noise = written[written["degradation"] == "noise"].iloc[0]
    assert noise["Δ RPE (m) mean"] == pytest.approx(0.3) and noise["n"] == 2
    assert noise["Δ RPE (m) std"] == pytest.approx(np.std([0.2, 0.4], ddof=1))


def test_no_robustness_file_without_robustness_passes(tmp_path):
    make_run(tmp_path / "seed=1", ["seed=1"], metrics=_metrics(0.1, 1.0))
    report.write_report(tmp_path)
    assert not (tmp_path / "report_robustness.csv").exists()


def test_resumed_run_keeps_the_last_value_per_step():
    events = [(1.0, 9, 1.0), (2.0, 19, 0.8), (3.0, 19, 0.7), (4.0, 29, 0.6)]
    steps, values = report.runs.merge_steps(events)
    np.testing.assert_array_equal(steps, [9, 19, 29])
    np.testing.assert_allclose(values, [1.0, 0.7, 0.6])


def test_lightning_epoch_scalar_places_a_resumed_run(tmp_path):
    """A run resumed from epoch 2 into a new folder logs only epochs 3 and 4."""
    from torch.utils.tensorboard import SummaryWriter

    run = make_run(tmp_path / "resumed", ["ckpt_path=x/last.ckpt"], metrics=_metrics(0.1, 1.0))
    writer = SummaryWriter(log_dir=str(run / "tensorboard"))
    for epoch, step in ((2, 29), (3, 39)):
        writer.add_scalar("epoch", float(epoch), step)  # Lightning's 0-based epoch
        writer.add_scalar("val/loss", 1.0 / epoch, step)
    writer.close()
    loaded = report.load_run(run, tmp_path)
    np.testing.assert_array_equal(loaded.val_epoch, [3, 4])
    assert loaded.epochs == 4 and len(loaded.train_loss) == 0


def test_empty_folder_exits_2_naming_it(tmp_path, capsys):
    assert report.main([str(tmp_path)]) == 2
    assert str(tmp_path) in capsys.readouterr().err
    assert report.main([str(tmp_path / "nope")]) == 2
    assert not (tmp_path / "report.md").exists()


def test_unknown_group_by_key_exits_2(multirun, tmp_path, capsys):
    assert report.main([str(multirun), "--group-by", "no.such.key", "--out", str(tmp_path)]) == 2
    assert "no.such.key" in capsys.readouterr().err


# ------------------------------------------------------------------ seeds and significance
# Per seed: test rpe_trans clearly apart (adamw lower), test t_rel drawn from one distribution
# (the same values in another order), val/score from summary.json.
SEEDS = (1, 2, 3, 4)
STUDY = {
    "adamw": {"rpe": [0.10, 0.12, 0.11, 0.13], "t_rel": [2.0, 3.0, 4.0, 5.0]},
    "sgd": {"rpe": [0.30, 0.33, 0.31, 0.32], "t_rel": [4.0, 2.0, 5.0, 3.0]},
}
VAL_SCORE = {"adamw": [0.50, 0.55, 0.60, 0.52], "sgd": [0.90, 0.80, 0.85, 0.95]}


def _summary_json(run_dir: Path, score: float) -> None:
    summary = {
        "optimized_metric": "val/score",
        "value": score,
        "best_epoch": 2,
        "val": {"rpe_trans": 0.6 * score, "rpe_rot": 0.4 * score, "score": score},
    }
    (run_dir / "summary.json").write_text(json.dumps(summary))


def _study(root: Path, seeds=SEEDS, configs=STUDY) -> Path:
    for opt, values in configs.items():
        for i, seed in enumerate(seeds):
            run = make_run(
                root / f"optimizer={opt},seed={seed}",
                [f"optimizer={opt}", f"seed={seed}"],
                choices={"optimizer": opt},
                metrics=_metrics(values["rpe"][i], values["t_rel"][i]),
            )
            _summary_json(run, VAL_SCORE.get(opt, VAL_SCORE["sgd"])[i])
    return root


def _welch_by_hand(a, b) -> float:
    """Two-sided p of Welch's test from the textbook formulas (no ttest_ind)."""
    from scipy.stats import t as student_t

    a, b = np.asarray(a, float), np.asarray(b, float)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    return 2.0 * student_t.sf(abs(t), df)


def test_confidence_intervals_and_n_per_configuration(tmp_path):
    from scipy.stats import t as student_t

    rep = report.write_report(_study(tmp_path))
    df = _csv(rep.csv)
    assert list(df["optimizer"]) == ["adamw", "sgd"] and list(df["n"]) == [4, 4]
    assert list(df["seeds"]) == ["1,2,3,4"] * 2
    for (_, row), opt in zip(df.iterrows(), STUDY, strict=True):
        for prefix, values in (
            ("rpe_trans", STUDY[opt]["rpe"]),
            ("t_rel", STUDY[opt]["t_rel"]),
            ("val_score", VAL_SCORE[opt]),
        ):
            mean, sd = np.mean(values), np.std(values, ddof=1)
            half = student_t.ppf(0.975, len(values) - 1) * sd / math.sqrt(len(values))
            assert row[f"{prefix}_mean"] == pytest.approx(mean)
            assert row[f"{prefix}_std"] == pytest.approx(sd)
            assert row[f"{prefix}_ci_low"] == pytest.approx(mean - half)
            assert row[f"{prefix}_ci_high"] == pytest.approx(mean + half)
    # the interval of 4 seeds is wider than mean ± 2 std / sqrt(n) (t_3 = 3.18 > 1.96)
    adamw = df.iloc[0]
    assert adamw["rpe_trans_ci_high"] - adamw["rpe_trans_mean"] > 1.96 * adamw[
        "rpe_trans_std"
    ] / math.sqrt(4)
    text = rep.markdown.read_text()
    assert "## 95 % confidence intervals over seeds" in text
    assert "4 from summary.json" not in text and "8 from summary.json" in text


def test_welch_verdicts_different_and_equal_distributions(tmp_path):
    rep = report.write_report(_study(tmp_path))
    (rpe,) = rep.tests["rpe_trans"]
    p = _welch_by_hand(STUDY["adamw"]["rpe"], STUDY["sgd"]["rpe"])
    assert rpe.best == "adamw" and rpe.other == "sgd" and rpe.p == pytest.approx(p)
    assert rpe.p < 0.001 and rpe.significant and rpe.primary
    # Primary metrics (val/score, test RPE): one family, Holm over metrics x comparisons.
    assert rpe.verdict == "adamw < sgd on test RPE (p < 0.001, Holm over 2 primary tests p < 0.001)"
    (t_rel,) = rep.tests["t_rel"]
    assert t_rel.p == pytest.approx(1.0) and not t_rel.significant and not t_rel.primary
    assert t_rel.verdict.startswith("exploratory: adamw") and "not a claim" in t_rel.verdict
    (score,) = rep.tests["val_score"]
    assert score.significant and score.p == pytest.approx(
        _welch_by_hand(VAL_SCORE["adamw"], VAL_SCORE["sgd"])
    )
    family = report.stats.holm([score.p, rpe.p])
    assert [score.p_adjusted, rpe.p_adjusted] == pytest.approx(family)
    # The difference comes with its Welch interval, which excludes 0 where p < 0.05.
    a, s = np.asarray(STUDY["adamw"]["rpe"]), np.asarray(STUDY["sgd"]["rpe"])
    assert rpe.diff == pytest.approx(a.mean() - s.mean()) and rpe.diff_low < rpe.diff_high < 0
    text = rep.markdown.read_text()
    assert "## Significance" in text and "cannot rank" not in text
    assert f"- {rpe.verdict}" in text and f"- {t_rel.verdict}" in text


def test_moderate_difference_reports_its_p_value(tmp_path):
    """Overlapping seeds: the verdict carries the p-value from the Welch formula."""
    configs = {
        "adamw": {"rpe": [0.10, 0.14, 0.12, 0.16], "t_rel": [1.0] * 4},
        "sgd": {"rpe": [0.12, 0.17, 0.15, 0.19], "t_rel": [1.0, 1.1, 0.9, 1.0]},
    }
    rep = report.write_report(_study(tmp_path, configs=configs))
    (rpe,) = rep.tests["rpe_trans"]
    p = _welch_by_hand(configs["adamw"]["rpe"], configs["sgd"]["rpe"])
    assert 0.05 < p < 0.5 and rpe.p == pytest.approx(p)
    fmt = report.stats.format_p
    assert rpe.verdict.startswith(f"adamw vs sgd on test RPE: not established (p = {fmt(p)}")
    assert rpe.diff_low < 0 < rpe.diff_high  # the interval holds 0: not established
    text = rep.markdown.read_text()
    assert "Smallest difference these seeds can detect" in text and "difference [95 %]" in text


def test_one_seed_per_configuration_cannot_rank(tmp_path, capsys):
    root = _study(tmp_path, seeds=(1,))
    assert report.main([str(root)]) == 0
    rep_text = (root / "report.md").read_text()
    assert "cannot rank" in rep_text
    assert "adamw vs sgd on test RPE: cannot compare: n = 1 and 1 seeds" in rep_text
    assert list(_csv(root / "report.csv")["n"]) == [1, 1]
    assert "cannot rank" in capsys.readouterr().out


def test_three_configurations_best_against_each_other_holm_adjusted(tmp_path):
    configs = {
        "adam": {"rpe": [0.20, 0.22, 0.21, 0.23], "t_rel": [1.0, 2.0, 3.0, 4.0]},
        "adamw": {"rpe": [0.10, 0.12, 0.11, 0.13], "t_rel": [1.0, 2.0, 3.0, 4.0]},
        "sgd": {"rpe": [0.30, 0.33, 0.31, 0.32], "t_rel": [1.0, 2.0, 3.0, 4.0]},
    }
    rep = report.write_report(_study(tmp_path, configs=configs))
    tests = rep.tests["rpe_trans"]
    assert [(c.best, c.other) for c in tests] == [("adamw", "adam"), ("adamw", "sgd")]
    raw = [_welch_by_hand(configs["adamw"]["rpe"], configs[o]["rpe"]) for o in ("adam", "sgd")]
    # Holm over the primary family: val/score and test RPE, 2 comparisons each.
    family = [c.p for c in rep.tests["val_score"]] + raw
    expected = report.stats.holm(family)[-2:]
    for c, p, p_adj in zip(tests, raw, expected, strict=True):
        assert c.p == pytest.approx(p) and c.p_adjusted == pytest.approx(p_adj)
        assert c.significant and "primary tests" in c.verdict
    assert all(not c.significant for c in rep.tests["t_rel"])  # identical distributions


def test_holm_and_describe_edge_cases():
    assert report.stats.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    adj = report.stats.holm([math.nan, 0.02])
    assert math.isnan(adj[0]) and adj[1] == pytest.approx(0.02)
    one = report.describe([0.3, math.nan, None])
    assert one.n == 1 and one.mean == 0.3 and math.isnan(one.std) and math.isnan(one.ci_low)
    assert report.describe([]).n == 0
    # identical seeds in both configurations: no test is possible, and the verdict says so
    (same,) = report.compare({"a": [1.0, 1.0], "b": [2.0, 2.0]}, "ate", "test ATE")
    assert math.isnan(same.p) and "no spread over seeds" in same.verdict


def test_val_score_sources_summary_events_and_rpe_events(tmp_path):
    """summary.json first; old runs fall back to the best val/score event, or to val/score
    recomputed from the logged val/rpe_trans and val/rpe_rot; NaN where none exists."""
    from torch.utils.tensorboard import SummaryWriter

    from egofusion.constants import val_score

    new = make_run(tmp_path / "new", ["seed=1"], metrics=_metrics(0.1, 1.0))
    _summary_json(new, 0.42)
    old = make_run(tmp_path / "old", ["seed=2"], metrics=_metrics(0.1, 1.0))
    rpe_only = make_run(tmp_path / "rpe_only", ["seed=3"], metrics=_metrics(0.1, 1.0))
    writer = SummaryWriter(log_dir=str(old / "tensorboard"))
    for step, v in ((9, 0.9), (19, 0.4), (29, 0.6)):
        writer.add_scalar("val/score", v, step)
    writer.close()
    writer = SummaryWriter(log_dir=str(rpe_only / "tensorboard"))
    for step, (t, r) in ((9, (0.5, 0.4)), (19, (0.3, 0.2))):
        writer.add_scalar("val/rpe_trans", t, step)
        writer.add_scalar("val/rpe_rot", r, step)
    writer.close()
    bare = make_run(tmp_path / "bare", ["seed=4"], metrics=_metrics(0.1, 1.0))
    (bare / "summary.json").write_text("{not json")  # unreadable: treated as absent
    runs = {r.name: r for r in report.collect_runs(tmp_path)}
    assert runs["new"].val_score == pytest.approx(0.42)
    assert runs["new"].val_score_source == "summary.json"
    assert runs["old"].val_score == pytest.approx(0.4) and runs["old"].val_score_source == "events"
    assert runs["rpe_only"].val_score == pytest.approx(val_score(0.3, 0.2), rel=1e-6)
    assert math.isnan(runs["bare"].val_score) and runs["bare"].val_score_source is None
    rep = report.write_report(tmp_path)
    assert rep.summary.iloc[0]["n"] == 4
    assert "1 missing (no summary.json and no val/score events)" in rep.markdown.read_text()


def test_provenance_section_counts_commits_data_and_machines(tmp_path):
    """Two commits among the runs: the report says so, with what each run recorded."""
    from egofusion.report.markdown import _provenance_markdown
    from egofusion.report.runs import Run

    def block(commit: str, digest: str) -> dict:
        return {
            "commit": commit * 40,
            "dirty": commit == "b",
            "command": "python train.py -m seed=1,2",
            "machine": {"cpu_model": "AMD EPYC", "cpu_cores": 2, "cpu_flags": {"avx2": True}},
            "versions": {"torch": "2.14.1", "lightning": "2.6.6", "egofusion": "0.1.0"},
            "data_digest": {"sha256": digest * 64, "sequences": ["09", "10"]},
            "config_hash": commit * 16,
            "start": "2026-12-17T04:00:00",
            "end": "2026-12-17T04:10:00",
            "wall_s": 600.0,
        }

    runs = [
        Run(path=tmp_path / "a", name="seed=1", summary={"provenance": block("a", "1")}),
        Run(path=tmp_path / "b", name="seed=2", summary={"provenance": block("b", "1")}),
        Run(path=tmp_path / "c", name="seed=3"),
    ]
    text = "\n".join(_provenance_markdown(runs, None))
    assert "aaaaaaaaaaaa (1), bbbbbbbbbbbb dirty (1)" in text
    assert "1111111111111111 (09, 10) (2)" in text and "AMD EPYC, 2 cores, AVX2 (2)" in text
    assert "more than one commit or data digest" in text
    assert "median 600 s" in text and "Runs without a provenance record: `seed=3`" in text


def test_detectable_difference_and_welch_interval_by_hand():
    from scipy.stats import t as student_t

    # Two configurations of 3 seeds, sd 1 each: (t(0.975, 4) + t(0.8, 4)) * 1 * sqrt(2/3).
    mdd = report.stats.detectable_difference({"a": [0.0, 1.0, 2.0], "b": [1.0, 2.0, 3.0]})
    by_hand = (student_t.ppf(0.975, 4) + student_t.ppf(0.8, 4)) * math.sqrt(2 / 3)
    assert mdd == pytest.approx(by_hand) and mdd == pytest.approx(3.035, abs=1e-3)
    assert math.isnan(report.stats.detectable_difference({"a": [1.0], "b": [2.0]}))
    diff, low, high = report.stats.welch_interval([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])
    half = student_t.ppf(0.975, 4) * math.sqrt(2 / 3)  # equal variances: Welch df = 4
    assert diff == -1.0 and (low, high) == pytest.approx((-1 - half, -1 + half))


def test_robustness_verdicts_per_arm_and_the_dissertations_tolerance(tmp_path):
    """Two augmentation arms x 3 seeds: the arm whose RPE barely moves under brightness is the
    least affected, Holm over the section's tests, and only it is within Table 4.3's tolerance."""
    deltas = {"none": (0.09, 0.10, 0.11), "strong": (0.001, 0.002, 0.003)}
    for arm, values in deltas.items():
        for seed, d in zip((1, 2, 3), values, strict=True):
            run = make_run(
                tmp_path / f"augment={arm},seed={seed}",
                [f"augment={arm}", f"seed={seed}"],
                choices={"augment": arm},
                metrics=_metrics(0.1, 1.0),
            )
            rows = [
                {"degradation": "clean", "sequence": "mean", "Δ RPE (m)": 0.0, "Δ RPE (deg)": 0.0},
                {"degradation": "brightness_contrast-0.3-s0", "sequence": "09",
                 "Δ RPE (m)": 5.0, "Δ RPE (deg)": 5.0},  # per-sequence rows: not compared
                {"degradation": "brightness_contrast-0.3-s0", "sequence": "mean",
                 "Δ RPE (m)": d, "Δ RPE (deg)": d / 10},
            ]  # fmt: skip
            pd.DataFrame(rows).to_csv(run / "robustness.csv", index=False)
    from egofusion.report.grouping import group_label, group_runs
    from egofusion.report.robustness import robustness_tests, tolerance_table

    rep = report.write_report(tmp_path, group_by=["augment"])
    groups = group_runs(rep.runs, ["augment"])
    tests = robustness_tests(groups, lambda v: group_label(["augment"], v))
    assert set(tests) == {f"brightness_contrast-0.3-s0 Δ RPE ({u})" for u in ("m", "deg")}
    (c,) = tests["brightness_contrast-0.3-s0 Δ RPE (m)"]
    assert (c.best, c.other) == ("augment=strong", "augment=none")
    assert c.significant and c.p < c.p_adjusted <= 2 * c.p  # Holm over the section's 2 tests
    within = {(t.group, t.column): t.within for t in tolerance_table(groups, "/".join)}
    assert within[("strong", "Δ RPE (m)")] == "yes" and within[("none", "Δ RPE (m)")] == "no"
    text = rep.markdown.read_text()
    assert "## Robustness verdicts" in text and "## Against the dissertation's tolerance" in text
    assert (
        "augment=strong < augment=none on Δ test RPE (m) under brightness_contrast-0.3-s0" in text
    )
