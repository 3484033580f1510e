"""The IMU of the synthetic world: a 100 Hz accelerometer and gyroscope on the car, written in
KITTI raw's OXTS format (``sequences/NN/oxts/``, :mod:`egofusion.data.kitti_imu`).

A stage beside the renderer: it reads only the trajectory (trajectory.py) and the rig's
calibration, so IMU and poses describe the same motion, and world.py writes its files for every
sequence.

Motion. The world integrates the car on a 50 Hz grid (``trajectory.SUBSTEPS`` steps a frame,
kept in ``Trajectory.motion``) and each frame's pose is one of its grid points. Heading, planar
position, arc length and cruise clock exist only as grid samples; between them the IMU takes the
C2 cubic spline through the samples (``scipy.interpolate.CubicSpline``), which passes through
every grid point, so at a frame time the IMU's pose is exactly the frame's. Its second
derivative (the acceleration) is continuous and within O(h^2 * jerk') of the motion's own at the
h = 20 ms spacing. The road elevation (sinusoids in arc length) and the body's pitch and roll on
its suspension (sinusoids in the cruise clock) are closed-form and differentiated exactly by the
chain rule. The IMU origin's path is the spline of its grid positions (camera pose times the
lever arm), so the centripetal and tangential lever-arm terms are in the accelerometer.

Frames. The IMU frame is KITTI raw's: x forward, y left, z up, rigidly on the body (it pitches
and rolls with the camera); ``T_velo_imu`` is KITTI raw's calib_imu_to_velo.txt of 2011_09_26
with its rotation taken as the identity, and ``T_cam0_imu = Tr @ T_velo_imu``. The accelerometer
reads the specific force ``R_w_imu^T (a_w - g_w)`` (``az`` about +9.81 m/s^2 standing level),
the gyroscope the body rate in the IMU frame. Position, attitude and velocities (the OXTS's
navigation solution) are written without error, as the poses are: a local east-north-up frame
has north along the first frame's road heading and its origin at the IMU's first position, put
at ``ORIGIN`` (Karlsruhe) through the inverse of the Mercator projection of KITTI's devkit
(``latlonToMercator`` with ``scale = cos(lat0)``).

Noise (``sensors.ImuNoise``): a per-sequence scale factor and constant bias, a bias random walk
and white noise on each axis, from the stream ``(seed, sequence, 31)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from egofusion.data.kitti_imu import OXTS_FIELDS, write_imu
from egofusion.data.synth.sensors import ImuNoise
from egofusion.data.synth.trajectory import CAMERA_HEIGHT, Trajectory

__all__ = [
    "IMU_RATE_HZ",
    "GRAVITY",
    "T_VELO_IMU",
    "ORIGIN",
    "EARTH_RADIUS",
    "ImuTruth",
    "imu_truth",
    "imu_measurements",
    "oxts_fields",
    "write_sequence_imu",
    "strapdown",
    "so3_exp",
]

IMU_RATE_HZ = 100.0  # KITTI raw's unsynced OXTS runs at about 100 Hz (REFERENCE.md)
GRAVITY = 9.81  # m/s^2, along the raw world's +y (down)
#: KITTI raw calib_imu_to_velo.txt, 2011_09_26: R about the identity (taken as it), T in m.
T_VELO_IMU = np.array(
    [
        [1.0, 0.0, 0.0, -0.8086759],
        [0.0, 1.0, 0.0, 0.3195559],
        [0.0, 0.0, 1.0, -0.7997231],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
#: Latitude, longitude (deg) and altitude (m) of the IMU's first sample: Karlsruhe.
ORIGIN = (49.0, 8.4, 115.0)
EARTH_RADIUS = 6378137.0  # m, the devkit's latlonToMercator
#: Constant OXTS status fields: pos_accuracy m, vel_accuracy m/s, navstat, numsats, posmode,
#: velmode, orimode (the accuracies of an RTK fix, as the devkit's "< 10 cm" ground truth).
OXTS_STATUS = (0.05, 0.02, 4, 10, 6, 6, 6)
#: raw world (x right, y down, z forward) -> east, north, up
R_ENU_RAW = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_STREAM_IMU = 31  # random stream (seed, seq, 31, k): 0 per-sequence constants, 1 time series


@dataclass(frozen=True)
class ImuTruth:
    """The perfect IMU of one sequence and the state behind it, at ``times (K,)`` s (times.txt's
    clock). World ``w`` is the poses' (first cam0 pose = identity): ``T_w_imu (K, 4, 4)``,
    velocity ``v_w (K, 3)`` m/s and acceleration ``a_w (K, 3)`` m/s^2 of the IMU origin, gravity
    ``g_w (3,)``; ``accel (K, 3)`` specific force and ``gyro (K, 3)`` rad/s in the IMU frame;
    ``R_enu_w (3, 3)`` the local east-north-up axes of the OXTS fields."""

    times: np.ndarray
    T_w_imu: np.ndarray
    v_w: np.ndarray
    a_w: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    g_w: np.ndarray
    R_enu_w: np.ndarray


def _rot(axis: int, a: np.ndarray) -> np.ndarray:
    """Rotations ``(K, 3, 3)`` by angles ``a (K,)`` about axis 0 (x), 1 (y) or 2 (z)."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*np.shape(a), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i], R[..., j, j], R[..., i, j], R[..., j, i] = c, c, -s, s
    return R


