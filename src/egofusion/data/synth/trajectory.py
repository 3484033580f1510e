"""Ego trajectories that move like KITTI: a smooth speed profile and a piecewise turn schedule.

First stage of the synthetic world. Per sequence, a yaw-rate schedule (straights with small
wander, turns with raised-cosine ramps) and a speed profile (slowing into sharp turns) are
integrated at 50 Hz; the road is derived from the resulting path (scene.py), and a road
elevation profile pitches the camera by a few degrees and the body rocks on its suspension by
a few tenths (pitch and roll), so 3-DoF is only an approximation.
Targets per sequence come from REFERENCE.md, "Real KITTI motion".

Frames: the raw world is KITTI-like (x right, y down, z forward, yaw about y); the returned
``G_w_raw`` maps it to the final world, in which the first camera pose is the identity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egofusion.geometry import se3_inverse

__all__ = [
    "MotionProfile",
    "MOTION_PROFILES",
    "Trajectory",
    "generate_trajectory",
    "motion_stats",
    "CAMERA_HEIGHT",
    "FRAME_DT",
]

FRAME_DT = 0.1  # KITTI runs at 10 Hz
SUBSTEPS = 5  # integration steps per frame (50 Hz) so turns integrate smoothly
CAMERA_HEIGHT = 1.65  # m, cam0 above the road (KITTI setup paper)
ROAD_BEHIND = 60.0  # m of road built behind the start, so the first frames see a road
ROAD_AHEAD = 170.0  # m of road built past the last frame (LiDAR range 120 m + margin)


@dataclass(frozen=True)
class MotionProfile:
    """Targets of one sequence (REFERENCE.md table) and the style of its turns.

    Speeds in m/s, yaw rates in deg/s, ``turn_share`` = share of frames above 10 deg/s.
    ``kind``: "residential" (sharp ~90 deg turns, slowing down), "highway" (long gentle curves)
    or "straight" (no turns, yaw rate stays under ``yaw_max``).
    """

    mean_speed: float
    max_speed: float
    yaw_max: float
    turn_share: float
    pitch_max: float
    kind: str = "residential"


MOTION_PROFILES: dict[str, MotionProfile] = {
    "00": MotionProfile(8.2, 13.4, 47.8, 0.19, 4.6),
    "01": MotionProfile(22.3, 27.4, 27.4, 0.17, 6.4, kind="highway"),
    "02": MotionProfile(10.9, 15.4, 37.9, 0.20, 8.1),
    "03": MotionProfile(7.0, 9.7, 32.6, 0.06, 7.7),
    "04": MotionProfile(14.6, 16.4, 1.2, 0.00, 0.5, kind="straight"),
    "05": MotionProfile(8.0, 12.1, 33.9, 0.16, 4.1),
    "06": MotionProfile(11.2, 15.1, 41.8, 0.11, 5.0),
    "07": MotionProfile(6.3, 12.1, 34.6, 0.22, 3.3),
    "08": MotionProfile(7.9, 13.0, 35.3, 0.20, 5.1),
    "09": MotionProfile(10.7, 15.4, 34.4, 0.24, 7.1),
    "10": MotionProfile(7.7, 15.2, 39.4, 0.14, 10.0),
}


@dataclass(frozen=True)
class Trajectory:
    """Ego motion of one sequence plus the dense road centreline it implies.

    Frame arrays have length N (frames): ``times (N,)`` s, ``T_w_cam0 (N, 4, 4)`` final world,
    ``s (N,)`` arc length (m) along the road, ``speed (N,)`` m/s, ``yaw_rate (N,)`` rad/s,
    ``pitch (N,)`` rad (positive = nose up). Road arrays have length M, ``road_ds`` m apart, in
    the raw world: ``road_s (M,)``, ``road_xz (M, 2)``, ``road_heading (M,)`` rad (unwrapped,
    forward = (sin, 0, cos)), ``road_h (M,)`` elevation (m, up), ``road_slope (M,)`` dh/ds.
    ``G_w_raw (4, 4)`` maps raw-world points to the final world.
    """

    seq_id: str
    times: np.ndarray
    T_w_cam0: np.ndarray
    s: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    pitch: np.ndarray
    road_s: np.ndarray
    road_xz: np.ndarray
    road_heading: np.ndarray
    road_h: np.ndarray
    road_slope: np.ndarray
    road_ds: float
    G_w_raw: np.ndarray

    def road_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Interpolate the road at arc lengths ``s (K,)``: ``xz (K, 2)``, heading, h, slope."""
        s = np.asarray(s, dtype=np.float64)
        xz = np.stack(
            [
                np.interp(s, self.road_s, self.road_xz[:, 0]),
                np.interp(s, self.road_s, self.road_xz[:, 1]),
            ],
            axis=-1,
        )
        heading = np.interp(s, self.road_s, self.road_heading)
        h = np.interp(s, self.road_s, self.road_h)
        slope = np.interp(s, self.road_s, self.road_slope)
        return xz, heading, h, slope


