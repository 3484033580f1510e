"""Training augmentation drawn per sample and applied per batch (issue 24 item 1).

The DataLoader fetches a training batch through ``FrameDataset.__getitems__``: one draw per
sample, sample after sample (the torch RNG calls of ``FrameDataset.sample``, in its order), then
each modality's draws applied to the whole batch at once (``Modality.augmentation_batch``) and
the batch normalised. These tests hold it to ``sample``, each sample's draws applied alone:

- ``dissertation``: bitwise, batches and the random stream after them;
- ``strong`` and its depth and flow steps, on a batch where every optional step is taken by some
  samples and not by others: bitwise but for rgb's blur, a separable convolution for the batch
  where torchvision convolves each sample with the 2-D kernel (float32 rounding, about 1e-7 on
  ``[0, 1]``; ``BLUR_ATOL`` after the ImageNet normalisation); without blur, bitwise;
- windows ``(T, ...)``: one draw per window, shared by its samples, fields in the same order;
- the batched forms alone on ``(B, T, k, *row)`` tensors with ``T > 1``;
- a modality without a batched form (imu, whose bias is drawn on first use, and a plugin):
  applied per sample while the batch is drawn, the random stream as before; a plugin's batched
  form is called once a batch;
- loader workers (``num_workers=1``): the draws and their generators live in the worker.
"""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from egofusion.data.datamodule import EgoMotionDataModule
from egofusion.data.datasets import SequenceWindowDataset
from egofusion.modalities.depth import depth_augmentation, depth_augmentation_batch
from egofusion.modalities.flow import flow_augmentation, flow_augmentation_batch
from egofusion.modalities.rgb import photometric, photometric_batch

CONF = Path(__file__).resolve().parents[1] / "conf"
IMAGES = ("rgb", "flow", "depth")
#: Largest difference rgb's batched blur may make after the ImageNet normalisation (std 0.225):
#: float32 rounding of the 1-D and 2-D convolutions, about 1e-7 on [0, 1], times 1 / 0.225.
BLUR_ATOL = 1e-5


def _arm(name: str) -> dict:
    return yaml.safe_load((CONF / "augment" / f"{name}.yaml").read_text())


def _halves() -> dict:
    """``strong`` with every optional step at p 0.5: a batch mixes taken and not taken."""
    arm = copy.deepcopy(_arm("strong"))
    for step in ("gamma_gain", "grayscale", "invert", "blur", "noise"):
        arm["rgb"][step]["p"] = 0.5
    return arm


def _dm(cache_dir: Path, augment: dict, **kw) -> EgoMotionDataModule:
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
        dm.setup("fit")
    return dm


def _rgb_taken(rgb: list) -> dict[str, list[bool]]:
    """Which of rgb's draws took each optional step."""
    return {
        "gamma_gain": [d.gamma_gain is not None for d in rgb],
        "grayscale": [d.grayscale for d in rgb],
        "invert": [d.invert for d in rgb],
        "blur": [d.blur is not None for d in rgb],  # sigma >= 0.1: a kernel of 3 or more
        "noise": [d.noise is not None for d in rgb],
    }


def _taken(draws: list[dict]) -> dict[str, list[bool]]:
    """Which samples took each optional step of rgb, depth and flow."""
    depth, flow = ([d[m] for d in draws] for m in ("depth", "flow"))
    return {
        **_rgb_taken([d["rgb"] for d in draws]),
        "depth_dropout": [d.dropout is not None for d in depth],
        "depth_noise": [d.noise is not None for d in depth],
        "flow_noise": [d.gen is not None for d in flow],
    }


def _mixed(taken: dict[str, list[bool]], skip: tuple[str, ...] = ()) -> bool:
    return all(0 < sum(v) < len(v) for k, v in taken.items() if k not in skip)


def _mixed_seed(draw, n: int, skip: tuple[str, ...] = ()) -> int:
    """The first seed whose ``n`` draws (``draw()`` each) take every step (but those in
    ``skip``) in some samples and not in others."""
    for seed in range(200):
        torch.manual_seed(seed)
        if _mixed(_taken([draw() for _ in range(n)]), skip):
            return seed
    raise AssertionError("no seed mixes every step")


