"""The randomized world: a per-sequence draw of the world's appearance (domain randomisation).

An option of the synthetic world (``egofusion-synth --randomize``, ``data.world=randomized``).
In the spirit of domain randomisation (Tobin et al. 2017, "Domain randomization for
transferring deep neural networks from simulation to the real world": random textures,
colours, lighting and camera settings, no real images), every sequence gets its own look, drawn
from the stream ``(seed, sequence, 23)``, so a model trained on it cannot lean on one
appearance, and a test on the default world's sequences measures transfer to an appearance it
never saw. The geometry (trajectory, buildings, cars, LiDAR) is the default world's: only what
the camera records changes; the scene is built with its own streams first and then re-dressed,
so the default world's draws are untouched.

==================  =====================  ===================================================
what                range                  why
==================  =====================  ===================================================
sun elevation       10-70 deg              low morning sun (long shadows, dark facades) to
                                           near-noon; the default world draws 25-60
sun azimuth         0-360 deg              any heading: shadows fall on either side
sun intensity       x 0.5-1.5              overcast-ish to bright; log-uniform, as for every
                                           scale factor here (x 0.7 as likely as x 1.4)
sky brightness      x 0.6-1.6              the sky and the ambient (sky) light together:
                                           ambient is the sky's light on the street
haze                0-30 % contrast loss   Koschmieder extinction ``exp(-k d)`` with
                    at 50 m                ``k = -ln(1 - loss) / 50 m``: clear air to light
                                           haze (visibility ~ 3.9 / k >= 550 m)
exposure target     0.25-0.5               auto exposure's mean level (default 0.35): darker
                                           or brighter exposed frames
camera gain         x 0.7-1.4              a digital gain auto exposure does not meter
                                           (sensors.CameraNoise.gain)
texture detail      size x 0.5-2,          the solid textures' fine grain: cells per metre
                    contrast 0.3-1.4       (default 0.9) and amplitude (default 0.9), the
                                           mean kept (textures.TextureStyle)
material colours    hue +-180 deg,         per material (asphalt, facades, grass, car paint
                    saturation x 0.5-1.5,  ...): a hue rotation and saturation and value
                    value x 0.7-1.3        scales of its base colours; grey materials stay
                                           grey, coloured ones take any hue
==================  =====================  ===================================================

Not randomised: the camera's pose and intrinsics (KITTI's calibration: depth projection and the
pose labels rely on it, so changing it would change the task, not its appearance); the LiDAR
(haze does not touch it); lane paint and window glass (fixed colours in textures.py); the glass
and tyres of moving cars. With ``sensor_noise="none"`` (no camera model) the exposure target and
camera gain have nothing to act on; the rest applies.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from egofusion.data.synth.scene import Lighting, MovingCars, StaticScene
from egofusion.data.synth.sensors import SensorNoise
from egofusion.data.synth.textures import Material, TextureStyle

__all__ = [
    "RANGES",
    "STREAM",
    "Appearance",
    "draw_appearance",
    "apply_appearance",
    "tint_colors",
    "WORLDS",
    "DEFAULT_WORLD",
    "randomized_world",
]

#: Stage number of the random stream (trajectory and scene use 0-4, sensors 12-14 and 1201).
STREAM = 23
#: Names of the synthetic worlds (``data.world``): the default look, or one drawn per sequence.
WORLDS = ("default", "randomized")
DEFAULT_WORLD = "default"

#: ``name: (low, high, log)``; ``log`` draws log-uniformly (scale factors).
RANGES: dict[str, tuple[float, float, bool]] = {
    "sun_elevation_deg": (10.0, 70.0, False),
    "sun_azimuth_deg": (0.0, 360.0, False),
    "sun_intensity": (0.5, 1.5, True),
    "sky_brightness": (0.6, 1.6, True),
    "haze_loss_50m": (0.0, 0.3, False),
    "ae_target": (0.25, 0.5, False),
    "camera_gain": (0.7, 1.4, True),
    "texture_size": (0.5, 2.0, True),
    "texture_contrast": (0.3, 1.4, False),
    "hue_deg": (-180.0, 180.0, False),
    "saturation": (0.5, 1.5, True),
    "value": (0.7, 1.3, True),
}
_SCALARS = (
    "sun_elevation_deg", "sun_azimuth_deg", "sun_intensity", "sky_brightness", "haze_loss_50m",
    "ae_target", "camera_gain", "texture_size", "texture_contrast",
)  # fmt: skip
_TINT = ("hue_deg", "saturation", "value")
_HAZE_REF_M = 50.0


def randomized_world(world: str) -> bool:
    """``"default"`` -> False, ``"randomized"`` -> True; anything else is a one-line error."""
    if world not in WORLDS:
        raise ValueError(
            f"unknown synthetic world {world!r}: expected one of {', '.join(WORLDS)} "
            "(data.world / data.test_world; see docs/DATA.md, 'Randomized world')"
        )
    return world == "randomized"


@dataclass(frozen=True)
class Appearance:
    """The drawn look of one sequence (units and ranges: the module table).

    ``tints`` maps a material's name (``textures.Material``) to ``(hue_deg, saturation,
    value)``.
    """

    sun_elevation_deg: float
    sun_azimuth_deg: float
    sun_intensity: float
    sky_brightness: float
    haze_loss_50m: float
    ae_target: float
    camera_gain: float
    texture_size: float
    texture_contrast: float
    tints: dict[str, tuple[float, float, float]]

    @property
    def haze(self) -> float:
        """Extinction coefficient (1/m) that loses ``haze_loss_50m`` of the contrast at 50 m."""
        return -math.log1p(-self.haze_loss_50m) / _HAZE_REF_M

    @property
    def texture(self) -> TextureStyle:
        base = TextureStyle()
        amp = self.texture_contrast
        return TextureStyle(
            detail_freq=base.detail_freq * self.texture_size,
            detail_base=1.0 - 0.5 * amp,  # fbm averages about 0.5: the mean tone stays 1
            detail_amp=amp,
        )

    def as_dict(self) -> dict:
        """Plain JSON-able dict (manifest and the per-sequence ``appearance.json``)."""
        out = asdict(self)
        out["tints"] = {k: list(v) for k, v in self.tints.items()}
        out["haze_per_m"] = self.haze
        return out


def _draw(rng: np.random.Generator, name: str) -> float:
    lo, hi, log = RANGES[name]
    if log:
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return float(rng.uniform(lo, hi))


def draw_appearance(seed: int, seq_id: str) -> Appearance:
    """The look of sequence ``seq_id`` of world ``seed``, from the stream ``(seed, seq, 23)``.

    The order of the draws is fixed (the scalars of the module table, then one tint per
    material in ``Material`` order): the same seed gives the same world, byte for byte.
    """
    rng = np.random.default_rng((int(seed), int(seq_id), STREAM))
    scalars = {name: _draw(rng, name) for name in _SCALARS}
    tints = {m.name: tuple(_draw(rng, k) for k in _TINT) for m in Material}
    return Appearance(**scalars, tints=tints)


# ------------------------------------------------------------------------------- colours


def _rgb_to_hsv(rgb: np.ndarray) -> np.ndarray:
    """``(n, 3)`` RGB in 0..1 -> HSV (hue in 0..1)."""
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    mx, mn = rgb.max(axis=1), rgb.min(axis=1)
    c = mx - mn
    safe = np.where(c > 0, c, 1.0)
    h = np.where(
        mx == r,
        ((g - b) / safe) % 6.0,
        np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0),
    )
    h = np.where(c > 0, h / 6.0, 0.0)
    s = np.where(mx > 0, c / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([h, s, mx], axis=1)


def _hsv_to_rgb(hsv: np.ndarray) -> np.ndarray:
    """``(n, 3)`` HSV (hue in 0..1) -> RGB."""
    h, s, v = hsv[:, 0] % 1.0, hsv[:, 1], hsv[:, 2]
    k = np.stack([(5.0 + 6.0 * h) % 6.0, (3.0 + 6.0 * h) % 6.0, (1.0 + 6.0 * h) % 6.0], axis=1)
    return v[:, None] - (v * s)[:, None] * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)


def tint_colors(colors: np.ndarray, hue_deg: float, saturation: float, value: float) -> np.ndarray:
    """Colours ``(n, 3)`` with their hue rotated by ``hue_deg`` and saturation and value scaled
    (both clipped to 0..1)."""
    hsv = _rgb_to_hsv(np.clip(np.asarray(colors, np.float64).reshape(-1, 3), 0.0, 1.0))
    hsv[:, 0] += hue_deg / 360.0
    hsv[:, 1] = np.clip(hsv[:, 1] * saturation, 0.0, 1.0)
    hsv[:, 2] = np.clip(hsv[:, 2] * value, 0.0, 1.0)
    return _hsv_to_rgb(hsv)


# ------------------------------------------------------------------------------- applying


def _sun_direction(up: np.ndarray, elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector towards the sun (world) at this elevation above the ground plane (normal
    ``up``) and azimuth about it (from an arbitrary horizontal axis: every azimuth is drawn)."""
    up = up / np.linalg.norm(up)
    ref = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = ref - (ref @ up) * up
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    return math.cos(el) * (math.cos(az) * e1 + math.sin(az) * e2) + math.sin(el) * up


