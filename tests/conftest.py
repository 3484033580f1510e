"""Shared fixtures. Tests build their own small data on disk; nothing is downloaded."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Keep torch to the cores CI has and make runs reproducible.
os.environ.setdefault("OMP_NUM_THREADS", "2")


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory) -> Path:
    """The tiny synthetic KITTI world (sequences 00, 01, 03, 09, 10), generated once per session."""
    from egofusion.data.synth import generate_world

    return generate_world(
        tmp_path_factory.mktemp("tiny_world"), preset="tiny", seed=0, progress=False
    )


@pytest.fixture(scope="session")
def tiny_cache_dir(tmp_path_factory, tiny_world) -> Path:
    """A cache folder whose ``synthetic/tiny-seed0`` is the tiny world (so nothing regenerates)."""
    cache = tmp_path_factory.mktemp("egofusion_cache")
    (cache / "synthetic").mkdir()
    (cache / "synthetic" / "tiny-seed0").symlink_to(tiny_world, target_is_directory=True)
    return cache