def _raised_cosine(x: np.ndarray) -> np.ndarray:
    """0 -> 1 smooth ramp for x in [0, 1] (clipped outside): C1-continuous yaw-rate ramps."""
    x = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _turn_schedule(
    prof: MotionProfile, duration: float, rng: np.random.Generator
) -> list[tuple[float, float, float, float, float]]:
    """Turns as ``(t_start, ramp, plateau, omega_peak rad/s, corner_speed m/s)``, in time order."""
    turns: list[tuple[float, float, float, float, float]] = []
    if prof.kind == "straight":
        return turns
    # Mean time above 10 deg/s per turn, to space the straights for the target turn share.
    t = rng.uniform(1.0, 4.0)  # a turn early, so even 12 s sequences (default preset) turn
    first = True
    while t < duration:
        if prof.kind == "highway":
            omega = np.deg2rad(rng.uniform(0.55, 0.97) * prof.yaw_max)
            angle = np.deg2rad(rng.uniform(25.0, 70.0))
            radius = rng.uniform(40.0, 60.0)
        elif rng.random() < 0.7 or first:  # a sharp corner at an intersection
            omega = np.deg2rad(rng.uniform(0.75, 0.97) * prof.yaw_max)
            angle = np.deg2rad(rng.uniform(70.0, 100.0))
            radius = rng.uniform(9.0, 14.0)
        else:  # a bend of the street
            omega = np.deg2rad(rng.uniform(12.0, 20.0))
            angle = np.deg2rad(rng.uniform(15.0, 40.0))
            radius = rng.uniform(25.0, 45.0)
        ramp = min(rng.uniform(0.7, 1.2), angle / omega)
        plateau = max(angle / omega - ramp, 0.0)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        first = False
        turns.append((t, ramp, plateau, sign * omega, omega * radius))
        busy = 2.0 * ramp + plateau
        straight_mean = busy * (1.0 - prof.turn_share) / max(prof.turn_share, 0.02)
        t += busy + rng.uniform(0.6, 1.4) * straight_mean
    return turns


def _smooth_noise(
    t: np.ndarray, rng: np.random.Generator, periods: tuple[float, ...]
) -> np.ndarray:
    """Sum of unit sinusoids with random phases and periods near ``periods`` (s); ~[-1, 1]."""
    out = np.zeros_like(t)
    for p in periods:
        per = p * rng.uniform(0.7, 1.3)
        out += np.sin(2.0 * np.pi * t / per + rng.uniform(0, 2 * np.pi))
    return out / len(periods)