def _without_blur(arm: dict) -> dict:
    arm = copy.deepcopy(arm)
    del arm["rgb"]["blur"]
    return arm


def _assert_close(got: dict, want: dict, keys, rgb_atol: float) -> None:
    for key in keys:
        atol = rgb_atol if key.startswith("rgb") else 0.0
        if atol == 0.0:
            assert torch.equal(got[key], want[key]), key
        else:
            torch.testing.assert_close(got[key], want[key], rtol=0.0, atol=atol, msg=key)


# --------------------------------------------------------------------------- the draws


def _u(lo: float, hi: float) -> float:
    return float(torch.empty(1).uniform_(lo, hi))


def _seed_of_field() -> int:
    return int(torch.randint(0, 2**62, (1,)))


def _todays_draws(arm: dict) -> dict:
    """One sample's draws of rgb, flow and depth under ``arm``, with the torch RNG calls the
    per-sample closures made (commit 4f34d59), written out: ColorJitter.get_params, then per
    step in order a coin and its uniforms, a field generator's seed last."""
    from torchvision.transforms import ColorJitter

    rgb, depth, flow = arm["rgb"], arm["depth"], arm["flow"]
    cj = ColorJitter(rgb["brightness"], rgb["contrast"], rgb["saturation"])
    order, b, c, s, _ = ColorJitter.get_params(cj.brightness, cj.contrast, cj.saturation, None)
    out = {"order": tuple(order.tolist()), "factors": (b, c, s)}
    for name in ("gamma_gain", "grayscale", "invert", "blur", "noise"):
        step = rgb[name]
        if not bool(torch.rand(1) < step["p"]):
            out[name] = None
        elif name == "gamma_gain":
            gains = tuple(_u(*step["gain"]) for _ in range(3))
            out[name] = (_u(*step["gamma"]), _u(*step["brightness"]), gains)
        elif name == "blur":
            out[name] = _u(*step["sigma"])
        elif name == "noise":
            out[name] = (_u(*step["std"]), _seed_of_field())
        else:
            out[name] = True
    noise = flow["noise"]  # the registry's order: rgb, flow, depth
    out["flow"] = (_u(*noise["std"]), _seed_of_field()) if torch.rand(1) < noise["p"] else None
    taken = {}
    for name, keys in (("dropout", ("share",)), ("noise", ("std", "per_metre"))):
        if bool(torch.rand(1) < depth[name]["p"]):
            taken[name] = [_u(*depth[name][k]) for k in keys]
    out["depth"] = (taken, _seed_of_field() if taken else None)
    return out


def _as_today(draws: dict) -> dict:
    rgb, depth, flow = draws["rgb"], draws["depth"], draws["flow"]
    j = rgb.jitter
    taken = {}
    if depth.dropout is not None:
        taken["dropout"] = [depth.dropout]
    if depth.noise is not None:
        taken["noise"] = list(depth.noise)
    return {
        "order": j.order,
        "factors": (j.brightness, j.contrast, j.saturation),
        "gamma_gain": rgb.gamma_gain,
        "grayscale": rgb.grayscale or None,
        "invert": rgb.invert or None,
        "blur": rgb.blur,
        "noise": None if rgb.noise is None else (rgb.noise[0], rgb.noise[1].initial_seed()),
        "depth": (taken, None if depth.gen is None else depth.gen.initial_seed()),
        "flow": None if flow.gen is None else (flow.std, flow.gen.initial_seed()),
    }


def test_strong_draws_are_the_per_sample_closures_draws(tiny_cache_dir):
    """A seed gives ``strong`` the random parameters it gave before the draws were applied per
    batch, and leaves the torch RNG where it left it."""
    arm = _arm("strong")
    ds = _dm(tiny_cache_dir, arm).train_dataset
    for seed in range(20):
        torch.manual_seed(seed)
        want = [_todays_draws(arm) for _ in range(6)]
        after_want = torch.rand(4)
        torch.manual_seed(seed)
        got = [_as_today(ds.make_photometric()) for _ in range(6)]
        assert got == want, seed
        assert torch.equal(torch.rand(4), after_want)


# --------------------------------------------------------------------------- frame batches