def imu_truth(
    traj: Trajectory,
    T_cam0_velo: np.ndarray,
    T_velo_imu: np.ndarray = T_VELO_IMU,
    rate_hz: float = IMU_RATE_HZ,
) -> ImuTruth:
    """The perfect IMU of ``traj`` at ``rate_hz`` from its first frame to its last (both
    included: the samples are ``times[0] + k / rate_hz``), mounted at ``T_cam0_velo @ T_velo_imu``
    (its rotation made orthonormal)."""
    m = traj.motion
    if m is None:
        raise ValueError(f"sequence {traj.seq_id}: the trajectory kept no motion track")
    t0, t1 = float(traj.times[0]), float(traj.times[-1])
    n = int(np.ceil(round((t1 - t0) * rate_hz, 6)))
    times = t0 + np.arange(n + 1) / rate_hz
    T_cam_imu = np.asarray(T_cam0_velo) @ np.asarray(T_velo_imu)
    # KITTI's Tr is orthonormal to about 1e-7 only; the IMU's attitude is the nearest rotation.
    U, _, Vt = np.linalg.svd(T_cam_imu[:3, :3])
    R_cam_imu, r_cam = U @ Vt, T_cam_imu[:3, 3]

    def euler(s, tau, order):
        """(psi, theta, phi) of R_y R_x R_z and their rates, from s(t), tau(t) and derivatives."""
        slope = m.elevation(s[0], 1)
        pitch, roll = m.body_motion(tau[0])
        theta = np.arctan(slope) + pitch
        if order == 0:
            return theta, roll
        dpitch, droll = m.body_motion(tau[0], 1)
        dtheta = m.elevation(s[0], 2) * s[1] / (1.0 + slope**2) + dpitch * tau[1]
        return theta, roll, dtheta, droll * tau[1]

    def rotation(psi, theta, phi):
        return _rot(1, psi) @ _rot(0, theta) @ _rot(2, phi)

    # The IMU origin on the grid (camera pose times the lever arm), then its spline.
    theta_g, phi_g = euler([m.s], [m.tau], 0)
    R_g = rotation(m.heading, theta_g, phi_g)
    p_cam = np.stack([m.x, -(m.elevation(m.s) + CAMERA_HEIGHT), m.z], axis=-1)
    p_spline = CubicSpline(m.t, p_cam + R_g @ r_cam, axis=0)
    p, v, a = (p_spline(times, k) for k in range(3))

    # Attitude and body rate at the samples: splines of heading, arc length and cruise clock.
    splines = [CubicSpline(m.t, y) for y in (m.heading, m.s, m.tau)]
    (psi, dpsi), s, tau = ([sp(times, k) for k in range(2)] for sp in splines)
    theta, phi, dtheta, dphi = euler(s, tau, 1)
    R_raw_cam = rotation(psi, theta, phi)
    # R = R_y(psi) R_x(theta) R_z(phi): body rate R^T dR/dt = Rz^T Rx^T psi' e_y
    # + Rz^T theta' e_x + phi' e_z.
    Rz_T, Rx_T = np.swapaxes(_rot(2, phi), -1, -2), np.swapaxes(_rot(0, theta), -1, -2)
    zero = np.zeros_like(psi)
    w_cam = (
        (Rz_T @ Rx_T @ np.stack([zero, dpsi, zero], -1)[..., None])[..., 0]
        + (Rz_T @ np.stack([dtheta, zero, zero], -1)[..., None])[..., 0]
        + np.stack([zero, zero, dphi], -1)
    )
    R_raw_imu = R_raw_cam @ R_cam_imu
    g_raw = np.array([0.0, GRAVITY, 0.0])
    accel = np.einsum("kji,kj->ki", R_raw_imu, a - g_raw)
    gyro = w_cam @ R_cam_imu  # R_cam_imu^T w_cam, row-wise

    G = traj.G_w_raw
    T_w_imu = np.zeros((len(times), 4, 4))
    T_w_imu[:, :3, :3] = G[:3, :3] @ R_raw_imu
    T_w_imu[:, :3, 3] = p @ G[:3, :3].T + G[:3, 3]
    T_w_imu[:, 3, 3] = 1.0
    return ImuTruth(times=times, T_w_imu=T_w_imu, v_w=v @ G[:3, :3].T, a_w=a @ G[:3, :3].T,
                    accel=accel, gyro=gyro, g_w=G[:3, :3] @ g_raw,
                    R_enu_w=R_ENU_RAW @ G[:3, :3].T)  # fmt: skip