def generate_trajectory(seq_id: str, n_frames: int, seed: int = 0) -> Trajectory:
    """Ego trajectory of ``n_frames`` frames for sequence ``seq_id``, deterministic in ``seed``.

    The random stream is ``numpy.random.default_rng((seed, int(seq_id), 0))``.
    """
    if n_frames < 2:
        raise ValueError(f"a sequence needs at least 2 frames, got {n_frames}")
    prof = MOTION_PROFILES.get(seq_id)
    if prof is None:
        raise KeyError(
            f"no motion profile for sequence {seq_id!r}; known: {', '.join(MOTION_PROFILES)}"
        )
    rng = np.random.default_rng((seed, int(seq_id), 0))
    t_frames = n_frames * FRAME_DT
    duration = t_frames + ROAD_AHEAD / 5.0  # enough time to drive ROAD_AHEAD past the end
    dt = FRAME_DT / SUBSTEPS
    t = np.arange(int(round(duration / dt)) + 1) * dt

    # Yaw rate: small wander on straights (bounded so 04 stays under ~1.2 deg/s) plus turns.
    wander = 0.35 * prof.yaw_max if prof.kind == "straight" else 1.2
    omega = np.deg2rad(wander) * _smooth_noise(t, rng, (7.0, 13.0, 29.0))
    slow = np.zeros_like(t)  # 0..1 weight of the corner speed
    corner = np.full_like(t, np.inf)
    for t0, ramp, plateau, om, v_corner in _turn_schedule(prof, duration, rng):
        up = _raised_cosine((t - t0) / ramp)
        down = 1.0 - _raised_cosine((t - t0 - ramp - plateau) / ramp)
        omega += om * up * down
        # Brake over 2.5 s before the corner, accelerate out over 2 s after it.
        w = _raised_cosine((t - t0 + 2.5) / 2.5) * (
            1.0 - _raised_cosine((t - t0 - 2 * ramp - plateau) / 2.0)
        )
        take = w > slow
        slow[take] = w[take]
        corner[take] = v_corner
    # Speed: a smooth base around the mean, blended towards the corner speed in turns, then
    # rescaled so the frames' mean matches the KITTI table.
    base = 1.0 + 0.3 * _smooth_noise(t, rng, (18.0, 41.0))
    in_frames = t <= t_frames
    speed = base
    scale = prof.mean_speed
    for _ in range(3):
        vb = np.minimum(scale * base, 0.97 * prof.max_speed)
        speed = (1.0 - slow) * vb + slow * np.minimum(vb, corner)
        scale *= prof.mean_speed / max(speed[in_frames].mean(), 1e-3)
    speed = np.clip(speed, 1.0, prof.max_speed)

    heading = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * dt)])
    ds = 0.5 * (speed[1:] + speed[:-1]) * dt
    s_t = np.concatenate([[0.0], np.cumsum(ds)])
    # Position: integrate the mid-step heading (midpoint rule; exact enough at 50 Hz).
    h_mid = 0.5 * (heading[1:] + heading[:-1])
    xz = np.zeros((t.size, 2))
    xz[1:, 0] = np.cumsum(ds * np.sin(h_mid))
    xz[1:, 1] = np.cumsum(ds * np.cos(h_mid))

    # Dense road centreline by arc length: straight extension behind the start, then the path.
    road_ds = 1.0
    road_s = np.arange(-ROAD_BEHIND, s_t[-1], road_ds)
    ahead = road_s >= 0
    road_heading = np.where(ahead, np.interp(road_s, s_t, heading), 0.0)
    road_xz = np.stack(
        [np.where(ahead, np.interp(road_s, s_t, xz[:, 0]), 0.0),
         np.where(ahead, np.interp(road_s, s_t, xz[:, 1]), road_s)],
        axis=-1,
    )  # fmt: skip

    # Elevation profile: three sinusoids in arc length, scaled so the largest pitch over the
    # frames' stretch, relative to the first frame (the poses' reference), is 60-90 % of the
    # sequence's real maximum.
    lam = np.array([rng.uniform(120, 250), rng.uniform(300, 600), rng.uniform(800, 1500)])
    amp = np.array([0.25, 0.5, 1.0]) * lam / lam[-1]
    phase = rng.uniform(0, 2 * np.pi, 3)

    def elevation(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        arg = 2 * np.pi * s[..., None] / lam + phase
        return (amp * np.sin(arg)).sum(-1), (amp * 2 * np.pi / lam * np.cos(arg)).sum(-1)

    s_frames = np.interp(np.arange(n_frames) * FRAME_DT, t, s_t)
    # A fixed stretch, so short sequences (default preset) are not exaggerated to fit the target.
    probe = np.linspace(-ROAD_BEHIND, max(s_frames[-1], 1500.0), 4000)
    target_slope = np.tan(np.deg2rad(prof.pitch_max * rng.uniform(0.6, 0.9)))
    k = target_slope / max(np.abs(elevation(probe)[1] - elevation(np.zeros(1))[1]).max(), 1e-9)
    road_h, road_slope = (k * a for a in elevation(road_s))

    # Frame poses in the raw world: camera above the road, yawed by heading, pitched by slope.
    idx = np.arange(n_frames) * SUBSTEPS
    psi = heading[idx]
    h_f, slope_f = (k * a for a in elevation(s_frames))
    body_pitch, body_roll = _body_motion(np.arange(n_frames) * FRAME_DT, seed, seq_id)
    theta = np.arctan(slope_f) + body_pitch
    cy, sy, ct, st = np.cos(psi), np.sin(psi), np.cos(theta), np.sin(theta)
    T_raw = np.zeros((n_frames, 4, 4))
    # R = R_y(psi) @ R_x(theta); R_x(theta) tilts z towards -y (up) for theta > 0.
    R_y = np.zeros((n_frames, 3, 3))
    R_y[:, 0, 0], R_y[:, 0, 2], R_y[:, 1, 1], R_y[:, 2, 0], R_y[:, 2, 2] = cy, sy, 1, -sy, cy
    R_x = np.zeros((n_frames, 3, 3))
    R_x[:, 0, 0], R_x[:, 1, 1], R_x[:, 1, 2], R_x[:, 2, 1], R_x[:, 2, 2] = 1, ct, -st, st, ct
    cr, sr = np.cos(body_roll), np.sin(body_roll)
    R_z = np.zeros((n_frames, 3, 3))
    R_z[:, 0, 0], R_z[:, 0, 1], R_z[:, 1, 0], R_z[:, 1, 1], R_z[:, 2, 2] = cr, -sr, sr, cr, 1
    T_raw[:, :3, :3] = R_y @ R_x @ R_z
    T_raw[:, 0, 3] = xz[idx, 0]
    T_raw[:, 1, 3] = -(h_f + CAMERA_HEIGHT)
    T_raw[:, 2, 3] = xz[idx, 1]
    T_raw[:, 3, 3] = 1.0
    G_w_raw = se3_inverse(T_raw[0])
    T_w_cam0 = G_w_raw @ T_raw
    T_w_cam0[0] = np.eye(4)  # exactly, not up to rounding

    return Trajectory(
        seq_id=seq_id,
        times=np.arange(n_frames) * FRAME_DT,
        T_w_cam0=T_w_cam0,
        s=s_frames,
        speed=speed[idx],
        yaw_rate=omega[idx],
        pitch=theta,
        road_s=road_s,
        road_xz=road_xz,
        road_heading=road_heading,
        road_h=road_h,
        road_slope=road_slope,
        road_ds=road_ds,
        G_w_raw=G_w_raw,
    )


def _body_motion(t: np.ndarray, seed: int, seq_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Pitch and roll (rad) of the car body on its suspension at times ``t (N,)``.

    A few tenths of a degree at 0.5-2 Hz, as road unevenness rocks a real car. Besides
    realism this matters for LiDAR odometry: with a rigidly level sensor every beam draws the
    same circle on the ground in every frame, and ICP takes "no motion" for a perfect fit.
    Random stream ``(seed, seq, 3)``, so the path itself does not change with it.
    """
    rng = np.random.default_rng((seed, int(seq_id), 3))
    out = []
    for amp_deg in (rng.uniform(0.25, 0.4), rng.uniform(0.15, 0.25)):
        freq = rng.uniform(0.5, 2.0, 3)
        w = np.array([0.6, 0.3, 0.1])
        phase = rng.uniform(0, 2 * np.pi, 3)
        out.append(
            np.deg2rad(amp_deg) * (w * np.sin(2 * np.pi * freq * t[:, None] + phase)).sum(-1)
        )
    return out[0], out[1]


def motion_stats(T_w_cam: np.ndarray, dt: float = FRAME_DT) -> dict[str, float]:
    """The REFERENCE.md table's statistics of poses ``(N, 4, 4)``: speed m/s, yaw rate deg/s.

    Speed from planar (x, z) steps; yaw rate from the relative yaw of consecutive frames; pitch
    from the camera's forward axis against the first frame's road plane.
    """
    from egofusion.geometry import relative_targets

    rel = relative_targets(T_w_cam)
    speed = np.hypot(rel[:, 0], rel[:, 1]) / dt
    yaw_rate = np.abs(np.rad2deg(rel[:, 2])) / dt
    fwd = T_w_cam[:, :3, 2]
    pitch = np.rad2deg(np.arcsin(np.clip(-fwd[:, 1], -1, 1)))
    return {
        "frames": float(T_w_cam.shape[0]),
        "length_m": float(speed.sum() * dt),
        "speed_mean": float(speed.mean()),
        "speed_max": float(speed.max()),
        "yaw_rate_mean_abs": float(yaw_rate.mean()),
        "yaw_rate_p99": float(np.percentile(yaw_rate, 99)),
        "yaw_rate_max": float(yaw_rate.max()),
        "turn_share": float((yaw_rate > 10.0).mean()),
        "pitch_max_abs": float(np.abs(pitch).max()),
    }