@pytest.mark.parametrize("modalities", [IMAGES, ("rgb",)], ids=lambda m: "+".join(m))
def test_dissertation_batches_are_the_per_sample_ones_bitwise(tiny_cache_dir, modalities):
    ds = _dm(tiny_cache_dir, _arm("dissertation"), modalities=list(modalities)).train_dataset
    keys = (*modalities, "rgb_next") if modalities == ("rgb",) else modalities
    idx = list(range(len(ds)))
    for seed in (0, 1, 42):
        torch.manual_seed(seed)
        batch = ds.__getitems__(idx)
        after_batch = torch.rand(4)
        torch.manual_seed(seed)
        alone = [ds.sample(i, ds.make_photometric()) for i in idx]
        after_alone = torch.rand(4)
        assert torch.equal(after_batch, after_alone), "the random stream moved"
        for got, want in zip(batch, alone, strict=True):
            _assert_close(got, want, (*keys, "target"), rgb_atol=0.0)
            assert (got["sequence"], got["frame"]) == (want["sequence"], want["frame"])


@pytest.mark.parametrize("blur", [True, False], ids=["with_blur", "without_blur"])
def test_strong_batches_equal_per_sample_with_mixed_steps(tiny_cache_dir, blur):
    arm = _halves() if blur else _without_blur(_halves())
    ds = _dm(tiny_cache_dir, arm).train_dataset
    idx = list(range(len(ds)))
    seed = _mixed_seed(ds.make_photometric, len(idx), skip=() if blur else ("blur",))
    torch.manual_seed(seed)
    batch = ds.__getitems__(idx)
    after_batch = torch.rand(4)
    torch.manual_seed(seed)
    alone = [ds.sample(i, ds.make_photometric()) for i in idx]
    after_alone = torch.rand(4)
    assert torch.equal(after_batch, after_alone)
    for got, want in zip(batch, alone, strict=True):
        _assert_close(got, want, (*IMAGES, "target"), rgb_atol=BLUR_ATOL if blur else 0.0)
    # The augmentation did something: the batch is not the unaugmented one.
    plain = _dm(tiny_cache_dir, _arm("none")).train_dataset.__getitems__(idx)
    for m in IMAGES:
        assert any(not torch.equal(a[m], b[m]) for a, b in zip(batch, plain, strict=True)), m


def test_the_training_loader_serves_the_batched_path(tiny_cache_dir):
    dm = _dm(tiny_cache_dir, _halves())
    ds = dm.train_dataset
    torch.manual_seed(5)
    got = next(iter(dm.train_dataloader()))  # shuffled by the loader's own generator
    pairs = zip(got["sequence"], got["frame"], strict=True)
    order = [ds.indices.index((s, int(t))) for s, t in pairs]
    torch.manual_seed(5)
    want = [ds.sample(i, ds.make_photometric()) for i in order]
    for m in IMAGES:
        stacked = torch.stack([w[m] for w in want])
        atol = BLUR_ATOL if m == "rgb" else 0.0
        torch.testing.assert_close(got[m], stacked, rtol=0.0, atol=atol)


# --------------------------------------------------------------------------- windows


@pytest.mark.parametrize("arm", ["dissertation", "halves"])
def test_window_batches_share_one_draw_and_equal_per_sample(tiny_cache_dir, arm):
    fd = _dm(tiny_cache_dir, _halves() if arm == "halves" else _arm(arm)).train_dataset
    windows = SequenceWindowDataset(fd, window=3)
    idx = list(range(len(windows)))
    assert len(idx) >= 2
    seed = _mixed_seed(fd.make_photometric, len(idx)) if arm == "halves" else 3
    torch.manual_seed(seed)
    batch = windows.__getitems__(idx)
    after_batch = torch.rand(4)
    torch.manual_seed(seed)
    alone = []
    for i in idx:
        draws = fd.make_photometric()  # one draw a window, applied to each of its samples
        samples = [fd.sample(k, draws) for k in windows.windows[i]]
        alone.append({m: torch.stack([s[m] for s in samples]) for m in (*IMAGES, "target")})
    assert torch.equal(after_batch, torch.rand(4)), "the random stream moved"
    atol = BLUR_ATOL if arm == "halves" else 0.0
    for got, want in zip(batch, alone, strict=True):
        assert got["rgb"].shape[0] == 3
        _assert_close(got, want, (*IMAGES, "target"), rgb_atol=atol)