def _lighting(light: Lighting, look: Appearance) -> Lighting:
    k = look.sky_brightness
    return replace(
        light,
        sun_dir=_sun_direction(light.up, look.sun_elevation_deg, look.sun_azimuth_deg),
        sun_color=light.sun_color * look.sun_intensity,
        ambient=light.ambient * k,
        sky_horizon=light.sky_horizon * k,
        sky_zenith=light.sky_zenith * k,
    )


def _tinted(look: Appearance, material: Material, colors: np.ndarray) -> np.ndarray:
    return tint_colors(colors, *look.tints[material.name]).reshape(np.shape(colors))


def apply_appearance(
    look: Appearance, scene: StaticScene, cars: MovingCars, noise: SensorNoise
) -> tuple[StaticScene, MovingCars, SensorNoise]:
    """The scene, cars and sensors re-dressed in ``look`` (new objects; the inputs are kept).

    The renderer takes the rest: ``look.texture`` and ``look.haze`` (render.SequenceRenderer).
    """
    attrs = replace(scene.attrs, color=scene.attrs.color.copy())
    for m in Material:
        faces = attrs.material == m
        if faces.any():
            attrs.color[faces] = _tinted(look, m, attrs.color[faces])
    scene = replace(scene, attrs=attrs, lighting=_lighting(scene.lighting, look))
    cars = replace(
        cars,
        colors=_tinted(look, Material.CAR_PAINT, cars.colors),
        lead_color=_tinted(look, Material.CAR_PAINT, cars.lead_color),
    )
    if noise.camera is not None:
        camera = replace(noise.camera, ae_target=look.ae_target, gain=look.camera_gain)
        noise = replace(noise, camera=camera)
    return scene, cars, noise


