"""Training augmentation, the ``augment=`` group (conf/augment/; issue 23 item 1).

- ``dissertation`` draws exactly what egofusion drew before the group existed: the same torch
  RNG calls as torchvision's ColorJitter, and the first training batches of a tiny run equal
  the golden sums recorded from the code before the change.
- every arm's draws: ``none`` draws nothing; ``strong``'s steps stay in range, share one draw
  across frames t and t+1 and a window, and its ranges cover the robustness study's
  degradations at the dissertation's strengths and twice them;
- depth dropout and noise never invent a return; unknown keys are errors;
- validation and test samples are the same under every arm;
- an old checkpoint (``data.color_jitter`` only) still resumes under ``dissertation``;
- a tiny training run finishes under ``strong`` and ``none``.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pytest
import torch
import yaml
from conftest import fit_two_batches

from egofusion.data.datamodule import EgoMotionDataModule
from egofusion.data.datasets import FrameDataset, SequenceWindowDataset
from egofusion.modalities.augmentation import DISSERTATION_JITTER, resolve_augment
from egofusion.modalities.depth import depth_augmentation
from egofusion.modalities.flow import flow_augmentation
from egofusion.modalities.rgb import photometric

CONF = Path(__file__).resolve().parents[1] / "conf"
ARMS = ("dissertation", "none", "strong")


def _arm(name: str) -> dict:
    return yaml.safe_load((CONF / "augment" / f"{name}.yaml").read_text())


def _old_color_jitter(params):
    """The RGB augmentation as it was before the augment= group (commit fc24198)."""
    import torchvision.transforms.functional as TF
    from torchvision.transforms import ColorJitter

    cj = ColorJitter(**params)
    order, b, c, s, _ = ColorJitter.get_params(cj.brightness, cj.contrast, cj.saturation, None)

    def apply(x):
        for fn_id in order.tolist():
            if fn_id == 0 and b is not None:
                x = TF.adjust_brightness(x, b)
            elif fn_id == 1 and c is not None:
                x = TF.adjust_contrast(x, c)
            elif fn_id == 2 and s is not None:
                x = TF.adjust_saturation(x, s)
        return x

    return apply


def _images(k: int = 2, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand((k, 3, 27, 144), generator=g)  # (k, 3, h, w) in [0, 1], the tiny crop


def _dm(cache_dir: Path, augment=None, **kw) -> EgoMotionDataModule:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # tiny world: absent sequences skipped
        dm = EgoMotionDataModule(
            preset="tiny",
            cache_dir=str(cache_dir),
            batch_size=4,
            num_workers=0,
            seed=42,
            progress=False,
            augment=augment,
            **kw,
        )
        dm.prepare_data()
        dm.setup(None)
    return dm


# --------------------------------------------------------------------------- dissertation


def test_dissertation_arm_is_the_old_default():
    arm = _arm("dissertation")
    assert (
        arm["rgb"] == DISSERTATION_JITTER == {"brightness": 0.2, "contrast": 0.2, "saturation": 0.2}
    )
    assert resolve_augment(None) == resolve_augment(arm)  # None (old checkpoints) = dissertation


@pytest.mark.parametrize("seed", [0, 1, 7, 42])
def test_dissertation_draws_are_todays(seed):
    x = _images()
    torch.manual_seed(seed)
    old = _old_color_jitter(DISSERTATION_JITTER)(x)
    after_old = torch.rand(4)
    torch.manual_seed(seed)
    new = photometric(_arm("dissertation")["rgb"])(x)
    after_new = torch.rand(4)
    assert torch.equal(old, new)
    assert torch.equal(after_old, after_new), "the RNG stream after the draw moved"


# First training batches of the tiny world (seed 42, batch 4), float64 sums, recorded with the
# code before the augment= group existed (commit fc24198, one thread).
GOLDEN = {
    ("rgb", "flow", "depth"): [
        {"rgb": -29011.336046931887, "flow": -1083.1963085494936, "depth": -12796.095550715923},
        {"rgb": -29980.372649571138, "flow": -2641.994349669665, "depth": -12393.445638775826},
    ],
    ("rgb",): [
        {"rgb": -29011.336046931887, "rgb_next": -29098.34392631275},
        {"rgb": -29980.372649571138, "rgb_next": -31450.239154291346},
    ],
}


@pytest.mark.parametrize("modalities", list(GOLDEN), ids=lambda m: "+".join(m))
def test_dissertation_batches_equal_golden(tiny_cache_dir, modalities):
    dm = _dm(tiny_cache_dir, _arm("dissertation"), modalities=list(modalities))
    torch.manual_seed(42)
    it = iter(dm.train_dataloader())
    for expected in GOLDEN[modalities]:
        batch = next(it)
        for key, value in expected.items():
            got = float(batch[key].double().sum())
            assert math.isclose(got, value, rel_tol=1e-7), (key, got, value)


# --------------------------------------------------------------------------- each arm's draws


def test_none_draws_nothing(tiny_cache_dir):
    dm = _dm(tiny_cache_dir, _arm("none"))
    assert all(v is None for v in dm.augmentation_params().values())
    ds = dm.train_dataset
    state = torch.get_rng_state()
    assert ds.make_photometric() == {}
    assert torch.equal(state, torch.get_rng_state())
    a, b = ds[0], ds[0]
    assert torch.equal(a["rgb"], b["rgb"]) and torch.equal(a["depth"], b["depth"])


def test_strong_rgb_stays_in_range_and_varies():
    params = _arm("strong")["rgb"]
    x = _images()
    outs = []
    for seed in range(40):
        torch.manual_seed(seed)
        y = photometric(params)(x)
        assert y.shape == x.shape and torch.isfinite(y).all()
        assert y.min() >= 0.0 and y.max() <= 1.0
        outs.append(float(y.mean()))
    assert max(outs) - min(outs) > 0.2  # brightness factors from ~0.3 to ~2.8


def test_strong_same_draw_on_t_and_t1():
    params = {k: v for k, v in _arm("strong")["rgb"].items() if k != "noise"}
    frame = _images(1)
    x = frame.repeat(2, 1, 1, 1)  # frames t and t+1 alike: one draw must treat them alike
    for seed in range(30):
        torch.manual_seed(seed)
        y = photometric(params)(x)
        assert torch.equal(y[0], y[1]), seed
    # Noise: one strength for the draw, an independent field per frame.
    torch.manual_seed(0)
    f = photometric({"noise": {"p": 1.0, "std": [0.05, 0.05]}})
    grey = torch.full((2, 3, 27, 144), 0.5)
    y = f(grey)
    r0, r1 = (y[0] - 0.5).std(), (y[1] - 0.5).std()
    assert abs(float(r0) - 0.05) < 0.005 and abs(float(r1) - 0.05) < 0.005
    assert not torch.equal(y[0], y[1])


def test_one_draw_per_window(tiny_cache_dir, monkeypatch):
    dm = _dm(tiny_cache_dir, _arm("strong"))
    fd = dm.train_dataset
    windows = SequenceWindowDataset(fd, window=2)
    calls = []
    original = fd.make_photometric
    monkeypatch.setattr(fd, "make_photometric", lambda: calls.append(1) or original())
    windows[0]
    assert len(calls) == 1


def test_strong_covers_the_degradations_at_1x_and_2x():
    from egofusion.evaluation.degrade import DEFAULT_STRENGTHS, parse_degradations

    arm = _arm("strong")
    rgb, depth = arm["rgb"], arm["depth"]
    contrast = (1 - rgb["contrast"], 1 + rgb["contrast"])
    bright_lo = min(1 - rgb["brightness"], rgb["gamma_gain"]["brightness"][0])
    bright_hi = max(1 + rgb["brightness"], rgb["gamma_gain"]["brightness"][1])
    kinds = ["brightness_contrast", "noise", "blur", "depth_noise"]
    for d in parse_degradations(kinds, DEFAULT_STRENGTHS, scales=(1, 2)):
        s = d.strength
        if d.kind == "brightness_contrast":
            assert bright_lo <= 1 + s <= bright_hi, d
            assert contrast[0] <= 1 + s <= contrast[1], d
        elif d.kind == "noise":
            assert rgb["noise"]["std"][0] <= s <= rgb["noise"]["std"][1], d
        elif d.kind == "blur":
            assert rgb["blur"]["sigma"][0] <= s <= rgb["blur"]["sigma"][1], d
        else:
            assert depth["noise"]["std"][0] <= s <= depth["noise"]["std"][1], d


def test_depth_augmentation_keeps_zeros_and_invents_no_return():
    g = torch.Generator().manual_seed(3)
    d = 1.0 + torch.rand((2, 1, 27, 144), generator=g) * 79.0  # metres
    d[torch.rand(d.shape, generator=g) < 0.9] = 0.0  # sparse, as projected LiDAR
    params = _arm("strong")["depth"]
    dropped_any = noised_any = False
    for seed in range(30):
        torch.manual_seed(seed)
        y = depth_augmentation(params)(d)
        assert torch.all(y[d == 0] == 0), "a pixel without a return got one"
        assert torch.all(y[y > 0] >= 0.01)
        kept = y > 0
        dropped_any |= bool(kept.sum() < (d > 0).sum())
        noised_any |= not torch.equal(y[kept], d[kept])
    assert dropped_any and noised_any
    # Full dropout drops every return; {} changes nothing and draws nothing.
    torch.manual_seed(0)
    all_gone = depth_augmentation({"dropout": {"p": 1.0, "share": [1.0, 1.0]}})(d)
    assert not (all_gone > 0).any()
    state = torch.get_rng_state()
    assert torch.equal(depth_augmentation({})(d), d)
    assert torch.equal(state, torch.get_rng_state())


def test_flow_noise():
    f = torch.zeros((1, 2, 27, 144))
    torch.manual_seed(0)
    y = flow_augmentation({"noise": {"p": 1.0, "std": [0.5, 0.5]}})(f)
    assert abs(float(y.std()) - 0.5) < 0.02
    state = torch.get_rng_state()
    assert torch.equal(flow_augmentation({})(f), f)
    assert torch.equal(state, torch.get_rng_state())


@pytest.mark.parametrize(
    "fn, params, match",
    [
        (photometric, {"brightnes": 0.2}, "augment.rgb: unknown key"),
        (photometric, {"blur": {"p": 0.5, "sigma": [3.0, 1.0]}}, "augment.rgb.blur.sigma"),
        (photometric, {"noise": {"p": 1.5, "std": [0, 0.1]}}, "augment.rgb.noise.p"),
        (depth_augmentation, {"dropout": {"share": [0.0, 1.5]}}, "augment.depth.dropout.share"),
        (flow_augmentation, {"noise": {"sigma": 1}}, "augment.flow.noise: unknown key"),
    ],
)
def test_bad_parameters_are_named(fn, params, match):
    with pytest.raises(ValueError, match=match):
        fn(params)


def test_resolve_augment_rules():
    with pytest.raises(ValueError, match="augment.unlisted"):
        resolve_augment({"name": "x", "unlisted": "all"})
    with pytest.raises(ValueError, match="augment.rgb"):
        resolve_augment({"name": "x", "rgb": 0.2})
    # The deprecated data.color_jitter: the same values keep the arm, others make it custom.
    assert resolve_augment(_arm("dissertation"), DISSERTATION_JITTER)["name"] == "dissertation"
    custom = resolve_augment(_arm("dissertation"), {"brightness": 0.5})
    assert custom["name"] == "custom" and custom["rgb"] == {"brightness": 0.5}


# --------------------------------------------------------------------------- validation and test


def test_validation_and_test_untouched(tiny_cache_dir):
    dms = {arm: _dm(tiny_cache_dir, _arm(arm)) for arm in ("none", "strong")}
    for split in ("val_dataset", "test_dataset"):
        ref = getattr(dms["none"], split)
        for arm in ("none", "strong"):
            ds = getattr(dms[arm], split)
            assert len(ds) == len(ref) > 0
            for i in (0, len(ds) - 1):
                torch.manual_seed(i)
                a = ds[i]
                for m in ("rgb", "flow", "depth"):
                    assert torch.equal(a[m], ref[i][m]), (split, arm, m)
    # The training split is what the arm changes.
    train = dms["strong"].train_dataset
    assert isinstance(train, FrameDataset) and train.augment
    changed = False
    for seed in range(6):
        torch.manual_seed(seed)
        s = train[0]
        plain = dms["none"].train_dataset[0]
        changed |= not all(torch.equal(s[m], plain[m]) for m in ("rgb", "flow", "depth"))
    assert changed


# --------------------------------------------------------------------------- configs and resume


@pytest.mark.parametrize("arm", ARMS)
def test_arms_compose_and_reach_the_data_module(compose, arm):
    cfg = compose([f"augment={arm}"])
    from omegaconf import OmegaConf

    data = OmegaConf.to_container(cfg.data, resolve=True)
    assert data["augment"]["name"] == arm and data["color_jitter"] is None
    assert cfg.hydra.runtime.choices["augment"] == arm  # egofusion-report groups by it


def test_old_checkpoint_resumes_under_dissertation(compose):
    from omegaconf import OmegaConf

    from egofusion.training.checkpoint import RESUME_KEYS, incompatibilities

    current = OmegaConf.to_container(compose(["augment=dissertation"]), resolve=True)
    current.pop("hydra", None)
    old = {k: v for k, v in current.items() if k != "augment"}
    old["data"] = {k: v for k, v in current["data"].items() if k != "augment"}
    old["data"]["color_jitter"] = dict(DISSERTATION_JITTER)  # what checkpoints held until now
    assert incompatibilities(old, current, RESUME_KEYS) == []
    strong = OmegaConf.to_container(compose([]), resolve=True)  # the default is strong
    assert strong["augment"]["name"] == "strong"
    reasons = incompatibilities(old, strong, RESUME_KEYS)
    assert reasons and all(r.startswith("data.augment.") for r in reasons), reasons
    # A custom data.color_jitter on the old side is a difference too.
    old["data"]["color_jitter"] = {"brightness": 0.5, "contrast": 0.5, "saturation": 0.5}
    assert any("data.augment.rgb" in r for r in incompatibilities(old, current, RESUME_KEYS))


# --------------------------------------------------------------------------- tiny runs


@pytest.mark.e2e
@pytest.mark.parametrize("arm", ["strong", "none"])
def test_tiny_training_run_finishes(compose, tiny_cache_dir, tmp_path, arm):
    import lightning.pytorch as pl

    from egofusion.pipeline.builders import build_datamodule, build_module

    cfg = compose(
        [
            f"augment={arm}",
            "data.preset=tiny",
            f"data.cache_dir={tiny_cache_dir}",
            "data.batch_size=4",
            "data.num_workers=0",
            "+data.progress=false",
            "encoder=test_tiny",
        ],
        output_dir=tmp_path,
    )
    pl.seed_everything(0, verbose=False)
    dm = build_datamodule(cfg)
    module = build_module(cfg)
    trainer = fit_two_batches(module, dm)
    assert trainer.global_step == 2
    assert dm.augment["name"] == arm
    # The arm is in the checkpoint's stored config (data.augment and the group's node).
    assert module.config["data"]["augment"]["name"] == arm == module.config["augment"]["name"]
    for key in ("train/loss_epoch", "val/loss"):
        assert math.isfinite(float(trainer.callback_metrics[key])), key
