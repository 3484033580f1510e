"""Fast unit tests of models/: encoder registry, pretrained adaptation, heads, fusion, DeepVO."""

from __future__ import annotations

import functools
import math

import pytest
import torch
import torchvision
from torch import nn

from egofusion.models import (
    DeepVO,
    EarlyFusion,
    IntermediateFusion,
    LateFusion,
    PerDofHeads,
    PoseOutput,
    PretrainedWeightsMissing,
    SharedHead,
    adapt_input_conv,
    available_encoders,
    build_encoder,
    group_branches,
    pretrained_weights_path,
    register_encoder,
)
from egofusion.models.encoders import ConvEncoder

H, W, B = 32, 64, 2
CHANNELS = {"rgb": 3, "flow": 2, "depth": 1}
SUBSETS = [
    ["rgb"],
    ["flow"],
    ["depth"],
    ["flow", "depth"],
    ["rgb", "flow"],
    ["rgb", "flow", "depth"],
]

tiny_encoder = functools.partial(build_encoder, name="test_tiny")
tiny_head = functools.partial(PerDofHeads, hidden=(16, 8), dropout=0.3)


def make_batch(modalities, batch_size=B, h=H, w=W):
    gen = torch.Generator().manual_seed(0)
    batch = {m: torch.randn(batch_size, CHANNELS[m], h, w, generator=gen) for m in modalities}
    if list(modalities) == ["rgb"]:  # RGB alone reads the frame pair (t, t+1)
        batch["rgb_next"] = torch.randn(batch_size, 3, h, w, generator=gen)
    batch["target"] = torch.randn(batch_size, 3, generator=gen)
    return batch


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture
def no_network(monkeypatch):
    """Any attempt to download weights fails loudly."""

    def refuse(*args, **kwargs):
        raise AssertionError("network download attempted")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", refuse)
    monkeypatch.setattr(torchvision.models._api, "load_state_dict_from_url", refuse)


