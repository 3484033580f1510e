"""Sensor models of the synthetic world: what makes KITTI's HDL-64E and camera 2 imperfect.

Sits between the ray caster (render.py, which finds the true surfaces) and the files (world.py):
the LiDAR model decides where each beam really points, what range and reflectance it reports and
whether it returns at all; the camera model turns the rendered radiance into the 8-bit image a
real sensor would write. ``SENSOR_NOISE["none"]`` gives the perfect sensors of the first world
(tests of exact geometry use it); ``"kitti"`` is the default. Every random draw is seeded from
``(seed, sequence, stage, frame)``, so a world stays byte-deterministic in its seed.

Defaults and their sources (the reason for each number is next to it):

==========================  ===========  =====================================================
term                        default      source
==========================  ===========  =====================================================
range noise (1 sigma)       2.0 cm       HDL-64E datasheet: "accuracy < 2 cm (1 sigma)"
elevation bias, all beams   0.205 deg    KITTI's scans: KISS-ICP's ``correct_kitti_scan`` (and
                                         IMLS-SLAM, 0.22 deg) raise every point by this much
per-beam elevation offset   0.05 deg     assumed residual of the per-laser factory calibration
                                         (an eighth of the 0.43 deg beam spacing); with the range
                                         noise it gives a road-plane spread of 1.0-1.3 cm,
                                         inside REFERENCE.md's real 0.9-3.0 cm (perfect: 0.5)
per-beam azimuth offset     0.04 deg     assumed: half the HDL-64E's 0.08 deg azimuth step
dropped returns             soft SNR     echo ``reflectance * cos(incidence) / range^2``
                            threshold    against the preset's threshold, 50 % detected there,
                                         log-width 0.35; glass transmits 80 % of the beams
reflectance noise           0.02         assumed; small next to material contrasts 0.05-0.85
                                         (material reflectances: textures.REFLECTANCE)
sweep residual              10 %         assumed: KITTI odometry scans are motion-compensated
                                         with GPS/IMU, imperfectly (REFERENCE.md); 1.0 = raw
                                         unsynced sweep ("kitti-unsynced")
shot noise: full well       10,000 e-    assumed, typical of a 4.65 um CCD pixel such as the
                                         Flea2's 1/2" Sony ICX267 (no datasheet value at hand)
read noise                  12 e-        assumed, same class of sensor
exposure time               <= 2 ms      KITTI setup paper: shutter adjusted dynamically,
                                         at most 2 ms; beyond that, analog gain
auto exposure               mean 0.35    per-sequence log-gain spread 0.2, frame-to-frame
                                         smooth jitter 0.06 (AE hunting)
vignetting                  30 %         corner falloff of a wide-angle lens (real KITTI images
                                         show darker corners)
sky radiance                x 2.2        real skies are several times brighter than a lit
                                         road, so auto exposure on the street saturates them
motion blur                 on           image motion during the exposure, from depth, speed
                                         and yaw rate (sub-pixel at the default scale)
digital gain                x 1          none in the default world; the randomized world
                                         (randomize.py) draws x 0.7-1.4 per sequence
==========================  ===========  =====================================================

Noise at a reduced image scale is that of a real image downscaled by area averaging: a pixel at
scale ``s`` bins ``1 / s^2`` native pixels (full well times that, read noise times its root).

The IMU (``ImuNoise``, applied by imu.py to the 100 Hz accelerometer and gyroscope), per axis
``measured = (1 + scale) * true + bias + bias_walk(t) + white``:

==========================  ===================  ==============================================
term                        default              source
==========================  ===================  ==============================================
accel white noise           0.01 m/s^2/sqrt(Hz)  GTSAM's KITTI example (IMUKittiExampleGPS,
                                                 KittiEquivBiasedImu_metadata.txt, step
                                                 0.01004 s); GTSAM reads it as a continuous
                                                 density ("acc white noise in continuous"),
                                                 so a 100 Hz sample's sigma is 0.1 m/s^2
gyro white noise            1.75e-4 rad/s/sqrt   same; a 100 Hz sample's sigma 1.75e-3 rad/s
                            (Hz)
accel bias random walk      1.67e-4 m/s^3/sqrt   same (GTSAM's biasAccCovariance, continuous):
                            (Hz)                 1.67e-5 m/s^2 a 0.01 s step
gyro bias random walk       2.91e-6 rad/s^2/     same: 2.91e-7 rad/s a 0.01 s step
                            sqrt(Hz)
accel bias, per sequence    5 ug = 4.9e-5 m/s^2  OXTS RT3000-family manual: bias stability 5 ug
                                                 (1 sigma)
gyro bias, per sequence     0.01 deg/s           OXTS RT3000-family manual (1 sigma)
scale factor, per sequence  0.1 % (1 sigma)      OXTS RT3000-family manual, accelerometer and
                                                 gyro
==========================  ===================  ==============================================

A continuous white noise of density ``q`` sampled every ``dt`` has the per-sample sigma
``q / sqrt(dt)``; a random walk of density ``q`` grows by ``q sqrt(dt)`` a step and reaches
``q sqrt(t)`` after ``t`` s.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

__all__ = [
    "LidarNoise",
    "CameraNoise",
    "ImuNoise",
    "SensorNoise",
    "SENSOR_NOISE",
    "DEFAULT_SENSOR_NOISE",
    "get_sensor_noise",
    "beam_calibration",
    "sweep_offsets",
    "se3_log",
    "se3_exp",
    "road_plane_spread",
    "LIDAR_SWEEP_S",
]

#: One HDL-64E revolution at KITTI's 10 Hz.
LIDAR_SWEEP_S = 0.1
# Stage numbers of the random streams (trajectory and scene use 0-3).
_STREAM_BEAMS, _STREAM_LIDAR, _STREAM_AE, _STREAM_CAMERA = 1201, 12, 13, 14


@dataclass(frozen=True)
class LidarNoise:
    """HDL-64E imperfections; every term is off at 0 (see the module table for sources)."""

    range_sigma: float = 0.02  # m, 1 sigma
    range_sigma_per_m: float = 0.0  # m per m of range, added to range_sigma
    elevation_bias_deg: float = 0.205
    elevation_sigma_deg: float = 0.05
    azimuth_sigma_deg: float = 0.04
    #: width of the detection probability in ln(echo / threshold); 0 = hard threshold
    detection_width: float = 0.35
    glass_drop: float = 0.8
    reflectance_sigma: float = 0.02
    #: share of the motion within a sweep left in the points: 0 perfect compensation, 1 none
    sweep_residual: float = 0.1


@dataclass(frozen=True)
class CameraNoise:
    """Camera-2 imperfections; every term is off at 0 or False (module table for sources)."""

    full_well_e: float = 10000.0  # electrons of one native pixel at the white level
    read_noise_e: float = 12.0
    shot_noise: bool = True
    exposure_max_s: float = 0.002
    #: exposure time at which the renderer's radiance fills the range 0..1 (gain 1)
    exposure_ref_s: float = 0.001
    auto_exposure: bool = True
    ae_target: float = 0.35  # mean linear value auto exposure aims for
    ae_sequence_sigma: float = 0.2  # ln-gain spread between sequences
    ae_frame_sigma: float = 0.06  # ln-gain jitter between frames (smooth in time)
    vignetting: float = 0.3  # relative falloff at the image corner
    sky_radiance: float = 2.2
    motion_blur: bool = True
    #: digital gain after the read-out, which auto exposure does not meter (1 = none); the
    #: randomized world (randomize.py) draws it per sequence
    gain: float = 1.0


@dataclass(frozen=True)
class ImuNoise:
    """Accelerometer and gyroscope imperfections (module table for sources); every term is off
    at 0. White noise and bias walks are continuous-time densities (GTSAM's convention), the
    biases and scale factors 1-sigma constants of a sequence."""

    accel_white: float = 0.01  # m/s^2/sqrt(Hz): sigma 0.1 m/s^2 a sample at 100 Hz
    gyro_white: float = 1.75e-4  # rad/s/sqrt(Hz): sigma 1.75e-3 rad/s a sample at 100 Hz
    accel_bias_walk: float = 1.67e-4  # m/s^3/sqrt(Hz)
    gyro_bias_walk: float = 2.91e-6  # rad/s^2/sqrt(Hz)
    accel_bias: float = 5e-6 * 9.80665  # m/s^2: 5 ug
    gyro_bias: float = float(np.deg2rad(0.01))  # rad/s: 0.01 deg/s
    accel_scale: float = 1e-3
    gyro_scale: float = 1e-3


@dataclass(frozen=True)
class SensorNoise:
    """Named sensor models; ``None`` means that sensor is perfect (the IMU unless given)."""

    name: str
    lidar: LidarNoise | None
    camera: CameraNoise | None
    imu: ImuNoise | None = None

    def describe(self) -> dict:
        """Plain dict of every parameter (goes into the world's manifest)."""
        return {
            "name": self.name,
            "lidar": None if self.lidar is None else asdict(self.lidar),
            "camera": None if self.camera is None else asdict(self.camera),
            "imu": None if self.imu is None else asdict(self.imu),
        }


SENSOR_NOISE: dict[str, SensorNoise] = {
    "kitti": SensorNoise("kitti", LidarNoise(), CameraNoise(), ImuNoise()),
    "none": SensorNoise("none", None, None),
    "lidar": SensorNoise("lidar", LidarNoise(), None),
    "camera": SensorNoise("camera", None, CameraNoise()),
    # Like KITTI's unsynced raw "extract" scans: no motion compensation at all.
    "kitti-unsynced": SensorNoise(
        "kitti-unsynced", LidarNoise(sweep_residual=1.0), CameraNoise(), ImuNoise()
    ),
}
DEFAULT_SENSOR_NOISE = "kitti"


def get_sensor_noise(noise: str | SensorNoise | None) -> SensorNoise:
    """Look a sensor model up by name (``None`` -> the default); the error lists the names."""
    if isinstance(noise, SensorNoise):
        return noise
    name = DEFAULT_SENSOR_NOISE if noise is None else str(noise)
    try:
        return SENSOR_NOISE[name]
    except KeyError:
        raise KeyError(f"unknown sensor noise {name!r}; known: {', '.join(SENSOR_NOISE)}") from None


# --------------------------------------------------------------------------------- LiDAR


def beam_calibration(
    noise: LidarNoise, seed: int, n_beams: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """Per-beam elevation and azimuth offsets (rad, ``(n_beams,)`` each) of one world's sensor.

    The same car carries the same LiDAR through every sequence, so the stream is
    ``(seed, 1201)`` only: true direction = nominal + offset, while the scan reports the
    nominal direction (what the sensor believes), as a miscalibrated real unit does.
    """
    rng = np.random.default_rng((int(seed), _STREAM_BEAMS))
    d_el = np.deg2rad(
        noise.elevation_bias_deg + noise.elevation_sigma_deg * rng.standard_normal(n_beams)
    )
    d_az = np.deg2rad(noise.azimuth_sigma_deg * rng.standard_normal(n_beams))
    return d_el, d_az


def sweep_offsets(n_azimuth: int) -> np.ndarray:
    """Firing time (s, ``(n_azimuth,)``) of each azimuth column relative to the frame's stamp.

    The HDL-64E spins clockwise seen from above (azimuth decreasing in the velodyne frame, x
    forward, y left) and KITTI triggers the cameras when it faces forward; the ground-truth pose
    is that of the mid-sweep, so a column at azimuth ``phi`` (wrapped to [-pi, pi)) fires
    ``-phi / (2 pi) * 0.1 s`` from the stamp: the cut, behind the car, is 50 ms either side.
    """
    phi = 2.0 * np.pi * np.arange(n_azimuth) / n_azimuth
    phi = (phi + np.pi) % (2.0 * np.pi) - np.pi
    return -phi / (2.0 * np.pi) * LIDAR_SWEEP_S


def _hat(w: np.ndarray) -> np.ndarray:
    """Skew matrices ``(..., 3, 3)`` of vectors ``(..., 3)``."""
    W = np.zeros(w.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    W[..., 1, 0], W[..., 2, 0], W[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return W


def se3_log(T: np.ndarray) -> np.ndarray:
    """Twist ``(6,)`` (rho, omega) of a rigid transform ``(4, 4)``: ``T = se3_exp(xi)``."""
    R, t = T[:3, :3], T[:3, 3]
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    th = float(np.arccos(c))
    if th < 1e-9:
        w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    else:
        w = (
            th
            / (2.0 * np.sin(th))
            * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        )
    W = _hat(w)
    if th < 1e-6:
        V_inv = np.eye(3) - 0.5 * W + W @ W / 12.0
    else:
        V_inv = (
            np.eye(3)
            - 0.5 * W
            + (1.0 - th * np.sin(th) / (2.0 * (1.0 - np.cos(th)))) / th**2 * W @ W
        )
    return np.concatenate([V_inv @ t, w])


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Rigid transforms ``(..., 4, 4)`` of twists ``(..., 6)`` (rho, omega), Rodrigues form."""
    rho, w = xi[..., :3], xi[..., 3:]
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = _hat(w)
    W2 = W @ W
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    A = np.where(small, 1.0, np.sin(ths) / ths)
    B = np.where(small, 0.5, (1.0 - np.cos(ths)) / ths**2)
    C = np.where(small, 1.0 / 6.0, (ths - np.sin(ths)) / ths**3)
    eye = np.eye(3)
    T = np.zeros(xi.shape[:-1] + (4, 4))
    T[..., :3, :3] = eye + A * W + B * W2
    T[..., :3, 3] = ((eye + B * W + C * W2) @ rho[..., None])[..., 0]
    T[..., 3, 3] = 1.0
    return T


def road_plane_spread(
    scan: np.ndarray, ahead: tuple[float, float] = (4.0, 12.0), half_width: float = 3.0
) -> float:
    """Robust spread (m, 1.4826 * MAD) of returns about a plane fitted to the road ahead.

    REFERENCE.md's real-scan statistic: points ``ahead[0] < x < ahead[1]``, ``|y| < half_width``
    of a velodyne scan ``(M, >=3)``, low enough to be road (within 0.5 m of the lowest decile);
    a least-squares plane, refitted once on the inliers within 3 spreads.
    """
    p = np.asarray(scan[:, :3], dtype=np.float64)
    m = (p[:, 0] > ahead[0]) & (p[:, 0] < ahead[1]) & (np.abs(p[:, 1]) < half_width)
    p = p[m]
    if len(p) < 20:
        raise ValueError(f"only {len(p)} road points in the box ahead; cannot fit a plane")
    p = p[p[:, 2] < np.percentile(p[:, 2], 10) + 0.5]
    keep = np.ones(len(p), bool)
    spread = np.inf
    for _ in range(3):
        A = np.c_[p[keep, 0], p[keep, 1], np.ones(keep.sum())]
        coef, *_ = np.linalg.lstsq(A, p[keep, 2], rcond=None)
        res = p[:, 2] - np.c_[p[:, 0], p[:, 1], np.ones(len(p))] @ coef
        spread = 1.4826 * float(np.median(np.abs(res[keep] - np.median(res[keep]))))
        keep = np.abs(res - np.median(res[keep])) < max(3.0 * spread, 1e-3)
    return spread


def detection_probability(echo: np.ndarray, threshold: float, width: float) -> np.ndarray:
    """Probability that a return of echo ``reflectance * cos / r^2`` is detected: a logistic
    in ``ln(echo / threshold)`` of width ``width`` (0 -> the hard threshold of a perfect sensor)."""
    if width <= 0:
        return (echo >= threshold).astype(np.float64)
    with np.errstate(divide="ignore"):
        x = np.log(np.maximum(echo, 1e-300) / threshold) / width
    return 1.0 / (1.0 + np.exp(-np.clip(x, -50, 50)))


def lidar_rng(seed: int, seq_id: str, frame: int) -> np.random.Generator:
    return np.random.default_rng((int(seed), int(seq_id), _STREAM_LIDAR, int(frame)))


# --------------------------------------------------------------------------------- camera


def sequence_exposure_bias(
    noise: CameraNoise, seed: int, seq_id: str, times: np.ndarray
) -> np.ndarray:
    """ln-gain offset ``(N,)`` of each frame: a per-sequence level plus smooth AE hunting."""
    rng = np.random.default_rng((int(seed), int(seq_id), _STREAM_AE))
    level = noise.ae_sequence_sigma * rng.standard_normal()
    jitter = np.zeros_like(times, dtype=np.float64)
    for period in (0.7, 2.3, 6.1):  # s: AE loops react within a few frames to a few seconds
        per = period * rng.uniform(0.7, 1.3)
        jitter += np.sin(2 * np.pi * times / per + rng.uniform(0, 2 * np.pi))
    return level + noise.ae_frame_sigma * jitter * np.sqrt(2.0 / 3.0)


def vignetting_map(
    noise: CameraNoise, size: tuple[int, int], principal: tuple[float, float]
) -> np.ndarray:
    """``(H, W)`` relative illumination: ``1 - k (r / r_corner)^2`` about the principal point."""
    W, H = size
    cx, cy = principal
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    r2 = (u - cx) ** 2 + (v - cy) ** 2
    r2_corner = max(cx, W - cx) ** 2 + max(cy, H - cy) ** 2
    return 1.0 - noise.vignetting * r2 / r2_corner


@dataclass(frozen=True)
class Exposure:
    """What auto exposure chose for one frame: total gain = analog gain * t / t_ref."""

    time_s: float
    analog_gain: float

    def total(self, noise: CameraNoise) -> float:
        return self.analog_gain * self.time_s / noise.exposure_ref_s


def choose_exposure(noise: CameraNoise, radiance: np.ndarray, ln_bias: float) -> Exposure:
    """Auto exposure: the gain that brings the mean of ``radiance (H, W, 3)`` (centre-weighted,
    the lower two thirds, where the street is) to ``ae_target``, times ``exp(ln_bias)``; the
    exposure time takes it up to ``exposure_max_s``, analog gain (>= 1) the rest."""
    if not noise.auto_exposure:
        return Exposure(noise.exposure_ref_s, 1.0)
    H = radiance.shape[0]
    meter = float(radiance[H // 3 :].mean())
    gain = noise.ae_target / max(meter, 1e-4) * float(np.exp(ln_bias))
    gain = float(np.clip(gain, 0.05, 16.0))
    t = float(np.clip(gain * noise.exposure_ref_s, 2e-5, noise.exposure_max_s))
    return Exposure(t, max(1.0, gain * noise.exposure_ref_s / t))


def expose(
    noise: CameraNoise,
    radiance: np.ndarray,
    exposure: Exposure,
    scale: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Sensor response of ``radiance (H, W, 3)`` (linear, gain-1 units): electrons with shot and
    read noise, clipped at the full well (saturation), times the analog gain, clipped at 1."""
    bin_px = 1.0 / max(scale, 1e-6) ** 2  # native pixels averaged into one output pixel
    fw = noise.full_well_e * bin_px
    electrons = np.maximum(radiance, 0.0) * (exposure.time_s / noise.exposure_ref_s) * fw
    if noise.shot_noise:  # Poisson, in its Gaussian form (tens of electrons and more)
        electrons = electrons + np.sqrt(electrons) * rng.standard_normal(electrons.shape)
    full = electrons >= fw  # the well saturates before the read-out adds its noise
    electrons = np.minimum(electrons, fw)
    read = noise.read_noise_e * np.sqrt(bin_px)
    if read > 0:
        electrons = electrons + read * rng.standard_normal(electrons.shape)
    out = np.clip(exposure.analog_gain * electrons / fw, 0.0, 1.0)
    out[full] = 1.0  # the ADC's white point sits at the full well: saturated pixels are white
    if noise.gain != 1.0:  # digital gain: scales the read-out, saturated pixels included
        out = np.clip(noise.gain * out, 0.0, 1.0)
    return out


def camera_rng(seed: int, seq_id: str, frame: int) -> np.random.Generator:
    return np.random.default_rng((int(seed), int(seq_id), _STREAM_CAMERA, int(frame)))


def with_overrides(noise: SensorNoise, **lidar_or_camera: dict) -> SensorNoise:
    """A copy with some fields replaced: ``with_overrides(n, lidar={"range_sigma": 0})``
    (keys ``lidar``, ``camera``, ``imu``)."""
    lid = (
        noise.lidar
        if "lidar" not in lidar_or_camera
        else replace(noise.lidar or LidarNoise(), **lidar_or_camera["lidar"])
    )
    cam = (
        noise.camera
        if "camera" not in lidar_or_camera
        else replace(noise.camera or CameraNoise(), **lidar_or_camera["camera"])
    )
    imu = (
        noise.imu
        if "imu" not in lidar_or_camera
        else replace(noise.imu or ImuNoise(), **lidar_or_camera["imu"])
    )
    return SensorNoise(f"{noise.name}+custom", lid, cam, imu)
