"""Materials and solid textures of the synthetic world, evaluated at ray hit points.

Textures are 3D procedural (multi-octave value noise hashed from world coordinates), so a
surface point keeps its colour from frame to frame and optical flow has something to track;
facades add stone-block and window patterns in their own (u along the wall, v up) coordinates,
the road adds lane paint from its (arc length s, lateral offset d) coordinates. The same
evaluation gives the LiDAR reflectance (a per-material constant plus a small variation).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = [
    "Material",
    "REFLECTANCE",
    "FaceAttributes",
    "TextureStyle",
    "DEFAULT_TEXTURE",
    "value_noise",
    "fbm",
    "shade_points",
    "road_coordinate_map",
]


class Material(IntEnum):
    ASPHALT = 1
    KERB = 2
    SIDEWALK = 3
    GRASS = 4
    FACADE = 5
    ROOF = 6
    TRUNK = 7
    FOLIAGE = 8
    POLE = 9
    CAR_PAINT = 10
    CAR_GLASS = 11
    TYRE = 12
    STONE = 13  # facade relief (pilasters, balconies), bollards: plain textured stone
    SIGN = 14  # traffic-sign plates: retro-reflective


#: LiDAR reflectance per material (0..1); lane paint and windows are handled in shade_points.
REFLECTANCE = np.zeros(16)
for _m, _r in {
    Material.ASPHALT: 0.12, Material.KERB: 0.35, Material.SIDEWALK: 0.28, Material.GRASS: 0.22,
    Material.FACADE: 0.32, Material.ROOF: 0.2, Material.TRUNK: 0.18, Material.FOLIAGE: 0.3,
    Material.POLE: 0.55, Material.CAR_PAINT: 0.45, Material.CAR_GLASS: 0.06, Material.TYRE: 0.04,
    Material.STONE: 0.3, Material.SIGN: 0.85,
}.items():  # fmt: skip
    REFLECTANCE[_m] = _r
PAINT_REFLECTANCE = 0.75  # retro-reflective lane paint: the brightest returns on a road
WINDOW_REFLECTANCE = 0.07


@dataclass
class FaceAttributes:
    """Per-face material description of a mesh with F faces.

    ``material (F,)`` int, ``color (F, 3)`` base albedo, ``params (F, 4)`` facade style
    (window spacing m, floor height m, window fraction, block pattern flag), ``frame_o (F, 3)``
    / ``frame_t (F, 3)`` a facade's origin and unit horizontal tangent (world), ``sd (F, 3, 2)``
    road coordinates (arc length, lateral offset) at the three corners.
    """

    material: np.ndarray
    color: np.ndarray
    params: np.ndarray
    frame_o: np.ndarray
    frame_t: np.ndarray
    sd: np.ndarray

    @staticmethod
    def empty(n: int, material: int, color: tuple[float, float, float]) -> FaceAttributes:
        return FaceAttributes(
            material=np.full(n, int(material), np.int16),
            color=np.tile(np.asarray(color, np.float64), (n, 1)),
            params=np.zeros((n, 4)),
            frame_o=np.zeros((n, 3)),
            frame_t=np.zeros((n, 3)),
            sd=np.zeros((n, 3, 2)),
        )

    @staticmethod
    def concat(parts: list[FaceAttributes]) -> FaceAttributes:
        return FaceAttributes(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in
              ("material", "color", "params", "frame_o", "frame_t", "sd"))
        )  # fmt: skip


@dataclass(frozen=True)
class TextureStyle:
    """The fine detail of every solid texture: albedo = base colour * (``detail_base`` +
    ``detail_amp`` * fbm(``detail_freq`` cells per metre)) * coarse tone. The defaults are the
    default world's; the randomized world (randomize.py) draws other sizes and contrasts."""

    detail_freq: float = 0.9  # cells per metre of the first octave (1.1 m .. ~0.1 m features)
    detail_base: float = 0.55
    detail_amp: float = 0.9  # detail ~ 0.5 on average: the mean multiplier stays about 1


DEFAULT_TEXTURE = TextureStyle()

_PRIMES = (np.uint32(0x8DA6B343), np.uint32(0xD8163841), np.uint32(0xCB1AB31F))


def _hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """Integer lattice hash to [0, 1) (uint32 arithmetic wraps, which is what we want)."""
    h = (ix.astype(np.uint32) * _PRIMES[0]) ^ (iy.astype(np.uint32) * _PRIMES[1])
    h ^= iz.astype(np.uint32) * _PRIMES[2]
    h ^= np.uint32(seed * 0x27D4EB2D & 0xFFFFFFFF)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    h *= np.uint32(0x297A2D39)
    h ^= h >> np.uint32(15)
    return h.astype(np.float64) * (1.0 / 4294967296.0)


