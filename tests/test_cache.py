"""Preprocessing cache: round trip, key, kill safety, sequences without LiDAR."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from egofusion.data import cache as cache_mod
from egofusion.data.cache import (
    CacheInvalid,
    MissingModality,
    PrepConfig,
    build_caches,
    build_sequence_cache,
    cache_folder,
    load_cache,
)
from egofusion.data.crop import eigen_crop_box
from egofusion.data.depth import project_lidar
from egofusion.data.flow import FlowEstimator
from egofusion.data.kitti import MissingLidarWarning, open_sequence
from egofusion.geometry import relative_targets
from egofusion.testing.kitti_fixture import write_kitti_sequence

SIZE = (155, 47)  # (W, H) of the synthetic presets; Eigen crop at scale 0.125 is 144x27
SCALE = 0.125
N = 6


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    write_kitti_sequence(root, "00", n_frames=N, size=SIZE, scale=SCALE, seed=1)
    write_kitti_sequence(root, "01", n_frames=4, size=SIZE, scale=SCALE, seed=2)
    write_kitti_sequence(root, "03", n_frames=4, size=SIZE, scale=SCALE, with_velodyne=False)
    return root


def _quiet_build(*args, **kwargs):
    return build_sequence_cache(*args, progress=False, **kwargs)


def test_round_trip_shapes_dtypes_and_values(root, tmp_path):
    entry = _quiet_build(root, "00", tmp_path)
    seq = open_sequence(root, "00")
    top, left, h, w = eigen_crop_box(SIZE, SCALE)
    assert (h, w) == (27, 144)
    expect = {
        "rgb": ((N, 3, h, w), np.uint8),
        "flow": ((N - 1, 2, h, w), np.float16),
        "depth": ((N, 1, h, w), np.float16),
        "targets": ((N - 1, 3), np.float64),
        "poses": ((N, 4, 4), np.float64),
        "flow_stats": ((N - 1, 2, 5), np.float64),
        "depth_stats": ((N, 5), np.float64),
    }
    for name, (shape, dtype) in expect.items():
        arr = np.load(entry.path / f"{name}.npy", mmap_mode="r")
        assert arr.shape == shape and arr.dtype == dtype, name
    assert entry.path.parent.name == "prep" and entry.path.name.startswith("00-")
    assert entry.image_size == (w, h)
    rows, cols = slice(top, top + h), slice(left, left + w)
    np.testing.assert_array_equal(entry.rgb[2], seq.image(2)[rows, cols].transpose(2, 0, 1))
    np.testing.assert_allclose(entry.targets, relative_targets(seq.poses))
    np.testing.assert_array_equal(entry.poses, seq.poses)
    d = project_lidar(seq.scan(3), seq.calib.P2, seq.calib.T_cam0_velo, SIZE)[rows, cols]
    np.testing.assert_allclose(entry.depth[3, 0], d, rtol=1e-3)
    assert (entry.depth[3] > 0).any()
    # Manifest statistics agree with the arrays.
    stats = entry.manifest["stats"]
    f = np.asarray(entry.flow, dtype=np.float64)
    np.testing.assert_allclose(stats["flow"]["sum"], f.sum(axis=(0, 2, 3)), rtol=1e-9)
    np.testing.assert_allclose(stats["flow"]["min"], f.min(axis=(0, 2, 3)))
    dd = np.asarray(entry.depth, dtype=np.float64)
    assert stats["depth"]["count"] == (dd > 0).sum()
    np.testing.assert_allclose(stats["depth"]["sumsq"], (dd**2).sum(), rtol=1e-9)


def test_float16_flow_close_to_float32(root, tmp_path):
    entry = _quiet_build(root, "00", tmp_path)
    seq = open_sequence(root, "00")
    top, left, h, w = eigen_crop_box(SIZE, SCALE)
    f32 = FlowEstimator("dis", "medium")(seq.image(1), seq.image(2))[top : top + h, left : left + w]
    f16 = np.asarray(entry.flow[1], dtype=np.float32).transpose(1, 2, 0)
    # float16 keeps 11 significant bits: relative error <= 2**-11 plus subnormal slack.
    np.testing.assert_allclose(f16, f32, rtol=2**-10, atol=1e-4)
    assert np.abs(f32).max() > 0.1  # the factory's texture moves, flow is not trivially 0


def test_key_changes_with_preset_and_reuse(root, tmp_path):
    seq = open_sequence(root, "00")
    a = _quiet_build(root, "00", tmp_path, PrepConfig(flow_preset="medium"))
    mtime = (a.path / "rgb.npy").stat().st_mtime_ns
    again = _quiet_build(root, "00", tmp_path, PrepConfig(flow_preset="medium"))
    assert again.path == a.path and (a.path / "rgb.npy").stat().st_mtime_ns == mtime  # reused
    b = _quiet_build(root, "00", tmp_path, PrepConfig(flow_preset="fast"))
    assert b.path != a.path and b.manifest["key"] != a.manifest["key"]
    assert b.path == cache_folder(tmp_path, seq, PrepConfig(flow_preset="fast"))
    c = _quiet_build(root, "00", tmp_path, PrepConfig(flow_method="farneback"))
    d = _quiet_build(root, "00", tmp_path, PrepConfig(max_frames=4))
    assert len({a.path, b.path, c.path, d.path}) == 4 and d.n_frames == 4


def test_missing_or_corrupt_manifest_is_not_loaded_and_rebuilt(root, tmp_path):
    entry = _quiet_build(root, "00", tmp_path)
    folder = entry.path
    (folder / "manifest.json").unlink()  # arrays on disk, no manifest: a kill before the end
    with pytest.raises(CacheInvalid, match="no manifest"):
        load_cache(folder)
    rebuilt = _quiet_build(root, "00", tmp_path)
    assert rebuilt.path == folder and load_cache(folder).n_frames == N

    (folder / "manifest.json").write_text('{"complete": true, "key": ')  # truncated JSON
    with pytest.raises(CacheInvalid, match="unreadable"):
        load_cache(folder)
    assert _quiet_build(root, "00", tmp_path).n_frames == N

    # A manifest that disagrees with an array (truncated file) is refused as well.
    data = (folder / "flow.npy").read_bytes()
    (folder / "flow.npy").write_bytes(data[: len(data) // 2])
    with pytest.raises(CacheInvalid):
        load_cache(folder)
    assert _quiet_build(root, "00", tmp_path).flow.shape[0] == N - 1


def test_kill_midway_leaves_nothing_loadable(root, tmp_path, monkeypatch):
    calls = {"n": 0}

    class Dying(FlowEstimator):
        def __call__(self, a, b):
            calls["n"] += 1
            if calls["n"] == 3:
                raise KeyboardInterrupt  # stands in for a kill between two frames
            return super().__call__(a, b)

    monkeypatch.setattr("egofusion.data.flow.FlowEstimator", Dying)
    with pytest.raises(KeyboardInterrupt):
        _quiet_build(root, "00", tmp_path)
    folder = cache_folder(tmp_path, open_sequence(root, "00"), PrepConfig())
    assert folder.is_dir() and not (folder / "manifest.json").exists()
    with pytest.raises(CacheInvalid):
        load_cache(folder)
    monkeypatch.undo()
    entry = _quiet_build(root, "00", tmp_path)  # the rerun completes it
    assert entry.path == folder and entry.flow.shape[0] == N - 1
    assert not list(folder.glob("*.tmp-*"))


def test_rerun_reuses_complete_sequences(root, tmp_path, monkeypatch):
    first = build_caches(root, ["00", "01"], tmp_path, progress=False)
    (first["01"].path / "manifest.json").unlink()
    built = []
    real = cache_mod.build_sequence_cache

    def spy(root_, seq_id, *a, **k):
        entry = real(root_, seq_id, *a, **k)
        built.append((seq_id, (entry.path / "rgb.npy").stat().st_mtime_ns))
        return entry

    mt00 = (first["00"].path / "rgb.npy").stat().st_mtime_ns
    monkeypatch.setattr(cache_mod, "build_sequence_cache", spy)
    again = build_caches(root, ["00", "01"], tmp_path, progress=False)
    assert sorted(again) == ["00", "01"]
    assert dict(built)["00"] == mt00  # reused untouched
    assert (again["01"].path / "manifest.json").is_file()


def test_sequence_without_velodyne(root, tmp_path):
    with pytest.warns(MissingLidarWarning, match="sequence 03"):
        assert _quiet_build(root, "03", tmp_path) is None
    with pytest.raises(MissingModality, match="03"):
        _quiet_build(root, "03", tmp_path, missing_modality="error")
    entry = _quiet_build(root, "03", tmp_path, PrepConfig(depth=False))
    assert entry is not None and not entry.has_depth and entry.depth is None
    assert "depth" not in json.loads((entry.path / "manifest.json").read_text())["arrays"]
    with pytest.warns(MissingLidarWarning, match="03"):
        got = build_caches(root, ["00", "03"], tmp_path, progress=False)
    assert sorted(got) == ["00"]


def test_parallel_build_matches_serial(root, tmp_path):
    serial = build_caches(root, ["00", "01"], tmp_path / "a", progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning for these two sequences
        parallel = build_caches(root, ["00", "01"], tmp_path / "b", num_workers=2, progress=False)
    assert list(parallel) == ["00", "01"]
    for s in serial:
        assert serial[s].manifest["key"] == parallel[s].manifest["key"]
        np.testing.assert_array_equal(serial[s].flow, parallel[s].flow)
        np.testing.assert_array_equal(serial[s].depth, parallel[s].depth)
