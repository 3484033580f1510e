"""Eval-time degradations (Table 4.3 analogue): definitions, determinism, identities."""

from __future__ import annotations

import numpy as np
import pytest

from egofusion.evaluation.degrade import (
    DEFAULT_STRENGTHS,
    KINDS,
    Degradation,
    parse_degradations,
)


@pytest.fixture(scope="module")
def img() -> np.ndarray:
    """(48, 64, 3) uint8 with edges and mid-range values (no clipping at small changes)."""
    rng = np.random.default_rng(1)
    base = rng.integers(60, 190, size=(6, 8, 3)).astype(np.uint8)
    return np.kron(base, np.ones((8, 8, 1), np.uint8))


@pytest.fixture(scope="module")
def scan() -> np.ndarray:
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(20_000, 3))
    xyz *= rng.uniform(5.0, 50.0, size=(20_000, 1)) / np.linalg.norm(xyz, axis=1, keepdims=True)
    return np.c_[xyz, rng.uniform(0, 1, 20_000)].astype(np.float32)


def _gradient_energy(x: np.ndarray) -> float:
    x = x.astype(np.float64)
    return float((np.diff(x, axis=0) ** 2).sum() + (np.diff(x, axis=1) ** 2).sum())


def test_brightness_and_contrast_definitions(img):
    out = Degradation("brightness", 0.2).apply_image(img, 0)
    np.testing.assert_allclose(out, np.clip(np.rint(img * 1.2), 0, 255), atol=1)
    low = Degradation("contrast", -0.5).apply_image(img, 0)
    assert low.std() == pytest.approx(0.5 * img.std(), rel=0.02)
    assert low.mean() == pytest.approx(img.mean(), abs=3)
    both = Degradation("brightness_contrast", 0.3).apply_image(img, 0)
    assert both.dtype == np.uint8 and both.shape == img.shape
    assert both.mean() > img.mean() and both.std() > img.std()
    np.testing.assert_array_equal(Degradation("brightness", 0.0).apply_image(img, 3), img)


def test_noise_std_and_determinism(img):
    d = Degradation("noise", 0.05, seed=7)
    a = d.apply_image(img, 4)
    diff = a.astype(np.float64) - img
    assert diff.std() == pytest.approx(0.05 * 255, rel=0.05)
    assert abs(diff.mean()) < 0.5
    # Frame t is the same whenever it is drawn: first or second image of a pair, any order.
    np.testing.assert_array_equal(d.apply_image(img, 4), a)
    d.apply_image(img, 5)
    np.testing.assert_array_equal(Degradation("noise", 0.05, seed=7).apply_image(img, 4), a)
    assert not np.array_equal(d.apply_image(img, 5), a)
    assert not np.array_equal(Degradation("noise", 0.05, seed=8).apply_image(img, 4), a)


def test_blur_reduces_gradient_energy(img):
    out = Degradation("blur", 1.5).apply_image(img, 0)
    assert out.shape == img.shape and out.dtype == np.uint8
    assert _gradient_energy(out) < 0.6 * _gradient_energy(img)
    assert _gradient_energy(Degradation("blur", 3.0).apply_image(img, 0)) < _gradient_energy(out)
    np.testing.assert_array_equal(Degradation("blur", 0.0).apply_image(img, 0), img)


def test_identities_per_modality(img, scan):
    d = Degradation("depth_noise", 0.1)
    assert d.affects_depth and not d.affects_images
    assert d.apply_image(img, 0) is img
    for kind in ("brightness", "contrast", "brightness_contrast", "noise", "blur"):
        g = Degradation(kind, DEFAULT_STRENGTHS[kind])
        assert g.affects_images and not g.affects_depth
        assert g.apply_scan(scan, 0) is scan
        assert not np.array_equal(g.apply_image(img, 0), img)


def test_depth_noise_is_range_noise(scan):
    d = Degradation("depth_noise", 0.1, seed=3)
    out = d.apply_scan(scan, 9)
    assert out.shape == scan.shape and out.dtype == scan.dtype
    np.testing.assert_array_equal(out[:, 3], scan[:, 3])  # reflectance kept
    r0 = np.linalg.norm(scan[:, :3].astype(np.float64), axis=1)
    r1 = np.linalg.norm(out[:, :3].astype(np.float64), axis=1)
    assert (r1 - r0).std() == pytest.approx(0.1, rel=0.05)
    # Along the ray: directions unchanged.
    cos = np.sum(scan[:, :3] * out[:, :3], axis=1) / (r0 * r1)
    assert np.all(cos > 1 - 1e-6)
    np.testing.assert_array_equal(d.apply_scan(scan, 9), out)
    assert not np.array_equal(d.apply_scan(scan, 10), out)
    assert not np.shares_memory(out, scan)
    xyz_only = d.apply_scan(scan[:, :3], 9)
    np.testing.assert_allclose(xyz_only, out[:, :3], atol=1e-5)


def test_key_is_stable():
    assert Degradation("blur", 1.5).key == "blur-1.5-s0"
    assert Degradation("depth_noise", 0.1, seed=2).key == "depth_noise-0.1-s2"
    assert Degradation("noise", 0.05).key != Degradation("noise", 0.06).key
    assert len({Degradation(k, DEFAULT_STRENGTHS[k]).key for k in KINDS}) == len(KINDS)


def test_parse_degradations_defaults_overrides_and_errors():
    ds = parse_degradations(["blur", "depth_noise"])
    assert [(d.kind, d.strength, d.seed) for d in ds] == [("blur", 1.5, 0), ("depth_noise", 0.1, 0)]
    ds = parse_degradations(["noise"], {"noise": 0.1}, seed=4)
    assert ds == [Degradation("noise", 0.1, seed=4)]
    assert parse_degradations([]) == []
    with pytest.raises(ValueError, match="valid: brightness, contrast"):
        parse_degradations(["fog"])
    with pytest.raises(ValueError, match="'fog'"):
        parse_degradations(["blur"], {"fog": 1.0})


def test_parse_degradations_at_multiples_of_their_strength():
    """degrade_scales=[1,2]: the dissertation's strengths, then twice them (one pass, one table)."""
    ds = parse_degradations(["brightness_contrast", "blur"], {"blur": 1.0}, scales=[1, 2])
    assert [(d.kind, d.strength) for d in ds] == [
        ("brightness_contrast", 0.3), ("blur", 1.0), ("brightness_contrast", 0.6), ("blur", 2.0)
    ]  # fmt: skip
    assert len({d.key for d in ds}) == 4  # each its own cache and table row
    with pytest.raises(ValueError, match="factors > 0"):
        parse_degradations(["blur"], scales=[0])


def test_invalid_degradations():
    with pytest.raises(ValueError, match="valid"):
        Degradation("fog", 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=">= 0"):
        Degradation("blur", -1.0)
    with pytest.raises(ValueError, match="> -1"):
        Degradation("brightness", -1.0)
    with pytest.raises(ValueError, match="uint8"):
        Degradation("blur", 1.0).apply_image(np.zeros((4, 4, 3), np.float32), 0)
    with pytest.raises(ValueError, match="frame_index"):
        Degradation("noise", 0.1).apply_image(np.zeros((4, 4, 3), np.uint8), -1)
