"""The randomized world (synth/randomize.py, issue 23 item 3): per-sequence looks drawn from
their own stream, byte-deterministic in the seed, recorded in the manifest; the default world
untouched; its own folder and caches; ``data.world=randomized`` trains, and tests on the
default world's sequences unless ``data.test_world`` says otherwise."""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from egofusion.data.synth import build_sequence, generate_world, is_complete, world_dir
from egofusion.data.synth import randomize as rz
from egofusion.data.synth import world as synth_world
from egofusion.data.synth.textures import Material

# sha256 of the uint8 pixels of frame 0 of the default tiny world's sequence 00 (seed 0), by
# SYNTH_VERSION, recorded from the code before the randomized world existed (commit fc24198).
# A deliberate change of the default world bumps SYNTH_VERSION: record its new hash here.
# Float bytes depend on the numpy and Embree builds: under other versions than these the
# comparison is skipped (as in test_modality_golden).
DEFAULT_FRAME0_SHA256 = {
    4: "7e887197ecfdde6b1c50e4df23f6dd65959a8df875512b752d231f19d0a47ac1",
    5: "7e887197ecfdde6b1c50e4df23f6dd65959a8df875512b752d231f19d0a47ac1",  # + IMU files only
}
RECORDED_WITH = {"numpy": "2.4.6", "embreex": "4.4.0.post1", "trimesh": "5.2.5"}


def _files(root: Path) -> dict[str, bytes]:
    """Every file of a world but its wall-clock timings, by relative path."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "synth_timings.json"
    }


def _in_range(name: str, value: float) -> bool:
    lo, hi, _ = rz.RANGES[name]
    return lo <= value <= hi


# ------------------------------------------------------------------------------- the draw


def test_sequences_get_different_looks_within_the_ranges():
    looks = {s: rz.draw_appearance(0, s) for s in ("00", "01", "09", "10")}
    assert len({json.dumps(v.as_dict(), sort_keys=True) for v in looks.values()}) == 4
    assert rz.draw_appearance(0, "09") == looks["09"]  # the same stream, the same draw
    assert rz.draw_appearance(1, "09") != looks["09"]  # another seed, another world
    for look in looks.values():
        d = look.as_dict()
        for name in rz.RANGES:
            if name in d:
                assert _in_range(name, d[name]), (name, d[name])
        assert set(look.tints) == {m.name for m in Material}
        for h, s, v in look.tints.values():
            assert _in_range("hue_deg", h) and _in_range("saturation", s)
            assert _in_range("value", v)
        # Koschmieder: exp(-k * 50 m) keeps 1 - loss of the contrast.
        assert math.exp(-look.haze * 50.0) == pytest.approx(1.0 - look.haze_loss_50m)


def test_tint_colors():
    rng = np.random.default_rng(0)
    c = rng.random((200, 3))
    np.testing.assert_allclose(rz.tint_colors(c, 0.0, 1.0, 1.0), c, atol=1e-12)
    np.testing.assert_allclose(rz.tint_colors(c, 360.0, 1.0, 1.0), c, atol=1e-12)
    red = rz.tint_colors(np.array([[0.8, 0.1, 0.1]]), 120.0, 1.0, 1.0)
    np.testing.assert_allclose(red, [[0.1, 0.8, 0.1]], atol=1e-12)  # red -> green
    grey = np.array([[0.4, 0.4, 0.4]])
    np.testing.assert_allclose(rz.tint_colors(grey, 77.0, 1.5, 1.0), grey, atol=1e-12)
    out = rz.tint_colors(c, 33.0, 1.5, 1.3)
    assert np.isfinite(out).all() and out.min() >= 0.0 and out.max() <= 1.0


def test_bad_world_name_is_a_clear_error():
    assert rz.randomized_world("randomized") and not rz.randomized_world("default")
    with pytest.raises(
        ValueError, match="unknown synthetic world 'randomised'.*default, randomized"
    ):
        rz.randomized_world("randomised")


# ------------------------------------------------------------------------------- the world


def test_default_world_is_unchanged():
    """The default world's pixels are those of the code before the randomized world."""
    from importlib.metadata import version

    want = DEFAULT_FRAME0_SHA256.get(synth_world.SYNTH_VERSION)
    if want is None:
        pytest.skip(f"no recorded hash for SYNTH_VERSION {synth_world.SYNTH_VERSION}")
    have = {p: version(p) for p in RECORDED_WITH}
    if have != RECORDED_WITH:
        pytest.skip(f"hash recorded with {RECORDED_WITH}, running {have}")
    w = build_sequence("00", "tiny", 0)
    assert w.appearance is None
    image, _ = w.renderer.render_camera(0)
    got = hashlib.sha256(image.tobytes()).hexdigest()
    assert got == want, (
        "frame 0 of the default tiny world changed; if on purpose, bump SYNTH_VERSION "
        f"(world.py) and record {got} in DEFAULT_FRAME0_SHA256"
    )


