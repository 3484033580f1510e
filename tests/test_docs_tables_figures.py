"""docs/DATA.md's IMU drift and docs/CONFIGURATION.md's augmentation and temporal-context cost
figures come from their committed JSONs (issue 26): the blocks quote the files' values, name
commit, CPU and load, and go stale when a file changes."""

from __future__ import annotations

import json
import shutil
import statistics
from pathlib import Path

import pytest

from egofusion.hardware import cpu_slug
from egofusion.report.docs_tables import check, write
from egofusion.report.docs_tables.augment import augment_figures
from egofusion.report.docs_tables.formatting import _num
from egofusion.report.docs_tables.imu import IMU_DRIFT, _length, imu_drift
from egofusion.report.docs_tables.pages import CONFIGURATION, DATA
from egofusion.report.docs_tables.results import BENCH
from egofusion.report.docs_tables.temporal import temporal_cost

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def copy(tmp_path: Path) -> Path:
    """README.md and docs/ (pages and results) in a temporary repository."""
    shutil.copy(REPO / "README.md", tmp_path / "README.md")
    shutil.copytree(REPO / "docs", tmp_path / "docs")
    assert check(tmp_path) == []
    return tmp_path


def _augment_path(root: Path) -> Path:
    return sorted((root / BENCH).glob("augment_*.json"))[-1]


def test_imu_block_quotes_the_json():
    data = json.loads((REPO / IMU_DRIFT).read_text())
    text = imu_drift(REPO, DATA)
    prov = data["provenance"]
    assert f"({prov['commit'][:7]}" in text and prov["machine"]["cpu_model"] in text
    assert prov["command"] in text
    by = {(e["preset"], e["sequence"]): e["imu"] for e in data["sequences"]}
    perfect_10 = by[("default", "10")][0]
    assert perfect_10["seed"] is None
    row = next(line for line in text.splitlines() if line.startswith("| default 10 |"))
    assert f"| {_length(perfect_10['10s']['position_m'])} |" in row
    # The noisy figures span every seed: the largest 60 s drift is the sentence's upper end.
    worst = max(r["60s"]["position_m"] for e in by.values() for r in e[1:] if r["span_s"] >= 59.9)
    assert f"-{worst:.0f} m in 60 s" in text
    ratio = data["accel_position_drift"]["ratio"]
    assert f"alone, {ratio:.2f}." in text


def test_a_changed_drift_json_makes_data_md_stale(copy: Path):
    path = copy / IMU_DRIFT
    data = json.loads(path.read_text())
    data["sequences"][1]["imu"][0]["10s"]["position_m"] = 0.0123
    path.write_text(json.dumps(data))
    problems = check(copy)
    assert [(p.page, p.block) for p in problems] == [(DATA, "imu-drift")], problems
    write(copy)
    assert "| 1.2 cm |" in (copy / DATA).read_text() and check(copy) == []


def test_augment_block_quotes_the_json_and_says_the_machine_was_shared():
    path = _augment_path(REPO)
    data = json.loads(path.read_text())
    text = augment_figures(REPO, CONFIGURATION)
    prov = data["provenance"]
    assert path.name in text and f"({prov['commit'][:7]}" in text
    assert prov["machine"]["cpu_model"] in text
    assert data["host"]["loadavg_1min"] >= 1.0  # it was run beside a study on 2 cores
    assert "timed on a shared machine (1-minute load average" in text
    change = data["flow_change_rms_px"]["blur-1.5-s0"]["rms_px"]
    assert f"{change:.2f}/" in text
    largest = max(c["rms_px"] for c in data["flow_change_rms_px"].values())
    assert data["flow_augment"]["strong"]["noise"]["std"][1] >= largest
    assert "covers the RMS change" in text


def test_augment_block_follows_the_newest_file_and_its_load(copy: Path):
    data = json.loads(_augment_path(copy).read_text())
    data["host"]["loadavg_1min"] = data["host"]["loadavg_1min_end"] = 0.1
    data["ms_per_sample"]["strong"]["median"] = 12.5
    data["flow_augment"]["strong"]["noise"]["std"] = [0.0, 0.1]
    (copy / BENCH / "augment_intel-xeon-avx512_2999-01-01.json").write_text(json.dumps(data))
    problems = check(copy)
    assert [(p.page, p.block) for p in problems] == [(CONFIGURATION, "augment-figures")]
    write(copy)
    page = (copy / CONFIGURATION).read_text()
    assert "`strong` 12.5 (" in page and "augment_intel-xeon-avx512_2999-01-01.json" in page
    assert "timed idle (1-minute load average 0.100" in page
    assert "falls short of the RMS change" in page


