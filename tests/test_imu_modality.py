"""The imu modality (modalities/imu.py): 11 accelerometer and gyroscope samples a frame pair,
read from a sequence's oxts/ folder, cached, normalised with the training split's per-channel
statistics, biased at random in training only, skipped (or an error) where a sequence has no
oxts/, and trained by every fusion stage with rgb, flow and depth and alone.

Test data: the IMU files are written here from each sequence's poses (a numeric derivative of
the positions and the frame-to-frame rotations, sampled at 100 Hz; for tests only), into a KITTI
fixture or a copy of the tiny synthetic world (sequence 03 keeps no oxts/, as in KITTI).
"""

from __future__ import annotations

import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import fit_two_batches, tiny_data_overrides

IMU_RATE_HZ = 100.0
GRAVITY = 9.81
# KITTI cam0 (x right, y down, z forward) -> IMU (x forward, y left, z up).
R_IMU_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def write_imu_from_poses(seq_dir: Path, times: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Write ``seq_dir/oxts/`` with 100 Hz samples derived from ``poses (N, 4, 4)`` T_w_cam0;
    returns the sample times."""
    from scipy.spatial.transform import Rotation

    from egofusion.data.kitti_imu import OXTS_FIELDS, write_imu

    t = np.arange(times[0], times[-1] + 1e-9, 1.0 / IMU_RATE_HZ)
    pos = np.stack([np.interp(t, times, poses[:, i, 3]) for i in range(3)], axis=1)
    acc_w = np.gradient(np.gradient(pos, t, axis=0), t, axis=0)  # (M, 3) world (cam0 axes)
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)  # pair of t
    R = poses[:, :3, :3]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])  # R_k^T R_k+1
    omega_cam = Rotation.from_matrix(rel).as_rotvec() / np.diff(times)[:, None]  # (N-1, 3)
    g_w = np.array([0.0, GRAVITY, 0.0])  # gravity points down: +y of the cam0 world
    f_cam = np.einsum("mji,mj->mi", R[k], acc_w - g_w)  # specific force in cam0 axes
    fields = np.zeros((len(t), len(OXTS_FIELDS)))
    fields[:, 11:14] = f_cam @ R_IMU_CAM.T  # ax, ay, az
    fields[:, 17:20] = omega_cam[k] @ R_IMU_CAM.T  # wx, wy, wz
    write_imu(seq_dir, t, fields, np.eye(4))
    return t


def _kitti_with_imu(root: Path, seq_id: str = "00", n_frames: int = 6, imu: bool = True):
    from egofusion.data.kitti import open_sequence
    from egofusion.testing.kitti_fixture import write_kitti_sequence

    write_kitti_sequence(
        root, seq_id, n_frames=n_frames, size=(155, 47), scale=0.125, motion=(1.0, 0.05)
    )
    seq = open_sequence(root, seq_id)
    if imu:
        write_imu_from_poses(seq.path, seq.times, seq.poses)
    return seq


def _prep():
    """The preprocessing of an imu-only cache (rgb is always cached)."""
    from egofusion.data.frames import PrepConfig

    return PrepConfig(flow=False, depth=False, extra=("imu",))


# --------------------------------------------------------------------------------------------
# The declaration, the cache, the statistics
# --------------------------------------------------------------------------------------------
def test_imu_is_the_fourth_built_in_and_a_sequence_of_11_by_6():
    from egofusion.constants import MODALITIES
    from egofusion.modalities import get_modality, unregister_modality

    assert tuple(MODALITIES)[:4] == ("rgb", "flow", "depth", "imu")
    m = get_modality("imu")
    assert (m.kind, m.rows, m.length, m.channels, m.dtype) == ("sequence", "pair", 11, 6, "float32")
    assert m.row_shape((47, 155)) == (11, 6) and m.batch_shape() == "(B, 11, 6)"
    assert (m.encoder_family, m.encoder, m.group) == ("cnn1d", "cnn1d", None)
    assert set(m.augmentation_params) == {"accel_bias", "gyro_bias"}
    with pytest.raises(ValueError, match="built in"):
        unregister_modality("imu")


def test_the_cache_holds_the_pair_windows_and_is_reused(tmp_path):
    from egofusion.data.cache import build_sequence_cache, cache_key
    from egofusion.data.frames import PrepConfig
    from egofusion.data.kitti_imu import pair_windows, read_imu

    seq = _kitti_with_imu(tmp_path / "kitti")
    entry = build_sequence_cache(tmp_path / "kitti", "00", tmp_path / "cache", _prep(),
                                 progress=False)  # fmt: skip
    imu = np.asarray(entry.array("imu"))
    assert imu.shape == (5, 11, 6) and imu.dtype == np.float32
    want, valid = pair_windows(read_imu(seq.path), seq.times)
    assert valid.all()
    np.testing.assert_array_equal(imu, want)
    # The rows are the physics the files hold: gravity on +z of a level IMU, the yaw rate the
    # poses turn at (0.05 rad a frame) on the gyroscope's z, the other rates near zero.
    dt = float(np.diff(seq.times).mean())
    assert np.allclose(imu[..., 2], GRAVITY, atol=0.5)
    assert np.allclose(np.abs(imu[..., 5]), 0.05 / dt, rtol=0.05)
    assert np.allclose(imu[..., 3:5], 0.0, atol=1e-6)
    stats = np.load(entry.path / "imu_stats.npy")
    assert stats.shape == (5, 6, 5) and (stats[:, :, 0] == 11).all()
    np.testing.assert_allclose(stats[:, :, 1], imu.astype(np.float64).sum(axis=1), rtol=1e-9)

    again = build_sequence_cache(tmp_path / "kitti", "00", tmp_path / "cache", _prep(),
                                 progress=False)  # fmt: skip
    assert again.path == entry.path  # reused
    # The IMU files and the declaration's key enter the cache key, only when imu is requested.
    plain = PrepConfig(flow=False, depth=False)
    assert cache_key(seq, plain) != cache_key(seq, _prep())
    before = cache_key(seq, _prep())
    data = seq.path / "oxts" / "data.txt"
    data.write_text(data.read_text())  # same bytes, new mtime
    import os

    st = data.stat()
    os.utime(data, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert cache_key(seq, _prep()) != before
    assert cache_key(seq, plain) == cache_key(seq, plain)


def test_statistics_come_from_the_training_split_only_and_travel_in_the_checkpoint(tmp_path):
    import json

    from egofusion.data.cache import build_sequence_cache
    from egofusion.data.datasets import FrameDataset, NormStats, compute_norm_stats

    _kitti_with_imu(tmp_path / "kitti", n_frames=8)
    entry = build_sequence_cache(tmp_path / "kitti", "00", tmp_path / "cache", _prep(),
                                 progress=False)  # fmt: skip
    imu = np.asarray(entry.array("imu"), dtype=np.float64)  # (7, 11, 6)
    train = [("00", t) for t in (0, 1, 2, 3)]
    stats = compute_norm_stats({"00": entry}, train)
    st = stats.extra["imu"]
    x = imu[:4].reshape(-1, 6)
    np.testing.assert_allclose(st["mean"], x.mean(0), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(st["std"], np.maximum(x.std(0), 1e-3), rtol=1e-6, atol=1e-9)
    assert st["channels"] == ["ax", "ay", "az", "wx", "wy", "wz"]
    everything = compute_norm_stats({"00": entry}, [("00", t) for t in range(7)]).extra["imu"]
    assert not np.allclose(everything["mean"], st["mean"])  # the held-out pairs do not enter
    assert NormStats.from_dict(json.loads(json.dumps(stats.as_dict()))) == stats

    ds = FrameDataset({"00": entry}, [("00", 5)], modalities=["imu"], norm_stats=stats)
    got = ds[0]["imu"]
    assert got.shape == (11, 6) and got.dtype == torch.float32
    want = (imu[5] - np.array(st["mean"])) / np.array(st["std"])
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="norm_stats is required for imu"):
        FrameDataset({"00": entry}, [("00", 5)], modalities=["imu"])


def test_the_bias_augmentation_runs_in_training_only_and_spends_no_randomness_elsewhere(tmp_path):
    from egofusion.data.cache import build_sequence_cache
    from egofusion.data.datasets import FrameDataset, compute_norm_stats
    from egofusion.modalities.imu import DEFAULT_BIAS
    from egofusion.modalities.rgb import DEFAULT_JITTER, color_jitter

    _kitti_with_imu(tmp_path / "kitti")
    entry = build_sequence_cache(tmp_path / "kitti", "00", tmp_path / "cache", _prep(),
                                 progress=False)  # fmt: skip
    idx = [("00", t) for t in range(5)]
    stats = compute_norm_stats({"00": entry}, idx)
    plain = FrameDataset({"00": entry}, idx, modalities=["imu"], norm_stats=stats)
    aug = FrameDataset({"00": entry}, idx, modalities=["imu"], norm_stats=stats, augment=True)
    std = np.array(stats.extra["imu"]["std"])
    half = np.array([DEFAULT_BIAS["accel_bias"]] * 3 + [DEFAULT_BIAS["gyro_bias"]] * 3)
    torch.manual_seed(0)
    biases = []
    for i in range(5):
        np.testing.assert_array_equal(plain[i]["imu"].numpy(), plain[i]["imu"].numpy())
        diff = (aug[i]["imu"] - plain[i]["imu"]).numpy() * std  # back to m/s^2 and rad/s
        bias = diff[0]
        np.testing.assert_allclose(diff, np.broadcast_to(bias, diff.shape), atol=1e-5)
        assert (np.abs(bias) <= half + 1e-6).all() and (np.abs(bias) > 0).all()
        biases.append(bias)
    assert not np.allclose(biases[0], biases[1])  # one draw per sample
    # An rgb-only dataset spends exactly rgb's ColorJitter draw: the imu bias draws lazily.
    rgb = FrameDataset({"00": entry}, idx, modalities=["rgb"], augment=True)
    torch.manual_seed(1)
    rgb[0]
    after_dataset = torch.rand(3)
    torch.manual_seed(1)
    color_jitter(DEFAULT_JITTER)
    np.testing.assert_array_equal(after_dataset.numpy(), torch.rand(3).numpy())


def test_a_sequence_without_oxts_is_skipped_or_an_error_naming_the_folder_and_command(tmp_path):
    from egofusion.data.cache import MissingModality, build_sequence_cache
    from egofusion.data.kitti import MissingLidarWarning

    _kitti_with_imu(tmp_path / "kitti", "03", imu=False)
    with pytest.warns(MissingLidarWarning, match=r"oxts/.*egofusion-kitti-imu.*skipping"):
        got = build_sequence_cache(tmp_path / "kitti", "03", tmp_path / "cache", _prep(),
                                   progress=False)  # fmt: skip
    assert got is None
    with pytest.raises(MissingModality, match=r"03 has no oxts/.*egofusion-kitti-imu.*'imu'"):
        build_sequence_cache(tmp_path / "kitti", "03", tmp_path / "cache", _prep(),
                             missing_modality="error", progress=False)  # fmt: skip


# --------------------------------------------------------------------------------------------
# The encoders and the fusion stages, on batches
# --------------------------------------------------------------------------------------------
def _batch(b: int = 2) -> dict[str, torch.Tensor]:
    return {
        "rgb": torch.randn(b, 3, 16, 24),
        "flow": torch.randn(b, 2, 16, 24),
        "depth": torch.randn(b, 1, 16, 24),
        "imu": torch.randn(b, 11, 6),
    }


def test_the_sequence_encoders_take_b_11_6():
    from egofusion.models.encoders import SequenceLSTMEncoder, build_encoder

    x = torch.randn(3, 11, 6)
    cnn = build_encoder("cnn1d", in_channels=6)
    assert [m.out_channels for m in cnn.blocks if isinstance(m, torch.nn.Conv1d)] == [64, 128, 256]
    assert cnn(x).shape == (3, 256)
    lstm = build_encoder("bilstm", in_channels=6)
    assert isinstance(lstm, SequenceLSTMEncoder) and lstm.family == "lstm"
    assert (lstm.lstm.num_layers, lstm.lstm.hidden_size, lstm.lstm.bidirectional) == (2, 128, True)
    assert lstm(x).shape == (3, 256)
    # The backward direction reads the whole window: the first sample changes the features.
    y = x.clone()
    y[:, 0] += 1.0
    assert not torch.allclose(lstm(x), lstm(y))
    with pytest.raises(ValueError, match=r"expects \(B, T, 6\)"):
        lstm(torch.randn(3, 6, 11, 1))


@pytest.mark.parametrize("stage", ["early", "intermediate", "late"])
def test_every_stage_takes_the_imu_with_images_and_alone(stage):
    import functools

    from egofusion.models.encoders import build_encoder
    from egofusion.models.fusion import EarlyFusion, IntermediateFusion, LateFusion
    from egofusion.models.heads import SharedHead

    cls = {"early": EarlyFusion, "intermediate": IntermediateFusion, "late": LateFusion}[stage]
    tiny = functools.partial(build_encoder, name="test_tiny")
    head = functools.partial(SharedHead, hidden=(8,))
    batch = _batch()
    for mods in (["rgb", "flow", "depth", "imu"], ["imu"]):
        for seq_enc, family, width in ((None, "cnn1d", 256), ("bilstm_tiny", "lstm", 16)):
            torch.manual_seed(0)
            model = cls(mods, encoder=tiny, head=head, sequence_encoder=seq_enc).eval()
            out = model(batch)
            assert out.pose.shape == (2, 3) and torch.isfinite(out.pose).all()
            enc = model.sequence_encoders["imu"] if stage == "early" else model.encoders["imu"]
            assert enc.family == family and enc.out_features == width
            assert model.branch_modalities["imu"] == ("imu",)
            if stage != "late":
                feats = model.features(batch)
                images = 16 * (len(model.branches) - 1)  # test_tiny per image branch
                assert feats.shape == (2, images + width) == (2, model.in_features)
                assert torch.allclose(model.head(feats), out.pose)
                # The imu part of the features is the imu encoder's output.
                assert torch.allclose(feats[:, -width:], enc(batch["imu"]))
            else:
                assert set(out.branch_poses) == set(model.branches)
                assert out.branch_weights.shape == (2, len(model.branches), 3)
            if stage == "early" and len(mods) > 1:
                assert model.inputs == ("rgb", "flow", "depth")
                assert model.encoder.in_channels == 6
            if len(mods) == 1 and stage == "early":
                assert model.encoder is None
            with pytest.raises(ValueError, match=r"batch\['imu'\] must be \(B, T, 6\)"):
                model({**batch, "imu": torch.randn(2, 11, 5)})


def test_late_fusion_aux_loss_covers_the_imu_branch():
    import functools

    from egofusion.models.encoders import build_encoder
    from egofusion.models.fusion import LateFusion
    from egofusion.models.heads import SharedHead
    from egofusion.models.loss import PoseLoss, late_fusion_loss

    model = LateFusion(
        ["rgb", "flow", "depth", "imu"],
        encoder=functools.partial(build_encoder, name="test_tiny"),
        head=functools.partial(SharedHead, hidden=(8,)),
        sequence_encoder="cnn1d_tiny",
    )
    parts = late_fusion_loss(model(_batch()), torch.zeros(2, 3), PoseLoss(), aux_weight=0.5)
    assert {"aux_rgb", "aux_flow_depth", "aux_imu"} <= set(parts)
    parts["loss"].backward()
    assert model.encoders["imu"].blocks[0].weight.grad.abs().sum() > 0
    assert model.confidences["imu"].weight.grad is not None


def test_the_sequence_encoder_is_chosen_from_the_config(compose, tmp_path):
    from egofusion.pipeline import build_network

    for fusion in ("early", "intermediate", "late"):
        cfg = compose(
            [f"fusion={fusion}", "data.modalities=[rgb,imu]", "encoder=test_tiny",
             "+fusion.sequence_encoder=bilstm"],
            output_dir=tmp_path,
        )  # fmt: skip
        net = build_network(cfg)
        enc = net.sequence_encoders["imu"] if fusion == "early" else net.encoders["imu"]
        assert enc.family == "lstm" and enc.out_features == 256, fusion
        default = build_network(
            compose([f"fusion={fusion}", "data.modalities=[imu]"], output_dir=tmp_path)
        )
        enc = default.sequence_encoders["imu"] if fusion == "early" else default.encoders["imu"]
        assert enc.family == "cnn1d", fusion


# --------------------------------------------------------------------------------------------
# Training: every stage, with rgb, flow, depth and imu, and with imu alone (tiny world)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def imu_cache_dir(tiny_world, tmp_path_factory) -> Path:
    """A cache folder whose tiny world is a copy of the session's with oxts/ in every sequence
    but 03 (written from the poses here unless the world already has them)."""
    from egofusion.data.kitti import open_sequence
    from egofusion.data.kitti_imu import has_imu, imu_dir

    cache = tmp_path_factory.mktemp("imu_cache")
    world = cache / "synthetic" / "tiny-seed0"
    shutil.copytree(tiny_world, world, symlinks=False)
    for seq_dir in sorted((world / "sequences").iterdir()):
        if seq_dir.name == "03":
            shutil.rmtree(imu_dir(seq_dir), ignore_errors=True)  # KITTI 03 has no raw drive
        elif not has_imu(seq_dir):
            seq = open_sequence(world, seq_dir.name)
            write_imu_from_poses(seq_dir, seq.times, seq.poses)
    return cache


@pytest.fixture(scope="module")
def imu_datamodules(imu_cache_dir, tmp_path_factory, compose_module):
    from egofusion.pipeline import build_datamodule

    built: dict[tuple[str, ...], object] = {}
    out = tmp_path_factory.mktemp("imu_dm")

    def get(modalities: tuple[str, ...]):
        if modalities not in built:
            cfg = compose_module(
                [*_tiny_data(imu_cache_dir), f"data.modalities=[{','.join(modalities)}]"],
                output_dir=out,
            )
            dm = build_datamodule(cfg)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # sequences absent from tiny
                dm.prepare_data()
                dm.setup("fit")
            built[modalities] = dm
        return built[modalities]

    return get


@pytest.fixture(scope="module")
def compose_module():
    from conftest import compose_config

    return compose_config


def _tiny_data(cache_dir: Path) -> list[str]:
    return [*tiny_data_overrides(cache_dir), "+fusion.sequence_encoder=cnn1d_tiny"]


ALL_FOUR = ("rgb", "flow", "depth", "imu")
CELLS = [
    pytest.param(fusion, mods, id=f"{fusion}-{'+'.join(mods)}")
    for fusion in ("early", "intermediate", "late")
    for mods in (ALL_FOUR, ("imu",))
]


@pytest.mark.e2e
@pytest.mark.parametrize("fusion, modalities", CELLS)
def test_every_stage_trains_with_the_imu(fusion, modalities, imu_datamodules, imu_cache_dir,
                                         compose_module, tmp_path):  # fmt: skip
    from egofusion.pipeline import build_module

    torch.set_num_threads(1)
    dm = imu_datamodules(modalities)
    assert "03" not in dm.train_sequences  # no oxts/: skipped
    assert set(dm.stats.extra) == {"imu"} and len(dm.stats.extra["imu"]["mean"]) == 6
    assert dm.train_dataset.augment and not dm.val_dataset.augment  # the bias: training only
    batch = next(iter(dm.val_dataloader()))
    assert batch["imu"].shape[1:] == (11, 6) and batch["imu"].dtype == torch.float32
    cfg = compose_module(
        [*_tiny_data(imu_cache_dir), f"fusion={fusion}",
         f"data.modalities=[{','.join(modalities)}]", "aux_loss_weight=0.5"],
        output_dir=tmp_path,
    )  # fmt: skip
    module = build_module(cfg)
    before = {n: p.detach().clone() for n, p in module.named_parameters()}
    trainer = fit_two_batches(module, dm)
    assert trainer.global_step == 2
    for key in ("train/loss_epoch", "val/loss"):
        assert math.isfinite(float(trainer.callback_metrics[key])), key
    after = dict(module.named_parameters())
    unchanged = [n for n, p in before.items() if torch.equal(p, after[n].detach())]
    if fusion == "late" and len(modalities) == 1:  # one branch: its softmax weight is 1
        unchanged = [n for n in unchanged if not n.startswith("model.confidences.")]
    assert not unchanged, unchanged[:8]
    imu_params = [n for n in after if "imu" in n]
    assert imu_params, sorted(after)[:10]


# --------------------------------------------------------------------------------------------
# egofusion-export: an imu model, and any model of windows, is refused before any work
# --------------------------------------------------------------------------------------------
def test_export_refusal_names_the_imu_modality_and_windows():
    from egofusion.export.meta import NotExportable, check_exportable, export_refusal

    ok = {"data": {"modalities": ["rgb", "flow", "depth"], "window": 1},
          "fusion": {"_target_": "egofusion.models.fusion.IntermediateFusion"}}  # fmt: skip
    assert export_refusal(ok) is None
    imu = {**ok, "data": {**ok["data"], "modalities": ["rgb", "flow", "depth", "imu"]}}
    why = export_refusal(imu)
    assert "the imu modality is not exportable yet" in why
    assert "data.modalities=[rgb,flow,depth]" in why
    deepvo = {"data": {"modalities": ["rgb"], "window": 5},
              "fusion": {"_target_": "egofusion.models.deepvo.DeepVO", "window": 5}}  # fmt: skip
    assert "DeepVO reads windows of window=5" in export_refusal(deepvo)
    temporal = {**ok, "fusion": {"_target_": "my.Temporal", "window": 3}}
    assert "window=3" in export_refusal(temporal)
    # temporal=gru (conf/temporal/): the frame stage wrapped by a fusion.temporal node.
    gru = {"data": {"modalities": ["rgb", "flow", "depth"]},
           "fusion": {"_target_": "egofusion.models.fusion.IntermediateFusion",
                      "temporal": {"_target_": "egofusion.models.temporal.TemporalFusion",
                                   "window": 4}}}  # fmt: skip
    assert "TemporalFusion reads windows of window=4" in export_refusal(gru)
    with pytest.raises(NotExportable, match="run.ckpt: the imu modality"):
        check_exportable(imu, where="run.ckpt")


@pytest.mark.e2e
def test_egofusion_export_refuses_an_imu_checkpoint_before_building_it(
    imu_datamodules, imu_cache_dir, compose_module, tmp_path, monkeypatch
):
    import egofusion.export.cli as cli
    from egofusion.pipeline import build_module

    torch.set_num_threads(1)
    dm = imu_datamodules(ALL_FOUR)
    cfg = compose_module(
        [*_tiny_data(imu_cache_dir), "fusion=intermediate", "data.modalities=[rgb,flow,depth,imu]"],
        output_dir=tmp_path,
    )
    trainer = fit_two_batches(build_module(cfg), dm)
    ckpt = tmp_path / "imu.ckpt"
    trainer.save_checkpoint(ckpt)

    def no_work(*args, **kwargs):
        raise AssertionError("the export built the network or the data of a refused model")

    monkeypatch.setattr(cli, "build_network", no_work)
    monkeypatch.setattr(cli, "load_datamodule", no_work)
    for command in ([], ["accuracy"]):
        with pytest.raises(SystemExit, match=r"imu\.ckpt: the imu modality is not exportable"):
            cli.main([*command, f"ckpt_path={ckpt}", "format=onnx"])
    assert not list(tmp_path.glob("imu*.onnx")) and not list(tmp_path.glob("*.json"))

    # The same checkpoint made to read windows of 3 pairs (a temporal model) without the imu.
    raw = torch.load(ckpt, map_location="cpu", weights_only=False)
    config = raw["egofusion"]["config"]  # training/checkpoint.py: checkpoint_config
    config["data"]["modalities"] = ["rgb", "flow", "depth"]
    config["data"]["window"] = 3
    raw["egofusion"]["inputs"]["modalities"] = ["rgb", "flow", "depth"]
    windowed = tmp_path / "windowed.ckpt"
    torch.save(raw, windowed)
    with pytest.raises(SystemExit, match=r"windowed\.ckpt: .*window=3 frame pairs"):
        cli.main([f"ckpt_path={windowed}"])


@pytest.mark.slow
@pytest.mark.e2e
def test_train_and_eval_apps_run_with_the_imu(imu_cache_dir, tmp_path, tiny_overrides, run_train):
    """train.py and eval.py on [rgb, flow, depth, imu]: the checkpoint carries the imu's
    statistics, and eval.py rebuilds the network and inputs from it to the same metrics."""
    import json

    run_dir = tmp_path / "run"
    run_train(
        [
            *tiny_overrides(imu_cache_dir, run_dir),
            "data.modalities=[rgb,flow,depth,imu]",
            "encoder=test_tiny",
            "+fusion.sequence_encoder=bilstm_tiny",
            "evaluation.baselines=[mean_motion]",
        ],
        cwd=tmp_path,
    )
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert {"09", "10"} <= set(metrics["fusion"])
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    inputs = ckpt["egofusion"]["inputs"]
    assert inputs["modalities"] == ["rgb", "flow", "depth", "imu"]
    assert len(inputs["norm_stats"]["extra"]["imu"]["std"]) == 6
    assert any(k.startswith("model.encoders.imu.lstm") for k in ckpt["state_dict"])
    eval_dir = tmp_path / "eval"
    run_train(
        [
            f"ckpt_path={run_dir / 'checkpoints' / 'best.ckpt'}",
            "data.preset=tiny",
            "data.num_workers=0",
            f"data.cache_dir={imu_cache_dir}",
            f"hydra.run.dir={eval_dir}",
            "evaluation.baselines=[mean_motion]",
        ],
        cwd=tmp_path,
        script="eval.py",
    )
    again = json.loads((eval_dir / "metrics.json").read_text())
    assert again["fusion"]["09"]["rpe_trans"] == pytest.approx(metrics["fusion"]["09"]["rpe_trans"])
