"""The README's and docs/' figures match the committed files in docs/results (issue 26 item 3).

``python -m egofusion.report.docs_tables --write`` rewrites the generated blocks; these tests
run its check mode on the repository, and on a copy of the pages and results where a figure,
a study folder or a provenance block was changed.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from egofusion.report import docs_tables
from egofusion.report.docs_tables import README, STUDIES_MD, check, write
from egofusion.report.docs_tables.formatting import _num

REPO = Path(__file__).resolve().parents[1]  # this checkout, wherever the package is installed


def _problems(root: Path) -> str:
    return "\n".join(str(p) for p in check(root))


def test_pages_match_the_committed_results():
    problems = check(REPO)
    assert not problems, (
        "pages out of date with docs/results (run `python -m egofusion.report.docs_tables "
        "--write`):\n" + "\n".join(str(p) for p in problems)
    )


@pytest.fixture
def copy(tmp_path: Path) -> Path:
    """README.md and docs/ (pages and results) in a temporary repository."""
    shutil.copy(REPO / "README.md", tmp_path / "README.md")
    shutil.copytree(REPO / "docs", tmp_path / "docs")
    assert check(tmp_path) == []
    return tmp_path


def test_a_changed_figure_names_page_block_and_line(copy: Path):
    page = copy / README
    text = page.read_text(encoding="utf-8")
    row = next(line for line in text.splitlines() if line.startswith("| default configuration |"))
    rpe = row.split(" | ")[2]  # "0.137 ± 0.007": test RPE, mean ± std over seeds
    wrong = row.replace(f"| {rpe} |", f"| 9{rpe[1:]} |", 1)
    page.write_text(text.replace(row, wrong, 1))
    problems = check(copy)
    assert len(problems) == 1, _problems(copy)
    p = problems[0]
    assert (p.page, p.block) == (README, "results-at-a-glance")
    assert p.line == 3  # header, rule, then the default configuration's row
    assert f"9{rpe[1:]}" in p.found and rpe in p.expected
    assert "README.md" in str(p) and "--write" in str(p)
    write(copy)
    assert check(copy) == []


def test_a_changed_result_file_makes_the_page_stale(copy: Path):
    csv = copy / "docs/results/precision/report.csv"
    csv.write_text(csv.read_text().replace("0.1437", "0.2437", 1))  # bf16-mixed test RPE
    problems = check(copy)
    assert [(p.page, p.block) for p in problems] == [(README, "results-at-a-glance")]
    write(copy)
    assert "0.244 ± 0.010" in (copy / README).read_text(encoding="utf-8")


def test_a_missing_study_is_skipped_and_a_new_one_picked_up(copy: Path):
    shutil.rmtree(copy / "docs/results/precision")
    shutil.copytree(copy / "docs/results/batch_size", copy / "docs/results/modality")
    write(copy)
    readme = (copy / README).read_text(encoding="utf-8")
    assert "[precision](docs/results/precision/report.md)" not in readme
    assert "| modalities | 8 / 12 / 16 |" in readme
    assert "`docs/results/modality/report.csv`" in readme
    studies = (copy / STUDIES_MD).read_text(encoding="utf-8")
    assert "`docs/results/precision/report.md` is not published yet" in studies
    # The new folder needs a section in STUDIES.md; the check says so, and nothing else.
    problems = check(copy)
    assert [(p.page, p.block, p.line) for p in problems] == [(STUDIES_MD, "study:modality", 0)]
    assert "docs/results/modality/ is published" in str(problems[0])
    text = (copy / STUDIES_MD).read_text(encoding="utf-8")
    marker = "<!-- generated: study:modality -->\n<!-- end generated -->\n"
    (copy / STUDIES_MD).write_text(text + "\n## Published: modalities\n\n" + marker)
    write(copy)
    assert check(copy) == []


def test_provenance_block_is_named(copy: Path):
    block = {
        "commit": "0123456789abcdef",
        "dirty": False,
        "machine": {"cpu_model": "Test CPU 9000", "cpu_cores": 8},
    }
    record = {"report": block, "runs": {"optimizer=adamw,seed=1": block}}
    (copy / "docs/results/optimizer/provenance.json").write_text(json.dumps(record))
    assert [p.block for p in check(copy)] == ["results-at-a-glance", "study:optimizer"]
    write(copy)
    line = "optimizer: runs at commit 0123456 on Test CPU 9000, 8 cores"
    assert line in (copy / README).read_text(encoding="utf-8")
    assert "runs at commit 0123456 on Test CPU 9000" in (copy / STUDIES_MD).read_text("utf-8")


def test_a_prose_figure_that_no_longer_matches_its_file(copy: Path):
    import re

    quick = json.loads(
        (copy / "docs/results/bench/quick_amd-epyc-avx2_2026-12-17.json").read_text()
    )
    slower = re.search(r"\d+x slower", quick["notes"]["bf16_note"]).group(
        0
    )  # as PERFORMANCE quotes
    page = copy / "docs/PERFORMANCE.md"
    assert slower in page.read_text(encoding="utf-8")
    page.write_text(page.read_text(encoding="utf-8").replace(slower, "1x slower"))
    problems = check(copy)
    assert [(p.page.name, p.block) for p in problems] == [("PERFORMANCE.md", "quote")]
    assert slower in str(problems[0]) and "notes.bf16_note" in str(problems[0])


def test_a_removed_block_is_reported(copy: Path):
    page = copy / "docs/EVALUATION.md"
    text = page.read_text(encoding="utf-8")
    start = text.index("<!-- generated: robustness -->")
    end = text.index("<!-- end generated -->", start) + len("<!-- end generated -->")
    page.write_text(text[:start] + text[end:])
    problems = check(copy)
    assert any(p.block == "robustness" and p.line == 0 for p in problems), _problems(copy)


def test_bench_tables_name_cpu_commit_and_date():
    text = docs_tables.bench_by_cpu(REPO, docs_tables.PERFORMANCE)
    bench = sorted((REPO / "docs/results/bench").glob("*.json"))
    for path in bench:
        data = json.loads(path.read_text())
        prov = data.get("provenance")
        # Files with a table of their own: the training-step options (PERFORMANCE.md), the
        # augmentation and temporal figures (CONFIGURATION.md, test_docs_tables_figures.py),
        # the world's generation, the epoch by part and the engine's overlap (PERFORMANCE.md).
        own = (
            "bench_engine_overlap",
            "bench_train_step",
            "bench_augment",
            "bench_temporal",
            "bench_imu",
            "bench_world",
            "bench_epoch",
        )
        if prov is None or data.get("benchmark") in own:
            continue
        row = next(
            line for line in text.splitlines() if f"({path.name})" in line or path.name in line
        )
        assert f"({prov['commit'][:7]}, {prov['end'][:10]})" in row
        assert f"**{prov['machine']['cpu_model']}" in text
    # A figure in a row is the file's value.
    quick = json.loads(
        (REPO / "docs/results/bench/quick_amd-epyc-avx2_2026-12-17.json").read_text()
    )
    assert _num(quick["lightning_over_plain"]) in text


def test_epoch_table_has_a_row_per_thread_count_of_each_file_with_its_commit():
    text = docs_tables.epoch_parts(REPO, docs_tables.PERFORMANCE)
    for path in sorted((REPO / "docs/results/bench").glob("epoch_*.json")):
        data = json.loads(path.read_text())
        rows = [line for line in text.splitlines() if f"{path.name})" in line]
        assert len(rows) == len(data["by_threads"])
        prov = data["provenance"]
        assert all(f"({prov['commit'][:7]}, {prov['end'][:10]})" in row for row in rows)
        for threads, child in data["by_threads"].items():
            assert any(f"| {child['epoch']['epoch_s']:.3g} |" in r for r in rows), threads


def _run(run_dir: Path, arm: str, seed: int, rpe: float, provenance: dict) -> None:
    """A finished run folder as train.py leaves it (no TensorBoard events)."""
    import yaml

    from egofusion.constants import METRIC_KEYS

    (run_dir / ".hydra").mkdir(parents=True)
    overrides = [f"augment={arm}", f"seed={seed}"]
    (run_dir / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    choices = {"hydra": {"runtime": {"choices": {"augment": arm}}}}
    (run_dir / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump(choices))
    (run_dir / "config_resolved.yaml").write_text(yaml.safe_dump({"seed": seed}))

    def block(scale: float) -> dict:
        seqs = {s: {k: scale * rpe * f for k in METRIC_KEYS} for s, f in (("09", 0.5), ("10", 1.5))}
        seqs["mean"] = {k: (seqs["09"][k] + seqs["10"][k]) / 2 for k in METRIC_KEYS}
        return seqs

    metrics = {"fusion": block(1.0), "mean_motion": block(3.0), "kiss_icp": block(0.1)}
    (run_dir / "metrics.json").write_text(json.dumps(metrics))
    summary = {
        "optimized_metric": "val/score",
        "value": rpe,
        "best_epoch": 2,
        "tested_epoch": 2,
        "val": {"rpe_trans": rpe, "rpe_rot": rpe, "score": rpe},
        "provenance": provenance,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary))


def test_a_study_written_by_egofusion_report_is_picked_up(copy: Path, tmp_path: Path):
    """A new study folder as egofusion-report writes it today, provenance.json included."""
    from egofusion.report import write_report

    block = {
        "commit": "fedcba9876543210",
        "dirty": False,
        "machine": {"cpu_model": "Test CPU 9000", "cpu_cores": 4},
    }
    runs = tmp_path / "multirun"
    rpes = {"none": (0.30, 0.32, 0.31), "strong": (0.20, 0.21, 0.19)}
    for arm, values in rpes.items():
        for seed, rpe in enumerate(values, start=1):
            _run(runs / f"augment={arm},seed={seed}", arm, seed, rpe, block)
    out = copy / "docs/results/augmentation"
    write_report(runs, out_dir=out)
    assert (out / "provenance.json").is_file()
    write(copy)
    readme = (copy / README).read_text(encoding="utf-8")
    row = next(line for line in readme.splitlines() if line.startswith("| augmentation |"))
    # test RPE is the fusion mean over 09 and 10, i.e. rpe itself; mean ± sample std over seeds
    assert "| none / strong | 0.310 ± 0.010 / 0.200 ± 0.010 |" in row
    assert "augmentation: runs at commit fedcba9 on Test CPU 9000, 4 cores" in readme
    # STUDIES.md's provenance table names the same commit and CPU, and the six runs
    studies = (copy / "docs/STUDIES.md").read_text(encoding="utf-8")
    row = next(line for line in studies.splitlines() if line.startswith("| [augmentation]"))
    assert "| fedcba9 | Test CPU 9000, 4 cores |" in row and "| 6, 0.0 h |" in row


def test_host_rows_show_load_and_machine_speed_at_start_and_end():
    from egofusion.report.docs_tables.performance import _host_rows

    host = {"loadavg_1min": 0.2, "loadavg_1min_end": 1.9, "torch_threads": 2,
            "gemm_fp32_gflops": 176.8, "gemm_fp32_gflops_end": 135.0}  # fmt: skip
    rows = _host_rows(host, "src")
    assert [r[1] for r in rows] == ["0.200 / 1.90", "177 / 135"]
    assert "2 torch threads" in rows[0][0] and "GEMM" in rows[1][0]
    assert _host_rows({"loadavg_1min": 0.5}, "src")[0][1] == "0.500"  # older files: start only


def test_engine_overlap_table_has_a_row_per_arm_of_each_file_with_its_commit():
    text = docs_tables.engine_overlap(REPO, docs_tables.PERFORMANCE)
    files = sorted((REPO / "docs/results/bench").glob("engine_overlap_*.json"))
    assert files, "no engine_overlap file is published"
    for path in files:
        data = json.loads(path.read_text())
        rows = [r for r in text.splitlines() if path.name in r]
        assert len(rows) == len(data["arms"])
        assert all(f"({data['provenance']['commit'][:7]}, " in r for r in rows)
        for arm, a in data["arms"].items():
            assert any(f"`{arm}`" in r and f"{a['fps']:.3g}" in r for r in rows), arm


def test_the_newest_main_job_is_the_latest_run_not_the_last_name(tmp_path: Path):
    from egofusion.report.docs_tables.results import _main_job

    bench = tmp_path / "docs/results/bench"
    bench.mkdir(parents=True)
    for name, end in (("main_job_x_2026-12-17_zzz.json", "2026-12-17T10:00:00+0000"),
                      ("main_job_x_2026-12-17_aaa.json", "2026-12-17T22:00:00+0000")):  # fmt: skip
        (bench / name).write_text(json.dumps({"provenance": {"end": end}}))
    path, data = _main_job(tmp_path)
    assert (
        path.name == "main_job_x_2026-12-17_aaa.json" and data["provenance"]["end"][11:13] == "22"
    )


def test_the_fresh_clone_line_gives_the_range_of_runs_that_did_the_same_work(tmp_path: Path):
    from egofusion.report.docs_tables.readme import fresh_clone

    bench = tmp_path / "docs/results/bench"
    bench.mkdir(parents=True)
    machine = {"cpu_model": "AMD EPYC", "cpu_cores": 2}
    stages = {"world_generation": 90, "preprocessing": 5, "training_16_epochs": 320,
              "test_and_baselines": 36}  # fmt: skip
    for name, end, wall, rpe in (
        ("main_job_a.json", "2026-12-17T10:00:00+0000", 830, 0.15),  # other work: not counted
        ("main_job_b.json", "2026-12-17T12:00:00+0000", 601, 0.1336),
        ("main_job_c.json", "2026-12-17T23:00:00+0000", 459, 0.1336),
    ):
        record = {"provenance": {"end": end, "commit": "0" * 40, "machine": machine},
                  "wall_s_total": wall, "stages_s": stages,
                  "test_mean": {"fusion": {"rpe_trans": rpe}}}  # fmt: skip
        (bench / name).write_text(json.dumps(record))
    line = fresh_clone(tmp_path, tmp_path / "README.md")
    assert "took **459 s**" in line and "2 runs there" in line and "459-601 s" in line
    (bench / "main_job_b.json").unlink()
    assert "runs there" not in fresh_clone(tmp_path, tmp_path / "README.md")
