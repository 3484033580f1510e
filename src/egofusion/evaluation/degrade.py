"""Evaluation-time degradations of the inputs: the analogue of the dissertation's Table 4.3.

The test sequences are re-evaluated with one input degraded at a time (ch. 4): brightness /
contrast changes, Gaussian noise and blur on the RGB images, Gaussian noise on the LiDAR depth.
Images are degraded *before* optical flow is computed, so the caller recomputes flow from the
degraded pair; scans are degraded before they are projected to depth.

The degradations themselves (definitions, seeding, clipping) live in
:mod:`egofusion.data.degradation`, where the cache applies them; this module re-exports them
and adds the parser of the ``degrade=[...]`` option.
"""

from __future__ import annotations

from collections.abc import Sequence

# The dataclass and its tables live in the data layer (PrepConfig carries a Degradation);
# this module re-exports them so evaluation code and users keep one import path.
from egofusion.data.degradation import (
    DEFAULT_STRENGTHS,
    DEPTH_KINDS,
    IMAGE_KINDS,
    KINDS,
    Degradation,
    DegradationKind,
)

__all__ = [
    "DegradationKind",
    "KINDS",
    "IMAGE_KINDS",
    "DEPTH_KINDS",
    "DEFAULT_STRENGTHS",
    "Degradation",
    "parse_degradations",
]


def parse_degradations(
    names: Sequence[str],
    strengths: dict[str, float] | None = None,
    seed: int = 0,
    scales: Sequence[float] = (1.0,),
) -> list[Degradation]:
    """Degradations for ``names`` (in order), at ``strengths[name]`` or :data:`DEFAULT_STRENGTHS`,
    each at every factor of ``scales`` (``(1, 2)``: the dissertation's strengths and twice them;
    a brightness/contrast factor ``1 + s`` scales to ``1 + 2 s``).

    Unknown names, or unknown keys in ``strengths``, raise ``ValueError`` listing the valid ones.
    """
    if isinstance(names, str):
        names = [names]
    strengths = dict(strengths or {})
    bad = [n for n in list(names) + list(strengths) if n not in KINDS]
    if bad:
        raise ValueError(
            f"unknown degradation(s) {', '.join(map(repr, bad))}; valid: {', '.join(KINDS)}"
        )
    scales = [float(k) for k in ([scales] if isinstance(scales, int | float) else scales)]
    if not scales or any(not k > 0 for k in scales):
        raise ValueError(f"degrade_scales={scales}: expected one or more factors > 0")
    return [
        Degradation(kind=n, strength=k * float(strengths.get(n, DEFAULT_STRENGTHS[n])), seed=seed)
        for k in scales
        for n in names
    ]