def test_randomized_world_is_deterministic_recorded_and_its_own(tmp_path):
    from egofusion.data.synth.cli import main

    a = generate_world(
        tmp_path / "a", "tiny", 0, ["00", "09"], progress=False, randomize=True, workers=2
    )
    # The command line (one process) writes the same world, byte for byte.
    assert main(["--preset", "tiny", "--out", str(tmp_path / "b"), "--sequences", "00,09",
                 "--no-progress", "--randomize"]) == 0  # fmt: skip
    fa, fb = _files(a), _files(tmp_path / "b")
    assert fa.keys() == fb.keys() and all(fa[k] == fb[k] for k in fa)
    manifest = json.loads((a / synth_world.MANIFEST).read_text())
    assert manifest["world"] == "randomized"
    for s in ("00", "09"):
        want = rz.draw_appearance(0, s).as_dict()
        assert manifest["appearance"][s] == want
        assert json.loads((a / "sequences" / s / synth_world.APPEARANCE).read_text()) == want
    # Same geometry, other pixels: poses, calibration and times are the default world's.
    d = generate_world(tmp_path / "d", "tiny", 0, ["00", "09"], progress=False)
    fd = _files(d)
    for k in fd:
        if k.endswith((".txt",)):
            assert fd[k] == fa[k], k
    images = [k for k in fd if k.endswith(".png")]
    assert sum(fd[k] != fa[k] for k in images) == len(images)
    assert not any(k.endswith(synth_world.APPEARANCE) for k in fd)
    # Each world is complete only as itself.
    assert is_complete(a, "tiny", 0, ["00", "09"], randomize=True)
    assert not is_complete(a, "tiny", 0, ["00", "09"])
    assert is_complete(d, "tiny", 0, ["00", "09"])
    assert not is_complete(d, "tiny", 0, ["00", "09"], randomize=True)


def test_folder_names_differ(tmp_path):
    default, rand = world_dir(tmp_path, "tiny", 0), world_dir(tmp_path, "tiny", 0, randomize=True)
    assert default.name == "tiny-seed0" and rand.name == "tiny-seed0-randomized"
    assert (
        world_dir(tmp_path, "tiny", 0, "none", randomize=True).name == "tiny-seed0-none-randomized"
    )


def _extreme(low: bool) -> rz.Appearance:
    """Every range at its low (dark, hazeless...) or high end."""
    pick = 0 if low else 1
    scalars = {n: rz.RANGES[n][pick] for n in rz._SCALARS}
    if low:
        scalars["haze_loss_50m"] = rz.RANGES["haze_loss_50m"][1]  # darkest and haziest
    tint = tuple(rz.RANGES[k][pick] for k in ("hue_deg", "saturation", "value"))
    return rz.Appearance(**scalars, tints={m.name: tint for m in Material})


