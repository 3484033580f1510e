"""egofusion-bench: every measurement at a seconds-sized configuration, plus the JSON/table.

The full ``--quick`` run (minutes) is in the slow tier.
"""

from __future__ import annotations

import io
import json
import math

import pytest

from egofusion import bench
from egofusion.data.kitti import open_sequence


def test_kitti_like_sequence_is_valid(tmp_path):
    root = bench.write_kitti_like_sequence(
        tmp_path, n_frames=3, size=(311, 94), scale=0.25, scan_azimuth=100
    )
    seq = open_sequence(root, "00")
    assert len(seq) == 3 and seq.image_size == (311, 94) and seq.calib.scale == 0.25
    scan = seq.scan(0)
    assert scan.shape == (64 * 100, 4)
    # Ground returns 1.73 m below the sensor, obstacles within 4-80 m.
    assert scan[:, 2].min() > -1.9 and 3.0 < float(abs(scan[:, :2]).max()) < 81.0
    assert seq.depth(0).max() > 0  # some points land in the image


def test_passes_and_atomic_json(tmp_path):
    assert bench._passes("lightning_over_plain", 0.98) is True
    assert bench._passes("latency_ms_full", 120.0) is False
    assert bench._passes("loader_over_model", math.nan) is None
    out = bench.write_json(tmp_path / "sub" / "r.json", {"a": 1.5, "b": (1, 2)})
    assert json.loads(out.read_text()) == {"a": 1.5, "b": [1, 2]}
    assert [p.name for p in out.parent.iterdir()] == ["r.json"]  # no temp file left


def test_smoke_suite(tiny_cache_dir, tmp_path):
    settings = bench.BenchSettings.smoke(cache_dir=str(tiny_cache_dir))
    result = bench.run(settings)
    for key, (op, _, _, _) in bench.TARGETS.items():
        value = result[key]
        assert isinstance(value, float) and math.isfinite(value) and value > 0, key
        if op is not None:
            assert result["passed"][key] in (True, False), key
    assert result["latency_budget_ms"] == 100.0
    assert set(result["latency_split_ms_full"]) == {
        "read",
        "flow",
        "depth",
        "crop_normalise",
        "model",
    }
    d = result["details"]
    assert d["flops"]["paper"]["input_hw"] == [55, 288]  # Eigen crop at scale 0.25
    assert d["flops"]["cpu_preset"]["input_hw"] == [27, 144]
    assert d["memory"]["batch_size"] == settings.rss_batch
    path = bench.write_json(tmp_path / "bench.json", result)
    assert json.loads(path.read_text())["lightning_over_plain"] == result["lightning_over_plain"]
    buf = io.StringIO()
    bench.render_table(result, file=buf)
    assert "lightning_over_plain" in buf.getvalue() and "latency split full" in buf.getvalue()


@pytest.mark.slow
def test_quick_cli(tiny_cache_dir, tmp_path):
    out = tmp_path / "quick.json"
    assert bench.main(["--quick", "--json", str(out), "--cache-dir", str(tiny_cache_dir)]) == 0
    result = json.loads(out.read_text())
    assert result["settings"]["encoder"] == "resnet18"
    assert result["details"]["flops"]["paper"]["input_hw"] == [219, 1152]
    assert result["total_seconds"] < 300