# ------------------------------------------------------------------------------- picture


def contact_sheet(
    out: str,
    sequences: tuple[str, ...] = ("00", "02", "05", "08", "09", "10"),
    seed: int = 0,
    scale: float = 0.25,
    frame: int = 0,
) -> None:
    """A PNG (``out``) of ``frame`` of each sequence in the default world (left) and the randomized one
    (right), rendered at image ``scale`` (docs/figures/randomized_world.png). Renders the one
    frame only (a few seconds a sequence), nothing is written but the picture."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from egofusion.data.synth.presets import get_preset
    from egofusion.data.synth.world import build_sequence

    preset = replace(get_preset("default"), name=f"sheet-{scale:g}", scale=scale)
    fig, axes = plt.subplots(len(sequences), 2, figsize=(9.0, 1.0 + 1.25 * len(sequences)))
    for row, seq in enumerate(sequences):
        for col, randomize in enumerate((False, True)):
            world = build_sequence(seq, preset, seed, n_frames=frame + 2, randomize=randomize)
            image, _ = world.renderer.render_camera(frame)
            ax = axes[row, col]
            ax.imshow(image)
            ax.set_xticks([])
            ax.set_yticks([])
            look = world.appearance
            title = f"{seq} default" if look is None else (
                f"{seq} randomized: sun {look.sun_elevation_deg:.0f} deg x{look.sun_intensity:.2f}, "
                f"sky x{look.sky_brightness:.2f}, haze {100 * look.haze_loss_50m:.0f} %"
            )  # fmt: skip
            ax.set_title(title, fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110)
    plt.close(fig)
    # A 256-colour palette: a third of the bytes of the true-colour PNG, no visible loss here.
    Image.open(buf).convert("RGB").quantize(256).save(out, optimize=True)