# --------------------------------------------------------------------------- the batched forms


def _draw_pairs(factory, params, seed: int, n: int):
    """Two identical lists of ``n`` draws (the same seed): one to apply alone, one batched."""
    return _seeded(factory, params, seed, n), _seeded(factory, params, seed, n)


def _alone(draws, x):
    """``draws[b](x[b, t])`` for every b and t = 0 .. T-1 in turn, stacked."""
    return torch.stack(
        [torch.stack([d(x[b, t]) for t in range(x.shape[1])]) for b, d in enumerate(draws)]
    )


def test_photometric_batch_equals_each_draw_alone_over_windows():
    g = torch.Generator().manual_seed(0)
    x = torch.rand((6, 2, 2, 3, 27, 144), generator=g)  # (B, T, k, 3, h, w) in [0, 1]
    params = _halves()["rgb"]
    seed = next(s for s in range(200) if _mixed(_rgb_taken(_seeded(photometric, params, s, 6))))
    alone, batched = _draw_pairs(photometric, params, seed, 6)
    torch.testing.assert_close(
        photometric_batch(batched, x), _alone(alone, x), rtol=0.0, atol=BLUR_ATOL * 0.225
    )
    no_blur = _without_blur({"rgb": params})["rgb"]
    alone, batched = _draw_pairs(photometric, no_blur, seed, 6)
    assert torch.equal(photometric_batch(batched, x), _alone(alone, x))
    before = x.clone()
    photometric_batch(batched, x)
    assert torch.equal(x, before), "the batched form wrote into its input"
    # Every sample grey (torchvision expands the grey plane), then steps on some of them.
    grey = {"grayscale": {"p": 1.0}, "invert": {"p": 0.5}, "noise": {"p": 0.5, "std": [0, 0.1]}}
    for seed in range(4):
        alone, batched = _draw_pairs(photometric, grey, seed, 6)
        assert torch.equal(photometric_batch(batched, x), _alone(alone, x))


def _seeded(factory, params, seed: int, n: int) -> list:
    torch.manual_seed(seed)
    return [factory(params) for _ in range(n)]


def test_depth_and_flow_batches_equal_each_draw_alone_over_windows():
    g = torch.Generator().manual_seed(1)
    d = 1.0 + torch.rand((8, 2, 1, 1, 27, 144), generator=g) * 79.0  # metres
    d[torch.rand(d.shape, generator=g) < 0.9] = 0.0  # sparse, as projected LiDAR
    f = torch.randn((8, 2, 1, 2, 27, 144), generator=g)  # pixels
    arm = _arm("strong")
    for seed in range(3):
        alone, batched = _draw_pairs(depth_augmentation, arm["depth"], seed, 8)
        assert {(a.dropout is None, a.noise is None) for a in alone} != {(True, True)}
        assert torch.equal(depth_augmentation_batch(batched, d), _alone(alone, d))
        alone, batched = _draw_pairs(flow_augmentation, arm["flow"], seed, 8)
        assert torch.equal(flow_augmentation_batch(batched, f), _alone(alone, f))
    # Nothing drawn (the {} defaults): the input back, and no random number spent.
    state = torch.get_rng_state()
    assert torch.equal(depth_augmentation_batch([depth_augmentation({})] * 2, d[:2]), d[:2])
    assert torch.equal(flow_augmentation_batch([flow_augmentation({})] * 2, f[:2]), f[:2])
    assert torch.equal(state, torch.get_rng_state())


# --------------------------------------------------------------------------- without a batched form


def test_imu_is_applied_per_sample_and_keeps_its_place_in_the_stream(tiny_cache_dir):
    ds = _dm(tiny_cache_dir, _halves(), modalities=[*IMAGES, "imu"]).train_dataset
    assert "imu" not in ds._batched  # its draw is made on first use: per sample
    idx = list(range(len(ds)))
    torch.manual_seed(11)
    batch = ds.__getitems__(idx)
    after_batch = torch.rand(4)
    torch.manual_seed(11)
    alone = [ds.sample(i, ds.make_photometric()) for i in idx]
    assert torch.equal(after_batch, torch.rand(4))
    for got, want in zip(batch, alone, strict=True):
        _assert_close(got, want, (*IMAGES, "imu"), rgb_atol=BLUR_ATOL)