@pytest.mark.parametrize("low", [True, False], ids=["dark-hazy", "bright"])
def test_extreme_looks_render_valid_frames(monkeypatch, low):
    """At the ends of every range the camera still sees a scene: finite radiance, not all black
    or all white, and structure (no flat frame)."""
    look = _extreme(low)
    monkeypatch.setattr(synth_world, "draw_appearance", lambda seed, seq: look)
    w = build_sequence("00", "tiny", 0, randomize=True)
    assert w.appearance == look and w.renderer.haze == pytest.approx(look.haze)
    light = w.scene.lighting
    assert math.degrees(math.asin(light.sun_dir @ light.up)) == pytest.approx(
        look.sun_elevation_deg
    )
    assert np.isfinite(w.scene.attrs.color).all()
    image, _ = w.renderer.render_camera(0)
    mean = float(image.mean())
    assert 15.0 < mean < 240.0, mean
    assert float(image.std()) > 8.0
    assert (image.max(axis=2) > 0).mean() > 0.99  # hardly a black pixel


def test_sampled_looks_render_valid_frames():
    for seed, seq in ((0, "01"), (3, "10"), (7, "09")):
        w = build_sequence(seq, "tiny", seed, randomize=True)
        image, _ = w.renderer.render_camera(0)
        assert 15.0 < float(image.mean()) < 240.0 and float(image.std()) > 8.0, (seed, seq)


def test_camera_gain_and_exposure_target_reach_the_sensor():
    look = rz.draw_appearance(0, "00")
    w = build_sequence("00", "tiny", 0, randomize=True)
    cam = w.renderer.noise.camera
    assert cam.gain == look.camera_gain and cam.ae_target == look.ae_target
    # Without a camera model nothing is there to act on; the rest still applies.
    w0 = build_sequence("00", "tiny", 0, sensor_noise="none", randomize=True)
    assert w0.renderer.noise.camera is None and w0.renderer.haze == pytest.approx(look.haze)


def test_gain_scales_the_read_out():
    from egofusion.data.synth import sensors as sn

    cam = sn.CameraNoise(shot_noise=False, read_noise_e=0.0)
    radiance = np.full((4, 4, 3), 0.2)
    exp = sn.Exposure(cam.exposure_ref_s, 1.0)
    base = sn.expose(cam, radiance, exp, 1.0, np.random.default_rng(0))
    doubled = sn.expose(replace(cam, gain=2.0), radiance, exp, 1.0, np.random.default_rng(0))
    np.testing.assert_allclose(doubled, 2.0 * base)


# ------------------------------------------------------------------------------- the data module


@pytest.fixture(scope="module")
def two_worlds(tmp_path_factory, tiny_world) -> Path:
    """A cache folder with the default tiny world (the session's) and the randomized one."""
    cache = tmp_path_factory.mktemp("worlds_cache")
    (cache / "synthetic").mkdir()
    (cache / "synthetic" / "tiny-seed0").symlink_to(tiny_world, target_is_directory=True)
    generate_world(world_dir(cache, "tiny", 0, randomize=True), "tiny", 0, progress=False,
                   randomize=True)  # fmt: skip
    return cache


def _compose(overrides: list[str], out: Path):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    GlobalHydra.instance().clear()
    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(out)
    HydraConfig.instance().set_config(cfg)
    return cfg


def _tiny(cache: Path, *extra: str) -> list[str]:
    return [
        "data.preset=tiny", f"data.cache_dir={cache}", "data.batch_size=4", "data.num_workers=0",
        "+data.progress=false", "encoder=test_tiny", "data.modalities=[rgb,flow]", *extra,
    ]  # fmt: skip


