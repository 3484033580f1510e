"""Config tier: the ablation grid trains. Every fusion x modality x grouping combination, every
registered encoder, the mixed-encoder and shared-head options each run two training batches on
the tiny synthetic world, composed from the real configs and run in this process (no
subprocess), with the loss finite, every parameter updated and the shape contracts of
docs/CONTRACTS.md (pose (B, 3), features of width ``out_features``) held on a real batch.

Also the missing-modality policy: sequence 03 of the tiny world has no velodyne/, so with depth
requested ``missing_modality=error`` names it and ``skip`` drops it with a warning, never
serving zeros in place of depth.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pytest
import torch
from conftest import fit_two_batches, tiny_data_overrides
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, open_dict

pytestmark = pytest.mark.e2e

CONF = Path(__file__).resolve().parents[1] / "conf"

MODALITY_SETS: list[tuple[str, ...]] = [
    ("rgb",),
    ("flow",),
    ("depth",),
    ("flow", "depth"),
    ("rgb", "flow"),
    ("rgb", "flow", "depth"),
]
ALL = ("rgb", "flow", "depth")
# out_features each registered encoder states (CONTRACTS.md: Encoder.out_features).
ENCODER_FEATURES = {
    "resnet18": 512,
    "resnet34": 512,
    "resnet50": 2048,
    "resnet18_tiny": 512,
    "small_cnn": 256,
    "test_tiny": 16,
}
# The sequence family (B, T, C): shapes and fusion in test_modalities, trained in
# test_modality_plugin (an end-to-end run).
SEQUENCE_ENCODER_FEATURES = {"cnn1d": 256, "cnn1d_tiny": 16, "bilstm": 256, "bilstm_tiny": 16}
SMALL_CNN_FLOW_DEPTH = (
    "+fusion.branch_encoders.flow_depth={_target_: egofusion.models.encoders.build_encoder, "
    "_partial_: true, name: small_cnn}"
)
SHARED_HEAD = "fusion.head._target_=egofusion.models.heads.SharedHead"


def _mods(modalities: tuple[str, ...]) -> str:
    return "[" + ",".join(modalities) + "]"


def _groupings_that_differ(modalities: tuple[str, ...]) -> list[str]:
    # paper (rgb | flow+depth) and per_modality (rgb | flow | depth) only differ with both
    # flow and depth present.
    return ["paper", "per_modality"] if {"flow", "depth"} <= set(modalities) else ["paper"]


def _multi_branch(modalities: tuple[str, ...], grouping: str) -> bool:
    from egofusion.models.fusion import group_branches

    return len(group_branches(modalities, grouping)) > 1


def _case(fusion, modalities, extra=(), marks=(), id_=None):
    overrides = [f"fusion={fusion}", f"data.modalities={_mods(modalities)}", *extra]
    name = id_ or f"{fusion}-{'+'.join(modalities)}" + "".join(
        "-" + o.split("=", 1)[1] for o in extra if o.startswith("fusion.grouping")
    )
    return pytest.param(modalities, overrides, id=name, marks=marks)


def _grid() -> list:
    cases = [_case("early", m) for m in MODALITY_SETS]
    for fusion in ("intermediate", "late"):
        for m in MODALITY_SETS:
            for g in _groupings_that_differ(m):
                cases.append(_case(fusion, m, [f"fusion.grouping={g}"]))
    # Late fusion with fixed 1/K weights, wherever there is more than one branch to average.
    for m in MODALITY_SETS:
        for g in _groupings_that_differ(m):
            if _multi_branch(m, g):
                cases.append(
                    _case(
                        "late",
                        m,
                        [f"fusion.grouping={g}", "fusion.combine=mean"],
                        id_=f"late-{'+'.join(m)}-{g}-mean",
                    )
                )
    # Mixed encoders: RGB on the group's encoder (test_tiny), flow+depth on small_cnn.
    for fusion in ("intermediate", "late"):
        cases.append(_case(fusion, ALL, [SMALL_CNN_FLOW_DEPTH], id_=f"{fusion}-mixed-encoders"))
    # The single-MLP head ablation.
    for fusion in ("early", "intermediate", "late"):
        cases.append(_case(fusion, ALL, [SHARED_HEAD], id_=f"{fusion}-shared-head"))
    return cases


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------
def compose_cfg(overrides: list[str], output_dir: Path) -> DictConfig:
    """The real config with ``overrides``, HydraConfig set so ``${hydra:...}`` resolves."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(output_dir)
    HydraConfig.instance().set_config(cfg)
    return cfg


