"""Where the data module's sequences live: the KITTI root, or the synthetic world(s) it names.

``data.world`` picks the synthetic world trained on and ``data.test_world`` the one tested on
(:data:`~egofusion.data.arguments.SYNTHETIC_WORLDS`); each is generated under ``cache_dir`` on
first use (:func:`egofusion.data.synth.ensure_world`). KITTI has one root for both.
"""

from __future__ import annotations

from pathlib import Path

from egofusion.data.arguments import check_kitti_root

__all__ = ["shares_root", "world_root"]


def shares_root(source: str, world: str, test_world: str) -> bool:
    """Whether the test sequences come from the training root (KITTI, or one synthetic world)."""
    return source != "synthetic" or test_world == world


def world_root(
    *,
    source: str,
    root: str | None,
    preset: str | None,
    synth_seed: int,
    world: str,
    cache_dir: str,
    progress: bool,
) -> Path:
    """The KITTI-layout root of ``world``: the synthetic world of ``preset`` and ``synth_seed``
    (``"randomized"``: the randomized look) under ``cache_dir``, generated if missing; or,
    for ``source="kitti"``, ``root`` (checked again: it may have changed since construction)."""
    if source == "synthetic":
        from egofusion.data.synth import ensure_world

        return Path(
            ensure_world(
                cache_dir, preset, synth_seed, progress=progress, randomize=world == "randomized"
            )
        )
    check_kitti_root(root)
    return Path(root).expanduser()  # type: ignore[arg-type]
