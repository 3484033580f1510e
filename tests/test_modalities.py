"""The modality declarations and what derives from them: the registry, MODALITIES, the channel
and grouping tables, the fusion stages' shape checks and encoders for image and sequence
modalities, the dataset and the cache of a modality computed by a plugin."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
import torch

from egofusion.constants import DEFAULT_MODALITIES, MODALITIES
from egofusion.modalities import (
    Modality,
    available_modalities,
    get_modality,
    load_plugins,
    register_modality,
    unregister_modality,
)
from egofusion.models.encoders import SequenceConvEncoder, build_encoder
from egofusion.models.fusion import (
    GROUPINGS,
    MODALITY_CHANNELS,
    EarlyFusion,
    IntermediateFusion,
    LateFusion,
    gather_modalities,
    group_branches,
)
from egofusion.models.heads import SharedHead

tiny = functools.partial(build_encoder, name="test_tiny")
head = functools.partial(SharedHead, hidden=(8,))


def _seq_modality(name: str = "toy_seq", **kw) -> Modality:
    """A sequence modality (T=5, C=4) computed per pair; nothing here reads it from disk."""
    args = dict(
        name=name,
        channels=4,
        kind="sequence",
        length=5,
        rows="pair",
        compute=lambda frames, t: (np.full((5, 4), t, np.float32), None),
        normalizer=lambda stats, **o: lambda x: x,
        encoder_family="cnn1d",
        encoder="cnn1d_tiny",
    )
    args.update(kw)
    return Modality(**args)


@pytest.fixture
def toy_seq():
    m = register_modality(_seq_modality())
    yield m
    unregister_modality(m.name)


def test_the_first_three_are_rgb_flow_depth_and_the_tables_follow_them():
    assert tuple(MODALITIES)[:3] == DEFAULT_MODALITIES == available_modalities()[:3]
    # imu (modalities/imu.py) is the fourth built-in.
    assert tuple(MODALITIES) == (*DEFAULT_MODALITIES, "imu")
    assert dict(MODALITY_CHANNELS) == {"rgb": 3, "rgb_next": 3, "flow": 2, "depth": 1, "imu": 6}
    assert dict(GROUPINGS) == {
        "paper": (("rgb",), ("flow", "depth"), ("imu",)),
        "per_modality": (("rgb",), ("flow",), ("depth",), ("imu",)),
    }
    rgb, flow, depth = map(get_modality, DEFAULT_MODALITIES)
    assert (rgb.dtype, flow.dtype, depth.dtype) == ("uint8", "float16", "float16")
    assert (rgb.rows, flow.rows, depth.rows) == ("frame", "pair", "frame")
    assert rgb.augmentation_params == {"brightness": 0.2, "contrast": 0.2, "saturation": 0.2}
    # Flow and depth declare augmentations (augment=strong) whose defaults ({}) change nothing.
    assert flow.augmentation_params == {} and depth.augmentation_params == {}
    assert {m.encoder_family for m in (rgb, flow, depth)} == {"cnn2d"}


def test_the_order_is_rgb_flow_depth_whatever_is_imported_first():
    """depth.py imports flow.py: imported first, they would register before rgb. The order is
    the branches' and the head's feature order, so it must not follow imports."""
    import subprocess
    import sys

    code = (
        "import egofusion.modalities.depth\n"
        "from egofusion.models.fusion import GROUPINGS, group_branches\n"
        "from egofusion.modalities import available_modalities\n"
        "print(available_modalities(), list(group_branches(['depth', 'flow', 'rgb'])))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "('rgb', 'flow', 'depth', 'imu') ['rgb', 'flow_depth']"


def test_a_registered_modality_joins_every_table_and_leaves_with_unregister(toy_seq):
    assert "toy_seq" in MODALITIES and tuple(MODALITIES)[-1] == "toy_seq"
    assert MODALITY_CHANNELS["toy_seq"] == 4
    assert GROUPINGS["paper"][-1] == ("toy_seq",)
    assert group_branches(["rgb", "toy_seq"], "paper") == {"rgb": ("rgb",), "toy_seq": ("toy_seq",)}
    unregister_modality("toy_seq")
    assert "toy_seq" not in MODALITIES
    register_modality(toy_seq)  # for the fixture's teardown


def test_declarations_are_checked_and_names_are_unique():
    with pytest.raises(ValueError, match="length"):
        _seq_modality(length=None)
    with pytest.raises(ValueError, match="does not take sequence"):
        _seq_modality(encoder_family="cnn2d")
    with pytest.raises(ValueError, match="exactly one of step"):
        _seq_modality(compute=None)
    with pytest.raises(ValueError, match="already registered"):
        register_modality(_seq_modality(name="rgb"))
    with pytest.raises(ValueError, match="built in"):
        unregister_modality("depth")
    with pytest.raises(KeyError, match="data.modality_plugins"):
        get_modality("no_such_modality")


def test_plugins_load_from_a_module_path_or_a_file(tmp_path):
    plugin = tmp_path / "my_gray.py"
    plugin.write_text(
        "import numpy as np\n"
        "from egofusion.modalities import Modality, register_modality\n"
        "register_modality(Modality(name='file_gray', channels=1, compute=lambda f, t: "
        "(np.zeros((1, 2, 2), np.float16), None), normalizer=lambda s, **o: lambda x: x))\n"
    )
    try:
        assert load_plugins([str(plugin)]) == ["file_gray"]
        assert load_plugins([str(plugin)]) == []  # a second import adds nothing
    finally:
        unregister_modality("file_gray")
    with pytest.raises(ModuleNotFoundError, match="data.modality_plugins"):
        load_plugins(["no_such_package.modality"])


def test_installed_packages_register_through_the_entry_point_group(monkeypatch):
    import importlib.metadata

    from egofusion.modalities import ENTRY_POINT_GROUP, load_entry_points

    class EntryPoint:  # what importlib.metadata gives for an installed plugin package
        name, value = "toy_ep", "toy_pkg.modality"

        def load(self):
            register_modality(_seq_modality(name="toy_ep"))

    groups = []

    def entry_points(group):
        groups.append(group)
        return [EntryPoint()]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    try:
        assert load_entry_points() == ["toy_ep"]
        assert groups == [ENTRY_POINT_GROUP] == ["egofusion.modalities"]
        assert get_modality("toy_ep").kind == "sequence"
    finally:
        unregister_modality("toy_ep")


def test_sequence_modalities_get_their_own_family_and_shape_check(toy_seq):
    torch.manual_seed(0)
    model = IntermediateFusion(["rgb", "flow", "toy_seq"], encoder=tiny, head=head)
    assert isinstance(model.encoders["toy_seq"], SequenceConvEncoder)
    assert model.encoders["toy_seq"].family == "cnn1d"
    assert model.branches == {"rgb": 3, "flow": 2, "toy_seq": 4}
    batch = {
        "rgb": torch.randn(2, 3, 16, 24),
        "flow": torch.randn(2, 2, 16, 24),
        "toy_seq": torch.randn(2, 5, 4),  # (B, T, C)
    }
    assert model(batch).pose.shape == (2, 3)
    late = LateFusion(["depth", "toy_seq"], encoder=tiny, head=head)
    out = late({"depth": torch.randn(2, 1, 16, 24), "toy_seq": torch.randn(2, 5, 4)})
    assert out.branch_weights.shape == (2, 2, 3)
    with pytest.raises(ValueError, match=r"must be \(B, T, 4\)"):
        model({**batch, "toy_seq": torch.randn(2, 4, 16, 24)})
    with pytest.raises(ValueError, match=r"must be \(B, 2, H, W\)"):
        model({**batch, "flow": torch.randn(2, 5, 2)})
    # Early fusion gives a sequence modality its own sequence encoder (images are stacked).
    early = EarlyFusion(["toy_seq"], encoder=tiny, head=head)
    assert early.encoder is None and early.sequence_encoders["toy_seq"].family == "cnn1d"
    # A 2-D CNN forced onto the sequence branch is refused, naming the branch and the family.
    with pytest.raises(ValueError, match="branch 'toy_seq'.*cnn2d"):
        IntermediateFusion(["toy_seq"], encoder=tiny, head=head, branch_encoders={"toy_seq": tiny})


def test_a_branch_never_mixes_kinds():
    m = register_modality(_seq_modality(name="toy_grouped", group="flow_depth"))
    try:
        with pytest.raises(ValueError, match="mix image and sequence"):
            group_branches(["flow", "toy_grouped"], "paper")
        with pytest.raises(ValueError, match="mix image and sequence"):
            gather_modalities({"flow": torch.zeros(1, 2, 4, 4)}, ["flow", m.name])
    finally:
        unregister_modality(m.name)


def test_sequence_concatenation_is_on_the_channel_axis(toy_seq):
    m = register_modality(_seq_modality(name="toy_seq2", channels=2, group="toy_seq"))
    try:
        x = gather_modalities(
            {"toy_seq": torch.zeros(3, 5, 4), "toy_seq2": torch.ones(3, 5, 2)},
            ["toy_seq", "toy_seq2"],
        )
        assert x.shape == (3, 5, 6) and x[..., 4:].eq(1).all()
        with pytest.raises(ValueError, match="share B, T"):
            gather_modalities(
                {"toy_seq": torch.zeros(3, 5, 4), "toy_seq2": torch.ones(3, 7, 2)},
                ["toy_seq", "toy_seq2"],
            )
    finally:
        unregister_modality(m.name)


def test_sequence_encoder_any_length():
    enc = build_encoder("cnn1d_tiny", in_channels=6)
    assert enc(torch.randn(4, 11, 6)).shape == (4, 16)
    assert enc(torch.randn(4, 3, 6)).shape == (4, 16)
    with pytest.raises(ValueError, match=r"expects \(B, T, 6\)"):
        enc(torch.randn(4, 6, 11, 2))
    assert build_encoder("cnn1d", in_channels=6).out_features == 256


def test_a_computed_modality_is_cached_keyed_and_served(tmp_path):
    """A plugin modality with stats: its rows are cached as declared, its statistics reach
    NormStats.extra (and survive the checkpoint's as_dict/from_dict), its key enters the cache
    key only when it is requested, and a wrong row shape fails at build time, naming it."""
    from egofusion.data.cache import PrepConfig, build_sequence_cache, cache_key
    from egofusion.data.datasets import FrameDataset, NormStats, compute_norm_stats
    from egofusion.data.kitti import open_sequence
    from egofusion.testing.kitti_fixture import write_kitti_sequence

    def compute(frames, t):  # mean grey of frame t's crop, per column band: (T=4, C=1)
        rgb, _ = frames.image(t)
        bands = np.array_split(rgb.mean(axis=(0, 1)), 4)
        row = np.array([[b.mean()] for b in bands], dtype=np.float32)
        return row, np.array([row.size, row.sum(), (row**2).sum(), row.min(), row.max()])

    def fit(rows, image_size):
        return {"mean": float(rows[:, 1].sum() / rows[:, 0].sum())}

    m = register_modality(
        Modality(
            name="toy_bands",
            channels=1,
            kind="sequence",
            length=4,
            compute=compute,
            key={"version": 1},
            dtype="float32",
            stats_shape=(5,),
            fit_stats=fit,
            normalizer=lambda stats, **o: lambda x: x - stats.extra["toy_bands"]["mean"],
            encoder_family="cnn1d",
            encoder="cnn1d_tiny",
        )
    )
    try:
        root = tmp_path / "kitti"
        write_kitti_sequence(root, "00", n_frames=4, size=(155, 47), scale=0.125)
        seq = open_sequence(root, "00")
        plain, toy = (
            PrepConfig(flow=False, depth=False),
            PrepConfig(flow=False, depth=False, extra=("toy_bands",)),
        )
        assert cache_key(seq, plain) != cache_key(seq, toy)
        entry = build_sequence_cache(root, "00", tmp_path / "cache", toy, progress=False)
        assert entry.array("toy_bands").shape == (4, 4, 1)
        assert entry.array("toy_bands").dtype == np.float32
        assert set(json.loads((entry.path / "manifest.json").read_text())["stats"]) == {"toy_bands"}
        stats = compute_norm_stats({"00": entry}, [("00", t) for t in range(3)])
        assert set(stats.extra) == {"toy_bands"}
        assert NormStats.from_dict(json.loads(json.dumps(stats.as_dict()))) == stats
        ds = FrameDataset({"00": entry}, [("00", 1)], modalities=["toy_bands"], norm_stats=stats)
        expect = np.asarray(entry.array("toy_bands")[1]) - stats.extra["toy_bands"]["mean"]
        np.testing.assert_allclose(ds[0]["toy_bands"].numpy(), expect, rtol=1e-6)

        bad = Modality(**{**m.__dict__, "compute": lambda f, t: (np.zeros((3, 1)), None)})
        register_modality(bad, replace=True)
        with pytest.raises(ValueError, match="'toy_bands'.*shape"):
            build_sequence_cache(root, "00", tmp_path / "cache2", toy, progress=False)
    finally:
        unregister_modality("toy_bands")