def value_noise(p: np.ndarray, freq: float, seed: int = 0) -> np.ndarray:
    """Smooth value noise in [0, 1] at points ``p (n, 3)`` (m) with ``freq`` cells per metre.

    The lattice hash is uint32; the smoothstep weights and the trilinear blend run in float32
    (the noise needs no more, and it is about 3x faster than float64 weights per corner).
    """
    q = p * freq
    i = np.floor(q)
    f = (q - i).astype(np.float32)
    w = f * f * (np.float32(3.0) - np.float32(2.0) * f)
    i = i.astype(np.int64).astype(np.uint32)  # wraps negatives, as the hash wants
    # Per-axis hashed lattice coordinates; corners combine them with xor and one final mix.
    ax = [(i[:, k] * _PRIMES[k], (i[:, k] + np.uint32(1)) * _PRIMES[k]) for k in range(3)]
    s = np.uint32(seed * 0x27D4EB2D & 0xFFFFFFFF)
    corner = []  # the 8 corner values, order (dx, dy, dz)
    for dx in (0, 1):
        for dy in (0, 1):
            hxy = ax[0][dx] ^ ax[1][dy] ^ s
            for dz in (0, 1):
                h = hxy ^ ax[2][dz]
                h ^= h >> np.uint32(15)
                h *= np.uint32(0x2C1B3C6D)
                h ^= h >> np.uint32(13)
                corner.append(h.astype(np.float32))
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    cz = [corner[k] + wz * (corner[k + 1] - corner[k]) for k in (0, 2, 4, 6)]
    cy = [cz[0] + wy * (cz[1] - cz[0]), cz[2] + wy * (cz[3] - cz[2])]
    return ((cy[0] + wx * (cy[1] - cy[0])) * np.float32(1.0 / 4294967296.0)).astype(np.float64)


def fbm(p: np.ndarray, freq: float, octaves: int, seed: int = 0) -> np.ndarray:
    """Multi-octave value noise (lacunarity 2.1, gain 0.55) normalised to about [0, 1]."""
    out = np.zeros(len(p))
    amp, total = 1.0, 0.0
    for k in range(octaves):
        out += amp * value_noise(p, freq * 2.1**k, seed + 17 * k)
        total += amp
        amp *= 0.55
    return out / total