def test_a_plugin_without_a_batched_form_is_applied_per_sample(tmp_path):
    """A plugin whose draw is eager (a gain) and lazy (an offset drawn on first use) and has
    no batched form, beside one with a batched form: the batch equals the per-sample path, the
    stream after it too, and the batched form runs once a batch."""
    from egofusion.data.cache import PrepConfig, build_sequence_cache
    from egofusion.data.datasets import FrameDataset
    from egofusion.modalities import Modality, register_modality, unregister_modality
    from egofusion.testing.kitti_fixture import write_kitti_sequence

    def compute(frames, t):  # (T=4, C=1): mean grey of four column bands of frame t
        rgb, _ = frames.image(t)
        bands = np.array_split(rgb.mean(axis=(0, 1)), 4)
        return np.array([[b.mean()] for b in bands], dtype=np.float32), None

    def gain_and_offset(params):
        gain = 1.0 + float(torch.rand(()))  # eager: drawn with the sample
        offset = []

        def apply(x):  # lazy: drawn on first use
            if not offset:
                offset.append(float(torch.rand(())))
            return x * gain + offset[0]

        return apply

    calls = []

    def scale(params):
        return _Scale(float(torch.rand(())))

    def scale_batch(draws, x):  # (B, T, k, 4, 1)
        calls.append(tuple(x.shape))
        return x * torch.tensor([d.factor for d in draws]).view(-1, *(1,) * (x.ndim - 1))

    def declare(name, **kw):
        return Modality(
            name=name,
            channels=1,
            kind="sequence",
            length=4,
            compute=compute,
            key={"version": 1},
            dtype="float32",
            normalizer=lambda stats, **o: lambda x: x - 0.5,
            encoder_family="cnn1d",
            encoder="cnn1d_tiny",
            **kw,
        )

    register_modality(declare("toy_alone", augmentation=gain_and_offset))
    register_modality(declare("toy_batched", augmentation=scale, augmentation_batch=scale_batch))
    try:
        root = tmp_path / "kitti"
        write_kitti_sequence(root, "00", n_frames=5, size=(155, 47), scale=0.125)
        prep = PrepConfig(flow=False, depth=False, extra=("toy_alone", "toy_batched"))
        entry = build_sequence_cache(root, "00", tmp_path / "cache", prep, progress=False)
        ds = FrameDataset(
            {"00": entry},
            [("00", t) for t in range(4)],
            modalities=["rgb", "toy_alone", "toy_batched"],
            augment=True,
        )
        torch.manual_seed(0)
        batch = ds.__getitems__([0, 1, 2, 3])
        after_batch = torch.rand(4)
        assert len(calls) == 1 and calls[0][:3] == (4, 1, 1)
        torch.manual_seed(0)
        alone = [ds.sample(i, ds.make_photometric()) for i in range(4)]
        assert torch.equal(after_batch, torch.rand(4))
        for got, want in zip(batch, alone, strict=True):
            for m in ("rgb", "toy_alone", "toy_batched"):
                torch.testing.assert_close(got[m], want[m], rtol=1e-6, atol=1e-6)
    finally:
        unregister_modality("toy_alone")
        unregister_modality("toy_batched")


class _Scale:
    """A plugin's per-sample draw: a factor, which its batched form reads."""

    def __init__(self, factor: float) -> None:
        self.factor = factor

    def __call__(self, x):
        return x * self.factor


def test_a_batched_form_needs_the_per_sample_one():
    from egofusion.modalities import Modality

    with pytest.raises(ValueError, match="augmentation_batch"):
        Modality(
            name="toy_bad",
            channels=1,
            compute=lambda frames, t: (None, None),
            augmentation_batch=lambda draws, x: x,
        )


# --------------------------------------------------------------------------- loader workers


@pytest.mark.e2e
def test_batches_from_a_loader_worker(tiny_cache_dir):
    dm = _dm(tiny_cache_dir, _arm("strong"))
    dm.num_workers = 1
    batch = next(iter(dm.train_dataloader()))
    assert batch["rgb"].shape == (4, 3, 27, 144) and torch.isfinite(batch["rgb"]).all()
    assert batch["depth"].shape == (4, 1, 27, 144) and torch.isfinite(batch["flow"]).all()