def imu_measurements(
    truth: ImuTruth, noise: ImuNoise | None, seed: int, seq_id: str
) -> tuple[np.ndarray, np.ndarray]:
    """What the accelerometer and gyroscope report, ``(K, 3)`` each: per axis
    ``(1 + scale) * true + bias + bias_walk(t) + white``, see ``ImuNoise`` for the units.

    Per sequence, the scale factors and constant biases come from the stream
    ``(seed, seq, 31, 0)``, the bias walks and white noise from ``(seed, seq, 31, 1)``; ``noise``
    None is the perfect IMU (copies of the truth).
    """
    accel, gyro = truth.accel.copy(), truth.gyro.copy()
    if noise is None:
        return accel, gyro
    K = len(truth.times)
    dt = float(np.median(np.diff(truth.times)))
    const = np.random.default_rng((int(seed), int(seq_id), _STREAM_IMU, 0))
    series = np.random.default_rng((int(seed), int(seq_id), _STREAM_IMU, 1))
    out = []
    for true, scale, bias, walk, white in (
        (accel, noise.accel_scale, noise.accel_bias, noise.accel_bias_walk, noise.accel_white),
        (gyro, noise.gyro_scale, noise.gyro_bias, noise.gyro_bias_walk, noise.gyro_white),
    ):
        s = scale * const.standard_normal(3)
        b = bias * const.standard_normal(3)
        # A random walk of density q: increments of sigma q sqrt(dt) per step, from 0 at t0.
        steps = walk * np.sqrt(dt) * series.standard_normal((K, 3))
        steps[0] = 0.0
        # Continuous white noise of density q, sampled at 1/dt: sigma q / sqrt(dt) per sample.
        n = white / np.sqrt(dt) * series.standard_normal((K, 3))
        out.append((1.0 + s) * true + b + np.cumsum(steps, axis=0) + n)
    return out[0], out[1]