def _barycentric_sd(points: np.ndarray, tris: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """Interpolate per-corner road coordinates ``sd (n, 3, 2)`` at ``points (n, 3)`` on ``tris``."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    d00 = (v0 * v0).sum(1)
    d01 = (v0 * v1).sum(1)
    d11 = (v1 * v1).sum(1)
    d20 = (v2 * v0).sum(1)
    d21 = (v2 * v1).sum(1)
    den = np.where(np.abs(d00 * d11 - d01 * d01) > 1e-12, d00 * d11 - d01 * d01, 1.0)
    wb = (d11 * d20 - d01 * d21) / den
    wc = (d00 * d21 - d01 * d20) / den
    wa = 1.0 - wb - wc
    return wa[:, None] * sd[:, 0] + wb[:, None] * sd[:, 1] + wc[:, None] * sd[:, 2]


def road_coordinate_map(triangles: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """Per-face affine map of points to road coordinates: ``(F, 4, 2)``, rows 0-2 the linear
    part and row 3 the offset, so that ``sd(p) = p @ A[:3] + A[3]`` on each face.

    The same barycentric interpolation as ``_barycentric_sd``, folded once per mesh instead of
    per hit. Faces without road coordinates (all corners zero) map to zero.
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    v0, v1 = b - a, c - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    det = d00 * d11 - d01 * d01
    den = np.where(np.abs(det) > 1e-12, det, 1.0)[:, None]
    gb = (d11[:, None] * v0 - d01[:, None] * v1) / den  # wb = (p - a) . gb
    gc = (d00[:, None] * v1 - d01[:, None] * v0) / den  # wc = (p - a) . gc
    lin = (
        gb[:, :, None] * (sd[:, 1] - sd[:, 0])[:, None, :]
        + gc[:, :, None] * (sd[:, 2] - sd[:, 0])[:, None, :]
    )  # (F, 3, 2)
    off = sd[:, 0] - np.einsum("fi,fij->fj", a, lin)
    return np.concatenate([lin, off[:, None, :]], axis=1)


def _lane_paint(s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Lane markings from road coordinates: dashed centre line at d=1.75, solid edge lines."""
    centre = (np.abs(d - 1.75) < 0.08) & (np.mod(s, 9.0) < 3.0)
    edges = (np.abs(d + 1.75) < 0.07) | (np.abs(d - 5.25) < 0.07)
    return centre | edges


def shade_points(
    points: np.ndarray,
    tri_idx: np.ndarray,
    attrs: FaceAttributes,
    triangles: np.ndarray,
    up: np.ndarray,
    octaves: int = 4,
    need_rgb: bool = True,
    sd_map: np.ndarray | None = None,
    style: TextureStyle = DEFAULT_TEXTURE,
) -> tuple[np.ndarray | None, np.ndarray]:
    """Albedo ``(n, 3)`` (None if not ``need_rgb``) and reflectance ``(n,)`` at hit points.

    ``points (n, 3)`` world, ``tri_idx (n,)`` faces of the mesh whose corners are
    ``triangles (F, 3, 3)`` and attributes ``attrs``; ``up (3,)`` world up; ``sd_map`` the
    mesh's ``road_coordinate_map`` (computed per call if None); ``style`` the fine detail.
    """
    n = len(points)
    mat = attrs.material[tri_idx].astype(np.int64)
    refl = REFLECTANCE[mat].copy()
    paint_car = mat == Material.CAR_PAINT
    if paint_car.any():
        # Car paint answers the 905 nm beam about as its colour is bright: dark cars are the
        # weakest returns of a street scene and drop out first at range.
        lum = attrs.color[tri_idx[paint_car]] @ np.array([0.3, 0.59, 0.11])
        refl[paint_car] = 0.05 + 0.7 * lum
    coarse = value_noise(points, 0.35, 1)
    refl += 0.08 * (coarse - 0.5)
    road = mat == Material.ASPHALT
    paint = np.zeros(n, bool)
    sdv = None
    side = (mat == Material.SIDEWALK) | (mat == Material.KERB)
    need_sd = road | side
    if need_sd.any():
        sdv = np.zeros((n, 2))
        if sd_map is None:
            sdv[need_sd] = _barycentric_sd(
                points[need_sd], triangles[tri_idx[need_sd]], attrs.sd[tri_idx[need_sd]]
            )
        else:
            A = sd_map[tri_idx[need_sd]]
            sdv[need_sd] = np.einsum("ni,nij->nj", points[need_sd], A[:, :3]) + A[:, 3]
        paint[road] = _lane_paint(sdv[road, 0], sdv[road, 1])
        refl[paint] = PAINT_REFLECTANCE
    fac = mat == Material.FACADE
    window = np.zeros(n, bool)
    uvf = None
    if fac.any():
        f = tri_idx[fac]
        rel = points[fac] - attrs.frame_o[f]
        u = (rel * attrs.frame_t[f]).sum(1)
        v = rel @ up
        uvf = (u, v)
        sp, fh, frac = attrs.params[f, 0], attrs.params[f, 1], attrs.params[f, 2]
        cu = np.mod(u, sp) / sp
        cv = np.mod(v, fh) / fh
        window[fac] = (
            (np.abs(cu - 0.5) < 0.5 * frac)
            & (cv > 0.3)
            & (cv < 0.3 + 0.55 * frac + 0.15)
            & (v > 0.8)
        )
        refl[window] = WINDOW_REFLECTANCE
    refl = np.clip(refl, 0.0, 1.0)
    if not need_rgb:
        return None, refl

    base = attrs.color[tri_idx].copy()
    detail = fbm(points, style.detail_freq, octaves, 7)
    grain = style.detail_base + style.detail_amp * detail
    albedo = base * grain[:, None] * (0.8 + 0.4 * coarse)[:, None]
    if road.any():
        albedo[paint] = 0.85 + 0.1 * detail[paint, None]
    if side.any():
        # Concrete slabs, 1.5 m, from the road coordinates.
        s_, d_ = sdv[side, 0], sdv[side, 1]
        seam = (np.mod(s_, 1.5) < 0.06) | (np.mod(d_, 1.5) < 0.06)
        albedo[side] *= np.where(seam, 0.6, 1.0)[:, None]
    if fac.any():
        u, v = uvf
        blocks = attrs.params[tri_idx[fac], 3] > 0.5
        row = np.floor(v / 0.3)
        col = np.floor(u / 0.6 + 0.5 * np.mod(row, 2))
        mortar = (np.mod(v, 0.3) < 0.035) | (np.mod(u / 0.6 + 0.5 * np.mod(row, 2), 1.0) < 0.06)
        tone = 0.8 + 0.4 * _hash01(
            row.astype(np.int64), col.astype(np.int64), np.zeros_like(row, np.int64), 3
        )
        mult = np.where(blocks, np.where(mortar, 0.55, tone), 1.0)
        albedo[fac] *= mult[:, None]
        w = window[fac]
        glass = np.array([0.12, 0.16, 0.22]) * (0.6 + 0.8 * detail[fac][w])[:, None]
        sub = albedo[fac]
        sub[w] = glass
        albedo[fac] = sub
    return np.clip(albedo, 0.0, 1.0), refl
