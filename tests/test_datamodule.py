"""Datasets and the data module: split, normalisation, sample dicts, windows, loaders."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from egofusion.data.cache import PrepConfig, build_caches, load_cache
from egofusion.data.datamodule import (
    INPUT_ARGUMENTS,
    EgoMotionDataModule,
    split_blocks,
    split_frames,
)
from egofusion.data.datasets import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    FrameDataset,
    SequenceWindowDataset,
    compute_norm_stats,
)
from egofusion.data.kitti import MissingLidarWarning
from egofusion.testing.kitti_fixture import write_kitti_sequence

SIZE = (155, 47)
SCALE = 0.125
H, W = 27, 144  # Eigen crop of 155x47 at scale 0.125


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    for i, (s, n) in enumerate([("00", 12), ("01", 9), ("09", 7), ("10", 6)]):
        write_kitti_sequence(
            root, s, n_frames=n, size=SIZE, scale=SCALE, seed=i, motion=(1.0 + i, 0.02)
        )
    write_kitti_sequence(root, "03", n_frames=5, size=SIZE, scale=SCALE, with_velodyne=False)
    return root


@pytest.fixture(scope="module")
def entries(root, tmp_path_factory):
    return build_caches(root, ["00", "01"], tmp_path_factory.mktemp("cache"), progress=False)


def _dm(root, cache_dir, **kw):
    args = dict(
        source="kitti",
        root=str(root),
        cache_dir=str(cache_dir),
        batch_size=4,
        num_workers=0,
        progress=False,
        train_sequences=["00", "01"],
    )
    args.update(kw)
    return EgoMotionDataModule(**args)


def _seen(loader):
    return [(s, int(f)) for b in loader for s, f in zip(b["sequence"], b["frame"], strict=True)]


# --------------------------------------------------------------------------- split


def test_split_frames_fractions_and_determinism():
    tr, va = split_frames(200, 0.15, seed=3)
    assert len(va) == 30 and len(tr) == 170
    assert set(tr).isdisjoint(va) and set(tr) | set(va) == set(range(200))
    assert np.all(np.diff(tr) > 0) and np.all(np.diff(va) > 0)
    tr2, va2 = split_frames(200, 0.15, seed=3)
    np.testing.assert_array_equal(va, va2)
    assert not np.array_equal(va, split_frames(200, 0.15, seed=4)[1])
    assert len(split_frames(9, 0.15, 0)[1]) == 1  # small sequences still get a val sample
    assert len(split_frames(5, 0.0, 0)[1]) == 0
    # Chunked: validation comes in whole contiguous blocks.
    tr, va = split_frames(100, 0.2, seed=0, chunk=5)
    assert len(va) == 20 and all(len({t // 5 for t in va if t // 5 == b}) <= 1 for b in range(20))
    assert {t // 5 for t in va}.isdisjoint({t // 5 for t in tr})


def test_split_blocks_contiguous_guarded_and_seeded():
    n = 119  # pairs of a 120-frame sequence (default preset)
    tr, va = split_blocks(n, 0.15, seed=3)
    assert len(va) == 18 and set(tr).isdisjoint(va)
    assert np.all(np.diff(tr) > 0) and np.all(np.diff(va) > 0)
    runs = np.split(va, np.flatnonzero(np.diff(va) > 1) + 1)
    assert 1 < len(runs) <= 3  # a few contiguous blocks ...
    assert max(va) - min(va) > n // 2  # ... spread over the sequence
    # No training pair reads a validation frame: pair t reads frames t and t+1.
    val_frames = {f for t in va for f in (t, t + 1)}
    assert not val_frames & {f for t in tr for f in (t, t + 1)}
    # Only the guard pairs next to a block are dropped.
    assert n - len(tr) - len(va) <= 2 * len(runs)
    np.testing.assert_array_equal(va, split_blocks(n, 0.15, seed=3)[1])
    assert not np.array_equal(va, split_blocks(n, 0.15, seed=4)[1])
    # Windows: every block holds at least one whole window.
    tr5, va5 = split_blocks(n, 0.15, seed=0, window=5)
    runs5 = np.split(va5, np.flatnonzero(np.diff(va5) > 1) + 1)
    assert all(len(r) >= 5 for r in runs5)
    assert len(split_blocks(8, 0.15, 0)[1]) == 1  # short sequences still get validation
    assert len(split_blocks(8, 0.15, 0, window=5)[1]) == 5
    tr0, va0 = split_blocks(9, 0.0, 0)
    assert len(va0) == 0 and list(tr0) == list(range(9))
    with pytest.raises(ValueError, match="data.val_fraction"):
        split_blocks(9, 1.5, 0)


@pytest.mark.parametrize("window", [1, 2, 3, 5])
def test_split_blocks_never_leaks_and_always_holds_a_window(window):
    for n_pairs in (9, 11, 23, 119):
        for seed in range(100):
            tr, va = split_blocks(n_pairs, 0.15, seed, window=window)
            runs = np.split(va, np.flatnonzero(np.diff(va) != 1) + 1)
            assert all(len(r) >= window for r in runs), (n_pairs, seed, va)
            assert not {f for t in va for f in (t, t + 1)} & {f for t in tr for f in (t, t + 1)}


# --------------------------------------------------------------------------- normalisation


def test_norm_stats_use_train_indices_only(entries, tmp_path):
    # Work on a writable copy so the shared caches stay intact.
    src = entries["00"].path
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    ents = {"00": load_cache(dst)}
    tr, va = split_frames(ents["00"].n_pairs, 0.3, seed=0)
    train = [("00", int(t)) for t in tr]
    before = compute_norm_stats(ents, train)

    # Exact against the arrays of the train frames.
    f = np.asarray(ents["00"].flow, dtype=np.float64)[tr]  # (k, 2, h, w)
    lo, hi = f.min(axis=(0, 2, 3)), f.max(axis=(0, 2, 3))
    np.testing.assert_allclose(before.flow_min, lo)
    mm = (f - lo[None, :, None, None]) / (hi - lo)[None, :, None, None]
    np.testing.assert_allclose(before.flow_mean_mm, mm.mean(axis=(0, 2, 3)), rtol=1e-6)
    np.testing.assert_allclose(before.flow_std_mm, mm.std(axis=(0, 2, 3)), rtol=1e-5)
    d = np.asarray(ents["00"].depth, dtype=np.float64)[tr]
    v = d[d > 0]
    np.testing.assert_allclose(before.depth_min, v.min())
    np.testing.assert_allclose(
        before.depth_mean_mm, ((v - v.min()) / (v.max() - v.min())).mean(), rtol=1e-6
    )

    def corrupt(t):  # change frame t's data the way a rebuild would (arrays and their stats)
        for name in ("flow", "flow_stats", "depth", "depth_stats"):
            arr = np.load(dst / f"{name}.npy", mmap_mode="r+")
            arr[t] = arr[t] * 7 + 100
            arr.flush()
        return {"00": load_cache(dst)}

    after = compute_norm_stats(corrupt(int(va[0])), train)
    assert after == before
    changed = compute_norm_stats(corrupt(int(tr[0])), train)
    assert changed != before


def test_normalised_flow_is_standardised_on_train(entries):
    idx = [("00", t) for t in range(entries["00"].n_pairs)]
    stats = compute_norm_stats(entries, idx)
    ds = FrameDataset(entries, idx, modalities=["flow", "depth"], norm_stats=stats)
    flow = torch.stack([ds[i]["flow"] for i in range(len(ds))])  # (k, 2, h, w)
    np.testing.assert_allclose(flow.mean(dim=(0, 2, 3)), 0.0, atol=1e-3)
    np.testing.assert_allclose(flow.std(dim=(0, 2, 3), correction=0), 1.0, atol=1e-3)
    depth = torch.stack([ds[i]["depth"] for i in range(len(ds))])
    raw = torch.from_numpy(np.asarray(entries["00"].depth[: len(ds)], dtype=np.float32))
    valid = depth[raw > 0]
    np.testing.assert_allclose(valid.mean(), 0.0, atol=1e-2)
    np.testing.assert_allclose(valid.std(correction=0), 1.0, atol=1e-2)
    # No-return pixels sit at one value below every valid return.
    inv = depth[raw == 0]
    assert torch.allclose(inv, torch.tensor(stats.depth_invalid_value)) and inv.max() < valid.min()
    zero = FrameDataset(entries, idx, ["depth"], stats, depth_invalid="zero")[0]["depth"]
    assert (zero[raw[0] == 0] == 0).all()


# --------------------------------------------------------------------------- samples


@pytest.mark.parametrize(
    "modalities", [["rgb"], ["flow"], ["depth"], ["flow", "depth"], ["rgb", "flow", "depth"]]
)
@pytest.mark.parametrize("pair_rgb", [False, True])
def test_sample_dict_keys_shapes_dtypes(entries, modalities, pair_rgb):
    idx = [("00", 0), ("01", 7)]
    stats = compute_norm_stats(entries, idx)
    ds = FrameDataset(entries, idx, modalities, stats, pair_rgb=pair_rgb)
    s = ds[1]
    channels = {"rgb": 3, "flow": 2, "depth": 1}
    expected = set(modalities) | {"target", "sequence", "frame"}
    if pair_rgb and "rgb" in modalities:
        expected.add("rgb_next")
    assert set(s) == expected
    for m in set(modalities) | ({"rgb_next"} & set(s)):
        c = channels["rgb" if m == "rgb_next" else m]
        assert s[m].shape == (c, H, W) and s[m].dtype == torch.float32, m
    assert s["target"].shape == (3,) and s["target"].dtype == torch.float32
    np.testing.assert_allclose(s["target"], entries["01"].targets[7], rtol=1e-6)
    assert s["sequence"] == "01" and s["frame"] == 7


def test_rgb_imagenet_normalisation_and_rgb_next(entries):
    ds = FrameDataset(entries, [("00", 4)], ["rgb"], None, pair_rgb=True)
    s = ds[0]
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    for key, frame in (("rgb", 4), ("rgb_next", 5)):
        raw = torch.from_numpy(np.array(entries["00"].rgb[frame])).float() / 255
        torch.testing.assert_close(s[key], (raw - mean) / std)


def test_missing_modality_is_an_error_not_zeros(root, tmp_path):
    ents = build_caches(root, ["03"], tmp_path, PrepConfig(depth=False), progress=False)
    stats = compute_norm_stats(ents, [("03", 0)])
    with pytest.raises(ValueError, match="depth"):
        FrameDataset(ents, [("03", 0)], ["rgb", "depth"], stats)
    assert "depth" not in FrameDataset(ents, [("03", 0)], ["rgb", "flow"], stats)[0]
    with pytest.raises(ValueError, match="norm_stats"):
        FrameDataset(ents, [("03", 0)], ["flow"], None)


def test_color_jitter_only_when_augmenting(entries):
    idx = [("00", 2)]
    jitter = {"brightness": 0.5, "contrast": 0.5, "saturation": 0.5}
    plain = FrameDataset(entries, idx, ["rgb"], None, color_jitter=jitter, pair_rgb=True)
    aug = FrameDataset(
        entries, idx, ["rgb"], None, augment=True, color_jitter=jitter, pair_rgb=True
    )
    torch.manual_seed(0)
    a, b = aug[0], aug[0]
    p1, p2 = plain[0], plain[0]
    torch.testing.assert_close(p1["rgb"], p2["rgb"])
    assert not torch.allclose(a["rgb"], b["rgb"])
    assert not torch.allclose(a["rgb"], p1["rgb"])
    # One draw per sample: rgb and rgb_next are jittered alike (same brightness change).
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    unnorm = {k: a[k] * std + mean for k in ("rgb", "rgb_next")}
    raw = {k: p1[k] * std + mean for k in ("rgb", "rgb_next")}
    ratio = [float(unnorm[k].mean() / raw[k].mean()) for k in ("rgb", "rgb_next")]
    assert abs(ratio[0] - ratio[1]) < 0.05


# --------------------------------------------------------------------------- windows


def test_window_dataset_shapes_and_consecutive_frames(entries):
    idx = [("00", t) for t in range(entries["00"].n_pairs)] + [("01", t) for t in (0, 1, 2, 4, 5)]
    stats = compute_norm_stats(entries, idx)
    fd = FrameDataset(entries, idx, ["rgb", "flow", "depth"], stats, pair_rgb=True)
    win = SequenceWindowDataset(fd, window=3)
    # 00 has 11 pairs -> 9 windows; 01 has runs 0-2 (1 window) and 4-5 (none).
    assert len(win) == 9 + 1
    s = win[4]
    assert s["rgb"].shape == (3, 3, H, W) and s["rgb_next"].shape == (3, 3, H, W)
    assert s["flow"].shape == (3, 2, H, W) and s["depth"].shape == (3, 1, H, W)
    assert s["target"].shape == (3, 3)
    assert s["sequence"] == "00" and s["frame"] == 4
    np.testing.assert_allclose(s["target"], entries["00"].targets[4:7], rtol=1e-6)
    torch.testing.assert_close(s["rgb_next"][0], s["rgb"][1])  # frame t+1 is the next sample
    last = win[len(win) - 1]
    assert last["sequence"] == "01" and last["frame"] == 0
    covered = SequenceWindowDataset(fd, window=3, stride=3, cover_end=True)
    starts = [covered.windows[i][0] for i in range(len(covered))]
    assert [fd.indices[k] for k in starts][:4] == [("00", 0), ("00", 3), ("00", 6), ("00", 8)]


# --------------------------------------------------------------------------- data module


def test_datamodule_kitti_end_to_end(root, tmp_path):
    dm = _dm(root, tmp_path, train_sequences=["00", "01", "02", "03"], test_sequences=["09", "10"])
    with pytest.warns(UserWarning) as rec:
        dm.prepare_data()
    msgs = [str(w.message) for w in rec]
    assert any("02" in m and "not in" in m for m in msgs)  # absent: one warning
    assert any(issubclass(w.category, MissingLidarWarning) and "03" in str(w.message) for w in rec)
    dm.setup("fit")
    assert dm.train_sequences == ["00", "01"] and dm.test_sequences == ["09", "10"]
    n_train_pairs = 11 + 8
    used = len(dm.splits["train"]) + len(dm.splits["val"])
    # Blocks: one validation block per short sequence, at most 2 guard pairs dropped around it.
    assert n_train_pairs - 2 * 2 <= used < n_train_pairs
    assert dm.shared_raw_frames() == set()
    assert len(dm.val_dataset) >= 2 and not dm.val_dataset.augment and dm.train_dataset.augment
    assert set(dm.splits["train"]).isdisjoint(dm.splits["val"])

    batch = next(iter(dm.train_dataloader()))
    assert batch["rgb"].shape == (4, 3, H, W) and batch["flow"].shape == (4, 2, H, W)
    assert batch["depth"].shape == (4, 1, H, W) and batch["target"].shape == (4, 3)
    assert len(dm.train_dataloader()) == len(dm.splits["train"]) // 4  # drop_last
    vb = next(iter(dm.val_dataloader()))
    assert vb["rgb"].shape[1:] == (3, H, W)

    seen = _seen(dm.test_dataloader())
    assert seen == [("09", t) for t in range(6)] + [("10", t) for t in range(5)]
    assert dm.test_poses("09").shape == (7, 4, 4) and dm.test_poses("10").shape == (6, 4, 4)
    assert [int(f) for b in dm.sequence_dataloader("10") for f in b["frame"]] == list(range(5))

    mean = np.concatenate(
        [
            dm.entries[s].targets[[t for ss, t in dm.splits["train"] if ss == s]]
            for s in ("00", "01")
        ]
    ).mean(0)
    np.testing.assert_allclose(dm.train_target_mean, mean)
    assert dm.image_size == (W, H)
    assert set(dm.norm_stats) >= {"flow_min", "flow_mean_mm", "depth_mean_mm"}
    text = dm.describe()
    assert "train" in text and "test  11" in text

    # Reproducible: same seed -> same split and same first shuffled batch.
    dm2 = _dm(root, tmp_path, train_sequences=["00", "01"])
    dm2.setup()
    assert dm2.splits == {k: v for k, v in dm.splits.items()}
    torch.manual_seed(123)
    b1 = next(iter(dm.train_dataloader()))
    torch.manual_seed(456)
    b2 = next(iter(dm2.train_dataloader()))
    assert list(b1["frame"]) == list(b2["frame"])


def test_datamodule_windows_and_workers(root, tmp_path):
    dm = _dm(
        root,
        tmp_path,
        window=3,
        pair_rgb=True,
        modalities=["rgb"],
        num_workers=2,
        persistent_workers=True,
    )
    dm.setup()
    b = next(iter(dm.train_dataloader()))
    assert b["rgb"].shape == (4, 3, 3, H, W) and b["rgb_next"].shape == (4, 3, 3, H, W)
    assert b["target"].shape == (4, 3, 3) and "flow" not in b
    # Val windows come from contiguous val chunks only.
    val = set(dm.splits["val"])
    for w in dm.val_dataset.windows:
        assert all(dm.val_dataset.frame_dataset.indices[k] in val for k in w)
    frames = _seen(dm.test_dataloader())
    assert frames == [("09", 0), ("09", 3), ("10", 0), ("10", 2)]  # cover_end covers every pair


def test_datamodule_errors(root, tmp_path):
    with pytest.raises(ValueError, match="root"):
        EgoMotionDataModule(source="kitti", root=None)
    with pytest.raises(FileNotFoundError, match="layout"):
        _dm(tmp_path / "nowhere", tmp_path).prepare_data()
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="train_sequences"):
        _dm(root, tmp_path, train_sequences=["05", "06"]).prepare_data()
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="train_sequences"):
        _dm(root, tmp_path, train_sequences=["03"]).prepare_data()  # only one without LiDAR
    with pytest.raises(ValueError, match="modalities"):
        _dm(root, tmp_path, modalities=["rgb", "lidar"])


def test_datamodule_tiny_synthetic_world(tiny_cache_dir):
    dm = EgoMotionDataModule(
        source="synthetic",
        preset="tiny",
        cache_dir=str(tiny_cache_dir),
        batch_size=4,
        num_workers=0,
        progress=False,
    )
    with pytest.warns(UserWarning, match="not in"):
        dm.prepare_data()
    dm.setup()
    assert dm.train_sequences == ["00", "01"] and dm.test_sequences == ["09", "10"]
    b = next(iter(dm.train_dataloader()))
    h, w = b["rgb"].shape[-2:]
    assert b["flow"].shape == (4, 2, h, w) and b["depth"].shape == (4, 1, h, w)
    assert (w, h) == dm.image_size
    next(iter(dm.val_dataloader()))
    frames = [int(f) for b in dm.test_dataloader() for f in b["frame"]]
    n09, n10 = len(dm.test_poses("09")), len(dm.test_poses("10"))
    assert frames == list(range(n09 - 1)) + list(range(n10 - 1))
    assert dm.shared_raw_frames() == set()
    # fusion=deepvo's 5-frame windows do not fit the tiny preset: one line saying what to change.
    deepvo = EgoMotionDataModule(
        source="synthetic",
        preset="tiny",
        cache_dir=str(tiny_cache_dir),
        modalities=["rgb"],
        window=5,
        num_workers=0,
        progress=False,
    )
    with pytest.warns(UserWarning, match="not in"), pytest.raises(ValueError) as err:
        deepvo.setup("fit")
    for key in ("fusion.window", "data.val_fraction", "00 (10 frames)", "01 (10 frames)"):
        assert key in str(err.value)


def test_datamodule_max_frames_per_sequence(root, tmp_path):
    dm = _dm(root, tmp_path, max_frames_per_sequence=5, modalities=["flow"])
    dm.setup()
    assert dm.test_poses("09").shape == (5, 4, 4)
    assert 2 * 4 - 2 * 2 <= len(dm.splits["train"]) + len(dm.splits["val"]) < 2 * 4
    assert dm.frames_used("09") == 5 and dm.frames_used("00") == 5
    assert _seen(dm.test_dataloader()) == [(s, t) for s in ("09", "10") for t in range(4)]
    assert all(e.n_frames == 5 and not e.has_depth for e in dm.entries.values())


def test_sequence_ids_from_the_command_line_are_two_digits():
    from egofusion.data.datamodule import EgoMotionDataModule

    dm = EgoMotionDataModule(train_sequences=[0, "04"], test_sequences=[9, 10, "10b"])
    assert dm.train_sequences_requested == ["00", "04"]
    assert dm.test_sequences_requested == ["09", "10", "10b"]


# --------------------------------------------------------------------------- leakage


@pytest.fixture(scope="module")
def long_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("long")
    for i, s in enumerate(("00", "01", "09")):
        write_kitti_sequence(root, s, n_frames=60, size=(64, 32), seed=10 + i, with_velodyne=False)
    return root


@pytest.mark.parametrize("window", [1, 5])
def test_blocks_share_no_raw_frame_between_train_and_val(long_root, tmp_path, window):
    kw = dict(modalities=["rgb"], test_sequences=["09"], window=window)
    dm = _dm(long_root, tmp_path, **kw)
    dm.setup("fit")
    assert dm.val_split == "blocks" and len(dm.val_dataset) > 0 and len(dm.train_dataset) > 0
    assert dm.shared_raw_frames() == set()
    # Held out: about val_fraction of the pairs of each sequence.
    for s in ("00", "01"):
        n_val = sum(1 for ss, _ in dm.splits["val"] if ss == s)
        assert n_val == max(round(0.15 * 59), window)
    # The dissertation's random protocol does share frames: the check above can fail.
    old = _dm(long_root, tmp_path, val_split="random", **kw)
    old.setup("fit")
    assert len(old.shared_raw_frames()) > 0


def test_rgb_only_reads_the_frame_pair(long_root, tmp_path):
    dm = _dm(long_root, tmp_path, modalities=["rgb"], test_sequences=["09"])
    assert dm.pair_rgb  # implied: RGB alone has no motion signal
    b = next(iter(dm.train_dataloader()))
    assert b["rgb"].shape == b["rgb_next"].shape == (4, 3, 32, 64)
    assert not _dm(long_root, tmp_path, modalities=["rgb", "flow"]).pair_rgb
    assert dm.checkpoint_metadata()["pair_rgb"] is True


def test_window_without_samples_is_a_clear_error(root, tmp_path):
    dm = _dm(root, tmp_path, window=5, max_frames_per_sequence=6, modalities=["rgb"])
    with pytest.raises(ValueError, match="fusion.window") as err:
        dm.setup("fit")
    msg = str(err.value)
    assert "data.val_fraction" in msg and "00 (6 frames)" in msg and "01 (6 frames)" in msg


# --------------------------------------------------------------------------- injection


def test_constructor_takes_preprocessing_and_degradation(root, tmp_path):
    from egofusion.data.degradation import Degradation

    deg = Degradation("noise", 0.05, seed=1)
    dm = _dm(root, tmp_path, test_degradation=deg, raft_weights="w.pth", image_scale=0.5)
    assert dm.prep_config.raft_weights == "w.pth" and dm.prep_config.image_scale == 0.5
    assert dm.prep_config.degradation is None and dm.test_prep_config.degradation == deg
    # What Hydra makes of a dataclass passed to instantiate: a plain mapping.
    same = _dm(root, tmp_path, test_degradation={"kind": "noise", "strength": 0.05, "seed": 1})
    assert same.test_degradation == deg


def test_injected_statistics_skip_training_and_predict_without_poses(root, tmp_path):
    trained = _dm(root, tmp_path / "a", test_sequences=["09", "10"])
    trained.setup()
    meta = trained.checkpoint_metadata()
    assert meta["norm_stats"] == trained.norm_stats and meta["window"] == 1
    assert meta["prep"]["flow_method"] == "dis" and meta["image_size"] == [W, H]
    assert meta["target_size"] == [W, H] and meta["split"]["val_split"] == "blocks"
    assert meta["modalities"] == ["rgb", "flow", "depth"] and len(meta["train_target_mean"]) == 3

    # Another root: 09 as before, 11 without poses, and a training sequence that cannot open.
    other = tmp_path / "other"
    write_kitti_sequence(
        other, "09", n_frames=7, size=SIZE, scale=SCALE, seed=2, motion=(3.0, 0.02)
    )
    write_kitti_sequence(other, "11", n_frames=6, size=SIZE, scale=SCALE, seed=5, with_poses=False)
    (other / "sequences" / "00").mkdir()  # no images, no calibration: opening it fails
    kw = {k: meta[k] for k in INPUT_ARGUMENTS}
    dm = _dm(other, tmp_path / "b", train_sequences=["00"], test_sequences=["09", "11"], **kw)
    dm.prepare_data()
    dm.setup("test")
    assert "00" not in dm.entries and not dm.splits.get("train")
    assert dm.has_ground_truth("09") and not dm.has_ground_truth("11")
    assert dm.test_poses("11") is None and dm.test_poses("09").shape == (7, 4, 4)
    seen = _seen(dm.test_dataloader())
    assert seen == [("09", t) for t in range(6)] + [("11", t) for t in range(5)]
    b11 = next(iter(dm.sequence_dataloader("11")))
    assert torch.isnan(b11["target"]).all() and torch.isfinite(b11["flow"]).all()
    # Same inputs as in training: the statistics came from the checkpoint, not from 00.
    a, b = next(iter(trained.sequence_dataloader("09"))), next(iter(dm.sequence_dataloader("09")))
    for m in ("rgb", "flow", "depth", "target"):
        torch.testing.assert_close(a[m], b[m])
    np.testing.assert_allclose(dm.train_target_mean, trained.train_target_mean)
    assert dm.checkpoint_metadata()["norm_stats"] == meta["norm_stats"]


def test_training_sequence_without_poses_names_the_fix(tmp_path):
    root = tmp_path / "r"
    write_kitti_sequence(root, "11", n_frames=6, size=SIZE, scale=SCALE, with_poses=False)
    write_kitti_sequence(root, "09", n_frames=6, size=SIZE, scale=SCALE)
    dm = _dm(root, tmp_path, train_sequences=["11"], test_sequences=["09"])
    with pytest.raises(ValueError, match="data.test_sequences") as err:
        dm.prepare_data()
    assert "require_poses" not in str(err.value) and "11" in str(err.value)


# --------------------------------------------------------------------------- early validation


def test_bad_options_fail_in_the_constructor(root, tmp_path):
    with pytest.raises(ValueError, match=r"data\.val_fraction=1\.5"):
        _dm(root, tmp_path, val_fraction=1.5)
    with pytest.raises(ValueError, match=r"data\.preset='huge'"):
        EgoMotionDataModule(source="synthetic", preset="huge", cache_dir=str(tmp_path))
    with pytest.raises(ValueError, match=r"data\.root is not set"):
        EgoMotionDataModule(source="kitti", root=None)
    with pytest.raises(FileNotFoundError, match=r"data\.root=.*not found"):
        _dm(tmp_path / "nowhere", tmp_path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"data\.root=.*no sequences/"):
        _dm(tmp_path / "empty", tmp_path)
    (tmp_path / "empty" / "sequences").mkdir()
    with pytest.raises(FileNotFoundError, match="no sequence folder"):
        _dm(tmp_path / "empty", tmp_path)
    with pytest.raises(FileNotFoundError, match="parent") as err:
        _dm(root / "sequences", tmp_path)
    assert str(root) in str(err.value)
    with pytest.raises(ValueError, match="09.*both data.train_sequences and data.test_sequences"):
        _dm(root, tmp_path, train_sequences=["00", "09"], test_sequences=[9, 10])
    with pytest.raises(ValueError, match="data.val_split"):
        _dm(root, tmp_path, val_split="chunks")