def snapshot(module) -> dict[str, torch.Tensor]:
    return {n: p.detach().clone() for n, p in module.named_parameters() if p.requires_grad}


def assert_trained(trainer, module, before: dict[str, torch.Tensor]) -> None:
    assert trainer.global_step == 2
    metrics = trainer.callback_metrics
    for key in ("train/loss_epoch", "val/loss"):
        assert key in metrics, f"{key} not logged; logged: {sorted(metrics)}"
        assert math.isfinite(float(metrics[key])), f"{key} = {float(metrics[key])}"
    after = dict(module.named_parameters())
    unchanged = [n for n, p in before.items() if torch.equal(p, after[n].detach())]
    # Every parameter takes part in the loss: one that did not move is a dead branch or head.
    # Exception: late fusion's learned confidences over a single branch are a softmax over one
    # logit, identically 1, so they get no gradient (and start at zero, so no weight decay).
    model = module.model
    if getattr(model, "confidences", None) is not None and len(model.branches) == 1:
        unchanged = [n for n in unchanged if not n.startswith("model.confidences.")]
    assert not unchanged, (
        f"{len(unchanged)}/{len(before)} parameters did not change: {unchanged[:8]}"
    )


def assert_contracts(model, batch: dict) -> None:
    """Pose (B, 3); each encoder gives (B, out_features); heads take what the encoders give."""
    from egofusion.models.fusion import (
        EarlyFusion,
        IntermediateFusion,
        LateFusion,
        gather_modalities,
    )

    B = batch["target"].shape[0]
    model.eval()
    with torch.no_grad():
        out = model(batch)
        assert out.pose.shape == (B, 3)
        assert torch.isfinite(out.pose).all()
        encoders = (
            {"early": model.encoder}
            if isinstance(model, EarlyFusion)
            else dict(model.encoders.items())
        )
        members = (
            {"early": model.inputs} if isinstance(model, EarlyFusion) else model.branch_modalities
        )
        for name, enc in encoders.items():
            x = gather_modalities(batch, members[name])
            assert enc.in_channels == x.shape[1] == model.branches.get(name, x.shape[1])
            assert enc(x).shape == (B, enc.out_features), name
    if isinstance(model, IntermediateFusion):
        assert model.in_features == sum(e.out_features for e in encoders.values())
        assert model.head.in_features == model.in_features
    elif isinstance(model, EarlyFusion):
        assert model.head.in_features == model.encoder.out_features
    elif isinstance(model, LateFusion):
        for name, enc in encoders.items():
            assert model.heads[name].in_features == enc.out_features
        assert set(out.branch_poses) == set(encoders)
        for pose in out.branch_poses.values():
            assert pose.shape == (B, 3)
        w = out.branch_weights
        assert w.shape == (B, len(encoders), 3)
        assert torch.allclose(w.sum(dim=1), torch.ones(B, 3))
    model.train()


def first_batch(datamodule) -> dict:
    return next(iter(datamodule.val_dataloader()))