def test_augment_file_is_named_by_cpu_slug_and_date():
    path = _augment_path(REPO)
    prov = json.loads(path.read_text())["provenance"]
    assert path.name == f"augment_{cpu_slug(prov['machine'])}_{prov['end'][:10]}.json"


def _temporal_path(root: Path) -> Path:
    return sorted((root / BENCH).glob("temporal_*.json"))[-1]


def test_temporal_file_is_named_by_cpu_slug_and_date_and_its_ratios_are_paired():
    path = _temporal_path(REPO)
    data = json.loads(path.read_text())
    prov = data["provenance"]
    assert path.name == f"temporal_{cpu_slug(prov['machine'])}_{prov['end'][:10]}.json"
    assert prov["command"].startswith("python benchmarks/bench_temporal.py")
    arms = data["arms"]
    base = arms["none_b60"]["step_ms_per_repeat"]
    per_pair = arms["none_b12"]["step_ms_per_repeat"]
    for kind in ("gru", "transformer"):
        arm = arms[kind]
        ms = arm["step_ms_per_repeat"]
        assert len(ms) == data["repeats"] and arm["step_ms"] == statistics.median(ms)
        ratios = arm["step_over_none_b60_per_repeat"]
        assert ratios == pytest.approx([a / b for a, b in zip(ms, base, strict=True)])
        assert arm["step_over_none_b60"] == statistics.median(ratios)
        epoch = arm["epoch_over_none_b12_per_repeat"]
        w = data["window"]
        assert epoch == pytest.approx([a / (w * b) for a, b in zip(ms, per_pair, strict=True)])
        layers = data["temporal_layers_only"][kind]
        assert layers["fwd_bwd_ms"] == statistics.median(layers["fwd_bwd_ms_per_repeat"])


def test_temporal_block_quotes_the_json_and_says_the_machine_was_shared():
    path = _temporal_path(REPO)
    data = json.loads(path.read_text())
    text = temporal_cost(REPO, CONFIGURATION)
    prov = data["provenance"]
    assert path.name in text and f"({prov['commit'][:7]}" in text
    assert prov["machine"]["cpu_model"] in text and prov["command"] in text
    assert data["host"]["loadavg_1min"] >= 1.0  # it was run beside a study on 2 cores
    assert "timed on a shared machine (1-minute load average" in text
    gru, tf = data["arms"]["gru"], data["arms"]["transformer"]
    assert f"x{gru['step_over_none_b60']:.2f} [{gru['step_over_none_b60_min']:.2f} .. " in text
    assert f"x{tf['epoch_over_none_b12']:.2f} [" in text
    assert f"`transformer` {_num(tf['step_ms'])} ms [{_num(tf['step_ms_min'])} .. " in text
    layers = data["temporal_layers_only"]["gru"]
    assert f"{_num(layers['fwd_bwd_ms'])} ms [" in text


def test_temporal_block_follows_the_newest_file_and_its_load(copy: Path):
    data = json.loads(_temporal_path(copy).read_text())
    data["host"]["loadavg_1min"] = data["host"]["loadavg_1min_end"] = 0.1
    data["arms"]["gru"].update(step_over_none_b60=1.5, step_over_none_b60_min=1.25)
    (copy / BENCH / "temporal_intel-xeon-avx512_2999-01-01.json").write_text(json.dumps(data))
    problems = check(copy)
    assert [(p.page, p.block) for p in problems] == [(CONFIGURATION, "temporal-cost")]
    write(copy)
    page = (copy / CONFIGURATION).read_text()
    assert "x1.50 [1.25 .. " in page and "temporal_intel-xeon-avx512_2999-01-01.json" in page
    assert "timed idle (1-minute load average 0.100" in page
    assert check(copy) == []


def test_temporal_block_without_a_file_says_how_to_make_one(tmp_path: Path):
    assert "benchmarks/bench_temporal.py" in temporal_cost(tmp_path, CONFIGURATION)