@pytest.fixture
def hub_dir(tmp_path, monkeypatch, no_network):
    """An empty torch hub cache under a temporary TORCH_HOME."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setattr(torch.hub, "_hub_dir", None, raising=False)
    return tmp_path / "torch" / "hub"


@pytest.fixture(scope="module")
def resnet18_state():
    torch.manual_seed(1)
    return torchvision.models.resnet18(weights=None).state_dict()


def put_resnet18_weights(state):
    path = pretrained_weights_path(torchvision.models.ResNet18_Weights.IMAGENET1K_V1)
    assert path.name == "resnet18-f37072fd.pth"
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, path)
    return path


# ---------------------------------------------------------------------------------- encoders
def test_registry_lists_required_encoders():
    names = available_encoders()
    for name in ("resnet18", "resnet34", "resnet50", "small_cnn", "test_tiny", "resnet18_tiny"):
        assert name in names
    with pytest.raises(KeyError, match="available"):
        build_encoder("nope", in_channels=3)
    with pytest.raises(ValueError, match="already registered"):
        register_encoder("test_tiny")(lambda **kw: None)


@pytest.mark.parametrize(
    "name,expected",
    [("resnet18", 512), ("small_cnn", 256), ("test_tiny", 16), ("resnet18_tiny", 512)],
)
def test_encoder_out_features_match_forward(name, expected):
    enc = build_encoder(name, in_channels=3)
    assert enc.out_features == expected
    out = enc(torch.randn(B, 3, H, W))
    assert out.shape == (B, expected)


def test_resnet34_and_resnet50_feature_sizes():
    assert build_encoder("resnet34", in_channels=3).out_features == 512
    enc = build_encoder("resnet50", in_channels=2).eval()
    assert enc.out_features == 2048
    with torch.no_grad():
        assert enc(torch.randn(1, 2, 32, 32)).shape == (1, 2048)


@pytest.mark.parametrize("name", ["resnet18_tiny", "small_cnn", "test_tiny"])
@pytest.mark.parametrize("c", [1, 2, 3, 6])
def test_encoder_any_channel_count(name, c):
    enc = build_encoder(name, in_channels=c)
    assert enc.in_channels == c
    out = enc(torch.randn(B, c, H, W))
    out.sum().backward()
    assert out.shape == (B, enc.out_features)
    with pytest.raises(ValueError, match=f"expects \\(B, {c}, H, W\\)"):
        enc(torch.randn(B, c + 1, H, W))


def test_small_encoders_refuse_pretrained():
    with pytest.raises(ValueError, match="pretrained=false"):
        build_encoder("small_cnn", in_channels=3, pretrained=True)


def test_small_cnn_architecture():
    enc = build_encoder("small_cnn", in_channels=3)
    assert isinstance(enc, ConvEncoder)
    convs = [m for m in enc.modules() if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 64, 128, 128, 256]
    assert all(c.stride == (2, 2) for c in convs)


def test_adapt_input_conv_rules():
    w = torch.randn(4, 3, 3, 3)
    assert torch.equal(adapt_input_conv(3, w), w)
    assert torch.allclose(adapt_input_conv(1, w), w.sum(1, keepdim=True))
    assert torch.allclose(adapt_input_conv(2, w), w[:, :2] * 1.5)
    w6 = adapt_input_conv(6, w)
    assert torch.allclose(w6, torch.cat([w, w], 1) * 0.5)
    w4 = adapt_input_conv(4, w)
    assert torch.allclose(w4, torch.cat([w, w[:, :1]], 1) * 0.75)
    with pytest.raises(ValueError):
        adapt_input_conv(2, torch.randn(4, 2, 3, 3))


def test_pretrained_missing_names_path_and_never_downloads(hub_dir):
    with pytest.raises(PretrainedWeightsMissing) as info:
        build_encoder("resnet18", in_channels=3, pretrained=True)
    expected = hub_dir / "checkpoints" / "resnet18-f37072fd.pth"
    msg = str(info.value)
    assert str(expected) in msg
    assert "IMAGENET1K_V1" in msg and "encoder.pretrained=false" in msg
    assert "encoder.allow_download=true" in msg
    assert isinstance(info.value, FileNotFoundError)


def test_allow_download_uses_torchvision_builder(hub_dir, monkeypatch, resnet18_state):
    calls = []

    def fake_download(url, *args, **kwargs):
        calls.append(url)
        return resnet18_state

    monkeypatch.setattr(torchvision.models._api, "load_state_dict_from_url", fake_download)
    enc = build_encoder("resnet18", in_channels=1, pretrained=True, allow_download=True)
    assert calls == [torchvision.models.ResNet18_Weights.IMAGENET1K_V1.url]
    expected = resnet18_state["conv1.weight"].sum(1, keepdim=True)
    assert torch.allclose(enc.backbone.conv1.weight, expected)


@pytest.mark.parametrize("c", [1, 2, 3, 6])
def test_pretrained_from_cache_adapts_first_conv(hub_dir, resnet18_state, c):
    put_resnet18_weights(resnet18_state)
    enc = build_encoder("resnet18", in_channels=c, pretrained=True)
    rgb = resnet18_state["conv1.weight"]  # (64, 3, 7, 7)
    if c == 1:
        expected = rgb.sum(1, keepdim=True)
    else:
        expected = rgb.repeat(1, math.ceil(c / 3), 1, 1)[:, :c] * (3.0 / c)
    conv1 = enc.backbone.conv1
    assert conv1.weight.shape == (64, c, 7, 7)
    assert torch.allclose(conv1.weight, expected, atol=1e-6)
    # the rest of the backbone is the cached state
    assert torch.equal(enc.backbone.layer4[1].conv2.weight, resnet18_state["layer4.1.conv2.weight"])
    assert torch.equal(enc.backbone.bn1.running_var, resnet18_state["bn1.running_var"])


def test_fresh_conv1_without_weights():
    enc = build_encoder("resnet18", in_channels=6, pretrained=False)
    assert enc.backbone.conv1.weight.shape == (64, 6, 7, 7)
    assert isinstance(enc.backbone.fc, nn.Identity)


# ---------------------------------------------------------------------------------- heads
def _linear_bn_layout(seq):
    return [type(m).__name__ for m in seq]


def test_per_dof_heads_exact_architecture():
    head = PerDofHeads(in_features=1024)
    assert list(head.heads.keys()) == ["x", "z", "yaw"]
    for mlp in head.heads.values():
        assert _linear_bn_layout(mlp) == [
            "Linear", "BatchNorm1d", "ReLU", "Dropout",
            "Linear", "BatchNorm1d", "ReLU", "Dropout",
            "Linear",
        ]  # fmt: skip
        assert (mlp[0].in_features, mlp[0].out_features) == (1024, 2048)
        assert mlp[1].num_features == 2048
        assert (mlp[4].in_features, mlp[4].out_features) == (2048, 512)
        assert mlp[5].num_features == 512
        assert (mlp[8].in_features, mlp[8].out_features) == (512, 1)
        assert mlp[3].p == 0.3 and mlp[7].p == 0.3
    out = head(torch.randn(4, 1024))
    assert out.shape == (4, 3)


def test_per_dof_heads_order_and_configurable():
    head = PerDofHeads(in_features=8, hidden=(6,), dropout=0.0).eval()
    x = torch.randn(3, 8)
    out = head(x)
    for i, name in enumerate(["x", "z", "yaw"]):
        assert torch.allclose(out[:, i : i + 1], head.heads[name](x))
    assert head.heads["x"][3].p == 0.0 and len(head.heads["x"]) == 5
    with pytest.raises(ValueError, match=r"\(B, 8\)"):
        head(torch.randn(3, 9))


def test_shared_head():
    head = SharedHead(in_features=16, hidden=(32, 8))
    assert head.mlp[-1].out_features == 3
    assert head(torch.randn(B, 16)).shape == (B, 3)


# ---------------------------------------------------------------------------------- fusion
def test_group_branches():
    assert group_branches(["flow", "depth", "rgb"]) == {
        "rgb": ("rgb",),
        "flow_depth": ("flow", "depth"),
    }
    assert group_branches(["flow", "depth"]) == {"flow_depth": ("flow", "depth")}
    # RGB alone is the frame pair (t, t+1): a motion signal (issue 10, item 5).
    assert group_branches(["rgb"], "per_modality") == {"rgb_pair": ("rgb", "rgb_next")}
    assert group_branches(["rgb"]) == {"rgb_pair": ("rgb", "rgb_next")}
    assert list(group_branches(["rgb", "flow", "depth"], "per_modality")) == [
        "rgb",
        "flow",
        "depth",
    ]
    with pytest.raises(ValueError, match="unknown modalities"):
        group_branches(["lidar"])
    with pytest.raises(ValueError, match="non-empty"):
        group_branches([])
    with pytest.raises(ValueError, match="grouping"):
        group_branches(["rgb"], "odd")


def _build(stage, modalities, grouping):
    if stage is EarlyFusion:
        return EarlyFusion(modalities, encoder=tiny_encoder, head=tiny_head)
    return stage(modalities, encoder=tiny_encoder, head=tiny_head, grouping=grouping)


STAGES = [
    (EarlyFusion, "paper"),  # early fusion has no grouping
    (IntermediateFusion, "paper"),
    (IntermediateFusion, "per_modality"),
    (LateFusion, "paper"),
    (LateFusion, "per_modality"),
]


@pytest.mark.parametrize("stage,grouping", STAGES, ids=lambda v: getattr(v, "__name__", v))
@pytest.mark.parametrize("modalities", SUBSETS, ids="+".join)
def test_every_stage_and_subset_outputs_pose(stage, grouping, modalities):
    model = _build(stage, modalities, grouping)
    rgb_only = list(modalities) == ["rgb"]
    assert model.window == 1 and model.pair_rgb is rgb_only
    assert model.modalities == tuple(m for m in ("rgb", "flow", "depth") if m in modalities)
    channels = 6 if rgb_only else sum(CHANNELS[m] for m in modalities)
    assert sum(model.branches.values()) == channels
    out = model(make_batch(modalities))
    assert isinstance(out, PoseOutput)
    assert out.pose.shape == (B, 3)
    if stage is LateFusion:
        assert set(out.branch_poses) == set(model.branches)
        assert out.branch_weights.shape == (B, len(model.branches), 3)
    else:
        assert out.branch_poses is None


def test_branches_paper_vs_per_modality():
    mods = ["rgb", "flow", "depth"]
    assert IntermediateFusion(mods, tiny_encoder, tiny_head).branches == {"rgb": 3, "flow_depth": 3}
    per = IntermediateFusion(mods, tiny_encoder, tiny_head, grouping="per_modality")
    assert per.branches == {"rgb": 3, "flow": 2, "depth": 1}
    assert per.in_features == 3 * 16
    assert EarlyFusion(mods, tiny_encoder, tiny_head).branches == {"rgb_flow_depth": 6}
    assert EarlyFusion(mods, tiny_encoder, tiny_head).encoder.in_channels == 6


def test_default_intermediate_is_two_resnet18_into_1024():
    model = IntermediateFusion(
        ["rgb", "flow", "depth"],
        encoder=functools.partial(build_encoder, name="resnet18", pretrained=False),
        head=functools.partial(PerDofHeads, hidden=(2048, 512), dropout=0.3),
    )
    assert model.in_features == 1024
    assert model.head.heads["x"][0].in_features == 1024
    assert [e.in_channels for e in model.encoders.values()] == [3, 3]


def test_branch_encoders_mix_resnet18_and_small_cnn():
    model = IntermediateFusion(
        ["rgb", "flow", "depth"],
        encoder=tiny_encoder,
        head=tiny_head,
        branch_encoders={
            "rgb": functools.partial(build_encoder, name="resnet18"),
            "flow_depth": functools.partial(build_encoder, name="small_cnn"),
        },
    )
    assert model.in_features == 512 + 256
    assert model(make_batch(["rgb", "flow", "depth"])).pose.shape == (B, 3)
    with pytest.raises(ValueError, match="branches are"):
        IntermediateFusion(["rgb"], tiny_encoder, tiny_head, branch_encoders={"flow": tiny_encoder})


def test_missing_modality_and_bad_shapes_are_clear():
    model = IntermediateFusion(["rgb", "flow", "depth"], tiny_encoder, tiny_head)
    batch = make_batch(["rgb", "flow"])
    with pytest.raises(KeyError, match="'depth'.*'flow', 'rgb', 'target'"):
        model(batch)
    batch = make_batch(["rgb", "flow", "depth"])
    batch["depth"] = batch["depth"][..., :-1]
    with pytest.raises(ValueError, match="share B, H, W"):
        model(batch)
    batch = make_batch(["rgb", "flow", "depth"])
    batch["flow"] = torch.randn(B, 3, H, W)
    with pytest.raises(ValueError, match=r"batch\['flow'\] must be \(B, 2, H, W\)"):
        model(batch)


def test_late_fusion_weights_sum_to_one_and_are_input_dependent():
    mods = ["rgb", "flow", "depth"]
    model = LateFusion(mods, tiny_encoder, tiny_head, grouping="per_modality").eval()
    for layer in model.confidences.values():
        nn.init.normal_(layer.weight)
    batch = make_batch(mods, batch_size=3)
    out = model(batch)
    assert out.branch_weights.shape == (3, 3, 3)
    assert torch.allclose(out.branch_weights.sum(1), torch.ones(3, 3))
    assert not torch.allclose(out.branch_weights[0], out.branch_weights[1])
    stacked = torch.stack([out.branch_poses[n] for n in model.branches], 1)
    assert torch.allclose(out.pose, (out.branch_weights * stacked).sum(1))


def test_late_fusion_mean_averages():
    mods = ["rgb", "flow", "depth"]
    model = LateFusion(mods, tiny_encoder, tiny_head, combine="mean").eval()
    assert model.confidences is None
    out = model(make_batch(mods))
    mean = (out.branch_poses["rgb"] + out.branch_poses["flow_depth"]) / 2
    assert torch.allclose(out.pose, mean, atol=1e-6)
    assert torch.allclose(out.branch_weights, torch.full((B, 2, 3), 0.5))
    with pytest.raises(ValueError, match="combine"):
        LateFusion(mods, tiny_encoder, tiny_head, combine="max")


def test_late_fusion_starts_at_mean_and_confidences_learn():
    mods = ["rgb", "flow"]
    model = LateFusion(mods, tiny_encoder, tiny_head, grouping="per_modality")
    out = model(make_batch(mods))
    assert torch.allclose(out.branch_weights, torch.full((B, 2, 3), 0.5))
    out.pose.sum().backward()
    grads = [layer.weight.grad for layer in model.confidences.values()]
    assert all(g is not None for g in grads)


def test_fusion_gradients_reach_every_encoder():
    mods = ["rgb", "flow", "depth"]
    model = IntermediateFusion(mods, tiny_encoder, tiny_head, grouping="per_modality")
    model(make_batch(mods)).pose.sum().backward()
    for enc in model.encoders.values():
        conv = enc.blocks[0][0]
        assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0


# ---------------------------------------------------------------------------------- DeepVO
def test_deepvo_window_output():
    model = DeepVO(window=2, lstm_hidden=16, width=0.0625)
    assert model.window == 2 and model.modalities == ("rgb",) and "rgb_next" in model.requires
    assert model.pair_rgb and model.method_name == "deepvo"
    rgb = torch.randn(B, 2, 3, H, W)
    out = model({"rgb": rgb, "rgb_next": torch.randn_like(rgb)})
    assert isinstance(out, PoseOutput)
    assert out.pose.shape == (B, 2, 3)
    out.pose.sum().backward()
    assert model.encoder[0][0].weight.grad is not None
    with pytest.raises(KeyError, match="rgb_next"):
        model({"rgb": rgb})
    with pytest.raises(ValueError, match=r"\(B, T, 3, H, W\)"):
        model({"rgb": rgb[:, 0], "rgb_next": rgb[:, 0]})


def test_deepvo_conv_stack_follows_reference():
    model = DeepVO(window=2, lstm_hidden=8)
    convs = [m for m in model.encoder.modules() if isinstance(m, nn.Conv2d)]
    spec = [(c.out_channels, c.kernel_size[0], c.stride[0]) for c in convs]
    assert spec == [
        (64, 7, 2), (128, 5, 2), (256, 5, 2), (256, 3, 1), (512, 3, 2),
        (512, 3, 1), (512, 3, 2), (512, 3, 1), (1024, 3, 2),
    ]  # fmt: skip
    assert convs[0].in_channels == 6
    assert model.lstm.num_layers == 2 and model.lstm.input_size == 1024
    assert model.lstm.batch_first
    acts = [m for m in model.encoder.modules() if isinstance(m, nn.LeakyReLU)]
    assert len(acts) == 9 and all(a.negative_slope == 0.1 for a in acts)
    assert DeepVO().lstm.hidden_size == 1000