def _yaw_pitch_roll(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """OXTS angles of ``R (K, 3, 3)`` = Rz(yaw) Ry(pitch) Rx(roll) (IMU -> ENU), as the
    devkit's convertOxtsToPose composes them."""
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    return yaw, pitch, roll


def oxts_fields(
    truth: ImuTruth, accel: np.ndarray, gyro: np.ndarray, origin: tuple = ORIGIN
) -> np.ndarray:
    """The ``(K, 30)`` OXTS records (kitti_imu.OXTS_FIELDS) of ``truth`` with the measured
    ``accel``/``gyro (K, 3)``: lat/lon/alt, roll/pitch/yaw, vn/ve and vf/vl/vu exact;
    ax..az and wx..wz as measured, af..au and wf..wu the same vectors in the level heading frame
    (forward, left, up: yaw only), the status fields constant (``OXTS_STATUS``)."""
    p_enu = (truth.T_w_imu[:, :3, 3] - truth.T_w_imu[0, :3, 3]) @ truth.R_enu_w.T
    v_enu = truth.v_w @ truth.R_enu_w.T
    R_enu_imu = truth.R_enu_w @ truth.T_w_imu[:, :3, :3]
    yaw, pitch, roll = _yaw_pitch_roll(R_enu_imu)
    R_level = _rot(2, yaw)  # forward, left, up -> ENU

    def level(x):  # IMU-frame vectors (K, 3) -> forward, left, up
        return np.einsum("kji,kj->ki", R_level, np.einsum("kij,kj->ki", R_enu_imu, x))

    # Inverse of the devkit's latlonToMercator, scale = cos(lat0), about the origin.
    lat0, lon0, alt0 = origin
    scale = np.cos(np.deg2rad(lat0))
    mx = scale * lon0 * np.pi * EARTH_RADIUS / 180.0 + p_enu[:, 0]
    my = scale * EARTH_RADIUS * np.log(np.tan((90.0 + lat0) * np.pi / 360.0)) + p_enu[:, 1]
    lon = mx * 180.0 / (np.pi * EARTH_RADIUS * scale)
    lat = 360.0 / np.pi * np.arctan(np.exp(my / (scale * EARTH_RADIUS))) - 90.0
    v_flu = np.einsum("kji,kj->ki", R_level, v_enu)
    cols = {
        "lat": lat, "lon": lon, "alt": alt0 + p_enu[:, 2],
        "roll": roll, "pitch": pitch, "yaw": yaw,
        "vn": v_enu[:, 1], "ve": v_enu[:, 0],
        "vf": v_flu[:, 0], "vl": v_flu[:, 1], "vu": v_flu[:, 2],
    }  # fmt: skip
    for names, x in ((("ax", "ay", "az"), accel), (("wx", "wy", "wz"), gyro)):
        cols.update(zip(names, x.T, strict=True))
    for names, x in ((("af", "al", "au"), accel), (("wf", "wl", "wu"), gyro)):
        cols.update(zip(names, level(x).T, strict=True))
    status = ("pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode",
              "orimode")  # fmt: skip
    cols.update(zip(status, OXTS_STATUS, strict=True))
    out = np.empty((len(truth.times), len(OXTS_FIELDS)))
    for i, name in enumerate(OXTS_FIELDS):
        out[:, i] = cols[name]
    return out


def write_sequence_imu(
    seq_dir: str | Path,
    traj: Trajectory,
    T_cam0_velo: np.ndarray,
    noise: ImuNoise | None,
    seed: int,
) -> Path:
    """Synthesise and write ``<seq_dir>/oxts/`` for one sequence; returns the folder."""
    truth = imu_truth(traj, T_cam0_velo)
    accel, gyro = imu_measurements(truth, noise, seed, traj.seq_id)
    return write_imu(
        seq_dir,
        truth.times,
        oxts_fields(truth, accel, gyro),
        T_VELO_IMU,
        calib_time="synthetic (KITTI raw 2011_09_26 calib_imu_to_velo.txt, R = I)",
    )


# --------------------------------------------------------------------------------- reading back


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` of rotation vectors ``(..., 3)`` (Rodrigues)."""
    phi = np.asarray(phi, dtype=np.float64)
    th = np.linalg.norm(phi, axis=-1)[..., None, None]
    W = np.zeros(phi.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -phi[..., 2], phi[..., 1], -phi[..., 0]
    W[..., 1, 0], W[..., 2, 0], W[..., 2, 1] = phi[..., 2], -phi[..., 1], phi[..., 0]
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    A = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    B = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + A * W + B * (W @ W)


def strapdown(
    times: np.ndarray,
    accel: np.ndarray,
    gyro: np.ndarray,
    T_w_imu0: np.ndarray,
    v_w0: np.ndarray,
    g_w: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Dead reckoning: integrate ``accel``/``gyro (K, 3)`` (IMU frame) at ``times (K,)`` from the
    pose ``T_w_imu0 (4, 4)`` and velocity ``v_w0 (3,)``, gravity ``g_w (3,)``; returns
    ``T_w_imu (K, 4, 4)`` and ``v_w (K, 3)``.

    Each step takes the rates and forces as linear in time between samples: the rotation by the
    mean rate plus the coning term ``dt^2 / 12 w_k x w_k+1``, the velocity by the trapezoid of
    the world-frame acceleration, the position by the exact double integral of a linear
    acceleration.
    """
    times = np.asarray(times, dtype=np.float64)
    K = len(times)
    R = np.empty((K, 3, 3))
    R[0] = np.asarray(T_w_imu0)[:3, :3]
    dts = np.diff(times)
    dphi = 0.5 * (gyro[1:] + gyro[:-1]) * dts[:, None] + np.cross(gyro[:-1], gyro[1:]) * (
        dts[:, None] ** 2 / 12.0
    )
    steps = so3_exp(dphi)
    for k in range(K - 1):
        R[k + 1] = R[k] @ steps[k]
    a_w = np.einsum("kij,kj->ki", R, accel) + np.asarray(g_w)
    v = np.empty((K, 3))
    p = np.empty((K, 3))
    v[0], p[0] = v_w0, np.asarray(T_w_imu0)[:3, 3]
    dv = 0.5 * (a_w[1:] + a_w[:-1]) * dts[:, None]
    v[1:] = v[0] + np.cumsum(dv, axis=0)
    dp = v[:-1] * dts[:, None] + (2.0 * a_w[:-1] + a_w[1:]) * (dts[:, None] ** 2 / 6.0)
    p[1:] = p[0] + np.cumsum(dp, axis=0)
    T = np.zeros((K, 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, p, 1.0
    return T, v