@pytest.mark.e2e
def test_randomized_world_trains_and_tests_on_the_default_world(two_worlds, tmp_path):
    import lightning.pytorch as pl
    import torch

    from egofusion.pipeline import build_datamodule, build_module

    cfg = _compose(_tiny(two_worlds, "data.world=randomized"), tmp_path)
    assert cfg.data.world == "randomized" and cfg.data.test_world == "default"
    dm = build_datamodule(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # sequences absent from tiny
        dm.prepare_data()
        dm.setup()
    assert dm.dataset_root.name == "tiny-seed0-randomized"
    assert dm.test_root.name == "tiny-seed0"
    assert "synthetic:tiny world=randomized test_world=default" in dm.describe()
    for s in dm.train_sequences:
        assert Path(dm.entries[s].path).parent == two_worlds / "prep"
    # Each sequence's cache comes from its own world: training from the randomized one, tests
    # from the default one (the tiny world's own caches are those of the default world).
    default_dm = build_datamodule(_compose(_tiny(two_worlds), tmp_path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        default_dm.prepare_data()
    for s in dm.train_sequences:
        assert dm.entries[s].path != default_dm.entries[s].path, s
    for s in dm.test_sequences:
        assert dm.entries[s].path == default_dm.entries[s].path, s
    pl.seed_everything(0, workers=True)
    module = build_module(cfg)
    torch.set_num_threads(1)
    trainer = pl.Trainer(
        accelerator="cpu", devices=1, max_steps=2, limit_train_batches=2, limit_val_batches=1,
        logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, num_sanity_val_steps=0,
    )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        trainer.fit(module, datamodule=dm)
        assert trainer.global_step == 2
        assert math.isfinite(float(trainer.callback_metrics["train/loss_epoch"]))
        trainer.test(module, datamodule=dm, verbose=False)  # on the default world's 09, 10
    preds = module.test_predictions()
    assert sorted(preds) == sorted(dm.test_sequences) == ["09", "10"]
    assert all(np.isfinite(p).all() for p in preds.values())
    # The run's data digest covers each world's own files.
    from egofusion.pipeline.summary import run_provenance
    from egofusion.provenance import content_digest

    digest = run_provenance(cfg, dm, 0.0)["data_digest"]
    assert digest["worlds"]["test"] == content_digest(dm.test_root, dm.test_sequences)
    assert digest["worlds"]["train"]["sequences"] == sorted(dm.train_sequences)


def test_test_world_choices(two_worlds, tmp_path):
    from egofusion.data.datamodule import SYNTHETIC_WORLDS, EgoMotionDataModule

    assert SYNTHETIC_WORLDS == rz.WORLDS
    kw = dict(preset="tiny", cache_dir=str(two_worlds), progress=False, num_workers=0)
    manifest = world_dir(two_worlds, "tiny", 0, randomize=True) / synth_world.MANIFEST
    stamp = manifest.stat().st_mtime_ns
    same = EgoMotionDataModule(world="randomized", test_world=None, **kw)
    assert same.test_world == "randomized" and same.test_root == same.dataset_root
    assert same.dataset_root.name == "tiny-seed0-randomized"
    assert manifest.stat().st_mtime_ns == stamp  # the complete world is reused, not rebuilt
    plain = EgoMotionDataModule(**kw)
    assert plain.test_root == plain.dataset_root and plain.dataset_root.name == "tiny-seed0"


def test_bad_data_world_is_a_clear_error(tmp_path):
    from egofusion.data.datamodule import EgoMotionDataModule

    with pytest.raises(ValueError, match=r"data.world='randomised': expected one of default, rand"):
        EgoMotionDataModule(preset="tiny", cache_dir=str(tmp_path), world="randomised")
    with pytest.raises(ValueError, match=r"data.test_world='kitti'"):
        EgoMotionDataModule(preset="tiny", cache_dir=str(tmp_path), test_world="kitti")
    assert not (tmp_path / "synthetic").exists()  # refused before any world was generated


def test_cache_keys_differ_between_worlds(two_worlds):
    from egofusion.data.cache_key import cache_key
    from egofusion.data.frames import PrepConfig
    from egofusion.data.kitti import open_sequence

    cfg = PrepConfig(flow=False, depth=False)
    keys = {
        cache_key(open_sequence(world_dir(two_worlds, "tiny", 0, randomize=r), "00"), cfg)
        for r in (False, True)
    }
    assert len(keys) == 2