# --------------------------------------------------------------------------------------------
# Fixtures: one data module per modality set, built (and cached) once for this file
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", autouse=True)
def single_thread():
    """One intra-op thread: on these tiny tensors two OpenMP threads on a shared 2-core box
    spend most of their time waiting for each other (a cell takes ~3 s instead of ~0.4 s)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def datamodules(tiny_cache_dir, tmp_path_factory):
    from egofusion.pipeline import build_datamodule

    built: dict[tuple[str, ...], object] = {}
    out = tmp_path_factory.mktemp("ablation_dm")

    def get(modalities: tuple[str, ...]):
        key = tuple(modalities)
        if key not in built:
            cfg = compose_cfg(
                [*tiny_data_overrides(tiny_cache_dir), f"data.modalities={_mods(key)}"], out
            )
            dm = build_datamodule(cfg)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # sequences absent from tiny
                dm.prepare_data()
                dm.setup("fit")
            built[key] = dm
        return built[key]

    return get


# --------------------------------------------------------------------------------------------
# The grid
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("modalities,overrides", _grid())
def test_ablation_cell_trains(modalities, overrides, datamodules, tiny_cache_dir, tmp_path):
    import lightning.pytorch as pl

    from egofusion.pipeline import build_module

    cfg = compose_cfg([*tiny_data_overrides(tiny_cache_dir), *overrides], tmp_path)
    assert tuple(cfg.fusion.modalities) == modalities
    pl.seed_everything(0, workers=True)
    dm = datamodules(modalities)
    module = build_module(cfg)
    model = module.model
    assert model.modalities == tuple(m for m in ALL if m in modalities)
    if SMALL_CNN_FLOW_DEPTH in overrides:
        assert model.encoders["rgb"].out_features == ENCODER_FEATURES["test_tiny"]
        assert model.encoders["flow_depth"].out_features == ENCODER_FEATURES["small_cnn"]
    if SHARED_HEAD in overrides:
        from egofusion.models.heads import SharedHead

        heads = list(model.heads.values()) if hasattr(model, "heads") else [model.head]
        assert all(isinstance(h, SharedHead) for h in heads)
    batch = first_batch(dm)
    assert sorted(k for k in batch if k in ALL) == sorted(modalities)
    w, h = dm.image_size
    for m in modalities:
        assert batch[m].shape[2:] == (h, w)
    assert_contracts(model, batch)

    before = snapshot(module)
    trainer = fit_two_batches(module, dm)
    assert_trained(trainer, module, before)
    assert_contracts(module.model, batch)


def _encoder_params():
    out = []
    for name in ENCODER_FEATURES:
        marks = [pytest.mark.slow] if name in ("resnet50",) else []
        out.append(pytest.param(name, id=name, marks=marks))
    return out


@pytest.mark.parametrize("name", _encoder_params())
def test_every_encoder_trains_in_intermediate_fusion(name, datamodules, tiny_cache_dir, tmp_path):
    import lightning.pytorch as pl

    from egofusion.models.encoders import available_encoders, build_encoder
    from egofusion.pipeline import build_module

    assert name in available_encoders()
    # The registry's generic build_encoder config with another name covers encoders that have
    # no YAML of their own (resnet18_tiny).
    cfg = compose_cfg(
        [*tiny_data_overrides(tiny_cache_dir), "fusion=intermediate", f"encoder.name={name}"],
        tmp_path,
    )
    pl.seed_everything(0, workers=True)
    dm = datamodules(ALL)
    module = build_module(cfg)
    model = module.model
    for branch, enc in model.encoders.items():
        assert enc.out_features == ENCODER_FEATURES[name], branch
    assert model.in_features == 2 * ENCODER_FEATURES[name]  # rgb | flow+depth
    # The stated width is what a standalone build gives, for every channel count we feed.
    for c in (1, 2, 3, 6):
        enc = build_encoder(name, in_channels=c).eval()
        with torch.no_grad():
            assert enc(torch.zeros(2, c, 27, 144)).shape == (2, ENCODER_FEATURES[name])
    batch = first_batch(dm)
    assert_contracts(model, batch)
    before = snapshot(module)
    trainer = fit_two_batches(module, dm)
    assert_trained(trainer, module, before)


def test_every_registered_encoder_is_covered():
    from egofusion.models.encoders import available_encoders

    assert set(available_encoders()) == set(ENCODER_FEATURES) | set(SEQUENCE_ENCODER_FEATURES)


def test_grid_covers_every_fusion_and_modality_set():
    cells = {(p.values[1][0], p.values[0]) for p in _grid()}
    for fusion in ("fusion=early", "fusion=intermediate", "fusion=late"):
        for m in MODALITY_SETS:
            assert (fusion, m) in cells, (fusion, m)


# --------------------------------------------------------------------------------------------
# A modality the dataset cannot provide (tiny world: sequence 03 has no velodyne/)
# --------------------------------------------------------------------------------------------
def _missing_cfg(tiny_cache_dir, tmp_path, policy: str, modalities=ALL):
    return compose_cfg(
        [
            *tiny_data_overrides(tiny_cache_dir),
            "data.train_sequences=[00,01,03]",
            f"data.missing_modality={policy}",
            f"data.modalities={_mods(modalities)}",
        ],
        tmp_path,
    )


def test_missing_depth_error_names_the_sequence(tiny_cache_dir, tmp_path):
    from egofusion.data.cache import MissingModality
    from egofusion.pipeline import build_datamodule

    dm = build_datamodule(_missing_cfg(tiny_cache_dir, tmp_path, "error"))
    with pytest.raises(MissingModality, match=r"sequence 03 .*velodyne.*depth"):
        dm.prepare_data()


def test_missing_depth_skip_warns_and_never_serves_zeros(tiny_cache_dir, tmp_path):
    import lightning.pytorch as pl

    from egofusion.data.kitti import MissingLidarWarning
    from egofusion.pipeline import build_datamodule, build_module

    cfg = _missing_cfg(tiny_cache_dir, tmp_path, "skip")
    dm = build_datamodule(cfg)
    with pytest.warns(MissingLidarWarning, match=r"sequence 03 .*skipping"):
        dm.prepare_data()
    dm.setup("fit")
    dm.setup("test")
    assert "03" not in dm.train_sequences and dm.train_sequences == ["00", "01"]
    assert "03" not in dm.entries
    invalid = dm.stats.depth_invalid_value
    for ds in (dm.train_dataset, dm.val_dataset, dm.test_dataset):
        for i in range(len(ds)):
            s = ds[i]
            assert s["sequence"] != "03"
            depth = s["depth"]
            assert depth.shape[0] == 1 and torch.isfinite(depth).all()
            # Real returns in every frame: not an all-"no return" (or all-zero) image.
            assert (depth != invalid).any() and (depth != 0).any(), (s["sequence"], s["frame"])
    # The skipped configuration still trains.
    cfg_model = compose_cfg(
        [*tiny_data_overrides(tiny_cache_dir), "data.train_sequences=[00,01,03]"], tmp_path
    )
    pl.seed_everything(0)
    module = build_module(cfg_model)
    before = snapshot(module)
    assert_trained(fit_two_batches(module, dm), module, before)


def test_sequence_without_depth_is_kept_when_depth_is_not_requested(tiny_cache_dir, tmp_path):
    from egofusion.data.datasets import FrameDataset
    from egofusion.pipeline import build_datamodule

    dm = build_datamodule(_missing_cfg(tiny_cache_dir, tmp_path, "error", ("rgb", "flow")))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        warnings.filterwarnings("ignore", message="sequences .* requested but not in")
        dm.prepare_data()
    dm.setup("fit")
    assert dm.train_sequences == ["00", "01", "03"]
    assert any(s == "03" for s, _ in dm.splits["train"])
    assert not dm.entries["03"].has_depth
    # Asking the dataset for depth of 03 directly fails loudly, naming the sequence.
    with pytest.raises(ValueError, match=r"sequence 03: modality 'depth'"):
        FrameDataset(dm.entries, [("03", 0)], modalities=ALL, norm_stats=dm.stats)
