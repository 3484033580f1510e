"""Ego trajectories that move like KITTI: a smooth speed profile and a piecewise turn schedule.

First stage of the synthetic world. Per sequence, a yaw-rate schedule (straights with small
wander, turns with raised-cosine ramps) and a cruise speed profile (slowing into sharp turns) are
laid out on a cruise clock; stops and slow traffic then slow that clock down (a time warp, so
the path, its corners and the heading per metre stay as they are, and a stopped car's heading
stays still), and the result is integrated at 50 Hz; the road is derived from the resulting
path (scene.py), and a road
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
    "MotionTrack",
    "generate_trajectory",
    "motion_stats",
    "CAMERA_HEIGHT",
    "FRAME_DT",
    "A_MAX",
    "SLOW_STEPS",
    "slow_step_counts",
]

FRAME_DT = 0.1  # KITTI runs at 10 Hz
SUBSTEPS = 5  # integration steps per frame (50 Hz) so turns integrate smoothly
CAMERA_HEIGHT = 1.65  # m, cam0 above the road (KITTI setup paper)
ROAD_BEHIND = 60.0  # m of road built behind the start, so the first frames see a road
ROAD_AHEAD = 170.0  # m of road built past the last frame (LiDAR range 120 m + margin)
#: Peak longitudinal acceleration and deceleration (m/s^2) of stops and slowdowns. Routine stops
#: for a known hazard peak at about 0.25 g (Roenitz, Happer, Johal, Overgaard, "Characteristic
#: vehicular deceleration for known hazards", SAE); AASHTO's stopping-sight-distance design uses
#: 3.4 m/s^2 as what most drivers find comfortable, the bound the tests check. 3.0, not 2.5:
#: the default preset's 12 s sequences must hold a whole stop or queue (07: 8 % of frames below
#: 1 m/s and 34 % below 5 m/s), which at 2.5 leaves too little time at cruise speed.
A_MAX = 3.0
ACC_LIMIT = 3.3  # m/s^2: an episode that, on top of a corner's braking, needs more is not used
#: Frame steps (m) of REFERENCE.md's table "Stops and slow traffic": shares below 0.1/0.3/0.5 m.
SLOW_STEPS = (0.1, 0.3, 0.5)
#: Weights of the three sinusoids of each body angle (pitch, roll) in ``_body_motion``.
BODY_WEIGHTS = np.array([0.6, 0.3, 0.1])


@dataclass(frozen=True)
class MotionProfile:
    """Targets of one sequence (REFERENCE.md table) and the style of its turns.

    Speeds in m/s, yaw rates in deg/s, ``turn_share`` = share of frames above 10 deg/s.
    ``slow_shares``: shares of frame steps below ``SLOW_STEPS`` (0.1, 0.3, 0.5 m), i.e. of time
    below 1, 3 and 5 m/s: stops, creeping and slow traffic.
    ``kind``: "residential" (sharp ~90 deg turns, slowing down), "highway" (long gentle curves)
    or "straight" (no turns, yaw rate stays under ``yaw_max``).
    """

    mean_speed: float
    max_speed: float
    yaw_max: float
    turn_share: float
    pitch_max: float
    slow_shares: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind: str = "residential"


MOTION_PROFILES: dict[str, MotionProfile] = {
    "00": MotionProfile(8.2, 13.4, 47.8, 0.19, 4.6, (0.006, 0.030, 0.136)),
    "01": MotionProfile(22.3, 27.4, 27.4, 0.17, 6.4, kind="highway"),
    "02": MotionProfile(10.9, 15.4, 37.9, 0.20, 8.1, (0.0, 0.003, 0.015)),
    "03": MotionProfile(7.0, 9.7, 32.6, 0.06, 7.7, (0.019, 0.108, 0.175)),
    "04": MotionProfile(14.6, 16.4, 1.2, 0.00, 0.5, kind="straight"),
    "05": MotionProfile(8.0, 12.1, 33.9, 0.16, 4.1, (0.028, 0.055, 0.187)),
    "06": MotionProfile(11.2, 15.1, 41.8, 0.11, 5.0, (0.0, 0.0, 0.035)),
    "07": MotionProfile(6.3, 12.1, 34.6, 0.22, 3.3, (0.083, 0.196, 0.343)),
    "08": MotionProfile(7.9, 13.0, 35.3, 0.20, 5.1, (0.013, 0.064, 0.176)),
    "09": MotionProfile(10.7, 15.4, 34.4, 0.24, 7.1, (0.0, 0.002, 0.012)),
    "10": MotionProfile(7.7, 15.2, 39.4, 0.14, 10.0, (0.041, 0.134, 0.193)),
}


#: Grid seconds the motion track keeps past the last frame, so the IMU's spline (imu.py) has
#: samples on both sides of every frame it covers but the first.
TRACK_MARGIN_S = 1.0


@dataclass(frozen=True)
class MotionTrack:
    """The ego motion on the 50 Hz integration grid (``SUBSTEPS`` per frame), from the first
    frame to ``TRACK_MARGIN_S`` past the last: what the IMU (imu.py) differentiates.

    Grid arrays ``(K,)`` at real times ``t = j * dt`` (frame ``i`` is grid point
    ``i * SUBSTEPS``), in the raw world (x right, y down, z forward): ``heading`` rad (yaw
    about y, unwrapped), ``x``, ``z`` m, ``s`` m of arc length, ``speed`` m/s, ``tau`` s of the
    cruise clock. Two parts are closed-form, so their derivatives are exact: the road elevation
    ``h(s) = sum(elev_amp * sin(2 pi s / elev_lam + elev_phase))`` (m, up; the camera is
    ``CAMERA_HEIGHT`` above it and pitched by ``arctan(dh/ds)``) and the body's pitch and roll
    on its suspension, ``body = ((amp, freq (3,), phase (3,)) pitch, (...) roll)``: rad, Hz,
    rad of ``amp * sum(BODY_WEIGHTS * sin(2 pi freq tau + phase))`` in the cruise clock.
    A frame's pose (``Trajectory.T_w_cam0``) is
    ``G_w_raw @ [R_y(heading) R_x(arctan(h') + pitch) R_z(roll) | (x, -(h + CAMERA_HEIGHT), z)]``
    at its grid point.
    """

    dt: float
    t: np.ndarray
    heading: np.ndarray
    x: np.ndarray
    z: np.ndarray
    s: np.ndarray
    speed: np.ndarray
    tau: np.ndarray
    elev_amp: np.ndarray
    elev_lam: np.ndarray
    elev_phase: np.ndarray
    body: tuple[tuple[float, np.ndarray, np.ndarray], tuple[float, np.ndarray, np.ndarray]]

    def elevation(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        """``d^order h / ds^order`` (m per m^order) at arc lengths ``s (K,)``, order 0-3."""
        k = 2.0 * np.pi / self.elev_lam
        arg = np.asarray(s, dtype=np.float64)[..., None] * k + self.elev_phase
        wave = (np.sin, np.cos, lambda a: -np.sin(a), lambda a: -np.cos(a))[order](arg)
        return (self.elev_amp * k**order * wave).sum(-1)

    def body_motion(self, tau: np.ndarray, order: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``d^order / dtau^order`` of the body's (pitch, roll) (rad per s^order) at cruise
        clock times ``tau (K,)``, order 0-2."""
        tau = np.asarray(tau, dtype=np.float64)
        out = []
        for amp, freq, phase in self.body:
            w = 2.0 * np.pi * freq
            arg = w * tau[..., None] + phase
            wave = (np.sin, np.cos, lambda a: -np.sin(a))[order](arg)
            out.append(amp * (BODY_WEIGHTS * w**order * wave).sum(-1))
        return out[0], out[1]


@dataclass(frozen=True)
class Trajectory:
    """Ego motion of one sequence plus the dense road centreline it implies.

    Frame arrays have length N (frames): ``times (N,)`` s, ``T_w_cam0 (N, 4, 4)`` final world,
    ``s (N,)`` arc length (m) along the road, ``speed (N,)`` m/s, ``yaw_rate (N,)`` rad/s,
    ``pitch (N,)`` rad (positive = nose up), ``tau (N,)`` s the cruise clock (it stands still while
    the car stands still: a stop is a pause of the cruise schedule). Road arrays have length M, ``road_ds`` m apart, in
    the raw world: ``road_s (M,)``, ``road_xz (M, 2)``, ``road_heading (M,)`` rad (unwrapped,
    forward = (sin, 0, cos)), ``road_h (M,)`` elevation (m, up), ``road_slope (M,)`` dh/ds.
    ``G_w_raw (4, 4)`` maps raw-world points to the final world. ``motion``: the same motion
    at the 50 Hz integration step between the frames (``MotionTrack``), for the IMU.
    """

    seq_id: str
    times: np.ndarray
    T_w_cam0: np.ndarray
    s: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    pitch: np.ndarray
    tau: np.ndarray
    road_s: np.ndarray
    road_xz: np.ndarray
    road_heading: np.ndarray
    road_h: np.ndarray
    road_slope: np.ndarray
    road_ds: float
    G_w_raw: np.ndarray
    #: the motion between the frames on the 50 Hz grid, for the IMU (None: not kept)
    motion: MotionTrack | None = None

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


# Stops and slow traffic. An episode is a speed programme in real time: from the cruise speed
# down through creeping plateaus to its slowest level, a dwell there (0 m/s: a stop), then
# pulling away to the cruise profile. Each speed change holds the acceleration at A_MAX between
# raised-cosine onsets and releases of JERK_TIME s (peak jerk A_MAX * pi / (2 JERK_TIME), about
# 5.9 m/s^3, brisk urban driving), so speed and acceleration are continuous. A gentler onset
# lingers near each level: a brief dip just under 3 m/s (00's 0.6 % / 3.0 % / 13.6 %) would then
# spend too many frames below it.
JERK_TIME = 0.8
_CREEP = (4.0, 2.0)  # m/s: creeping plateaus in the 3-5 and 1-3 m/s bands (slow traffic)
# Slowest levels (m/s); just under a band's edge too, for brief dips as in slow traffic.
_TROUGHS = (0.0, 0.3, 0.6, 0.9, 1.3, 1.7, 2.1, 2.5, 2.8, 2.95, 3.4, 3.8, 4.2, 4.6, 4.8, 4.95, 4.98)
_EPISODE_EVERY = 240.0  # s of sequence per episode in long sequences
_STARTS = 12  # candidate start times per episode


def _ramp_time(va: float, vb: float) -> float:
    """Duration (s) of a speed change va -> vb: at A_MAX, plus the onset and release."""
    dv = abs(vb - va)
    return dv / A_MAX + min(JERK_TIME, dv / A_MAX)


def _ramp_shape(u: np.ndarray, dur: float) -> np.ndarray:
    """Share 0..1 of the speed change done at times ``u`` (s) into a change of ``dur`` s
    (``_ramp_time``): a raised-cosine onset of the acceleration, a plateau, the mirrored release."""
    tj = dur / 2.0 if dur <= 2.0 * JERK_TIME else JERK_TIME  # short changes: no plateau
    a = 1.0 / (dur - tj)  # plateau acceleration in shares per second

    def onset(x: np.ndarray) -> np.ndarray:  # share done x s into the onset
        return 0.5 * a * (x - tj / np.pi * np.sin(np.pi * x / tj))

    u = np.clip(u, 0.0, dur)
    mid = 0.5 * a * tj + a * (u - tj)
    return np.where(u < tj, onset(u), np.where(u > dur - tj, 1.0 - onset(dur - u), mid))


def _programme(v_ref: float, v_end: float, levels: list[float], dwells: list[float]) -> list[tuple]:
    """Pieces ``(duration s, v_start, v_end)`` of an episode: ramps and dwells (v_start == v_end).

    ``None`` stands for the live cruise speed (``v_ref`` when it starts, at most ``v_end`` when
    it ends), so the episode leaves and rejoins the cruise profile without a jump in speed.
    """
    pieces, v = [], None
    for lv, d in zip(levels, dwells, strict=True):
        pieces.append((_ramp_time(v_ref if v is None else v, lv), v, lv))
        if d > 0:
            pieces.append((d, lv, lv))
        v = lv
    pieces.append((_ramp_time(v, v_end), v, None))
    return pieces


_G_Y = np.linspace(0.0, 1.0, 401)
_G = _G_Y - np.sin(np.pi * _G_Y) / np.pi  # onset share (scaled) y -> g(y), increasing 0 -> 1


def _ramp_time_at(share: float, dur: float) -> float:
    """Inverse of ``_ramp_shape``: the time (s) into a change of ``dur`` s at which ``share``
    of it is done."""
    tj = dur / 2.0 if dur <= 2.0 * JERK_TIME else JERK_TIME
    a = 1.0 / (dur - tj)
    edge = 0.5 * a * tj
    if share <= edge:
        return tj * float(np.interp(share / edge, _G, _G_Y))
    if share >= 1.0 - edge:
        return dur - tj * float(np.interp((1.0 - share) / edge, _G, _G_Y))
    return tj + (share - edge) / a


def _time_below(pieces: list[tuple], v_ref: float, v_end: float) -> np.ndarray:
    """Times (s) the programme ``pieces`` spends below 1, 3 and 5 m/s ``(3,)``, with the cruise
    speed taken as ``v_ref`` at the start and ``v_end`` at the end."""
    out = np.zeros(3)
    for dur, va, vb in pieces:
        va, vb = (v_ref if va is None else va), (v_end if vb is None else vb)
        for k, step in enumerate(SLOW_STEPS):
            x = step / FRAME_DT
            if max(va, vb) < x or (va == vb and va < x):
                out[k] += dur
            elif min(va, vb) < x and va != vb:
                u = _ramp_time_at((x - va) / (vb - va), dur)
                out[k] += u if vb > va else dur - u
    return out


def _share_loss(times: np.ndarray, want: np.ndarray) -> float:
    """How far times below 1/3/5 m/s ``(3,)`` s are from ``want (3,)`` s: bands outside a factor
    of 2 of the target in whole frames (floor / ceil) count 1 each, plus a small log distance."""
    got, tgt = times / FRAME_DT, want / FRAME_DT
    outside = (np.round(got) < np.floor(tgt / 2)) | (np.round(got) > np.ceil(2 * tgt))
    return float(outside.sum() + 0.1 * (np.log((got + 0.5) / (tgt + 0.5)) ** 2).sum())


def _design_episode(
    v_ref: float, v_ahead, budget: np.ndarray, fit: float, top: int = 1
) -> list[tuple[list[tuple], float, tuple]]:
    """The episode whose times below 1, 3, 5 m/s come closest to ``budget (3,)`` s, no longer
    than ``fit`` s, leaving cruise speed ``v_ref``: the ``top`` best as
    ``(pieces, duration, programme arguments)``, best first; empty if none beats cruising on. ``v_ahead(d, T)`` is the fastest cruise speed over T s
    of the cruise clock from where the episode has gone ``d`` m: the pull-away is sized to it.
    """
    thr = np.asarray(SLOW_STEPS) / FRAME_DT
    stay = _share_loss(np.zeros(3), budget)
    found = []
    options = [(v, c) for v in _TROUGHS for c in ((), (_CREEP[0],), (_CREEP[1],), _CREEP)]
    for v_min, creep in options:
        if v_min >= 0.8 * v_ref or any(not v_min + 0.5 < c < 0.8 * v_ref for c in creep):
            continue
        levels = [*creep, v_min]
        dwells = [0.0] * len(levels)
        pieces = _programme(v_ref, v_ref, levels, dwells)
        if sum(pc[0] for pc in pieces) > fit:
            continue  # too long even without dwells (and the pull-away only gets longer)
        gone = sum(d * ((v_ref if a is None else a) + b) / 2 for d, a, b in pieces[:-1])
        v_end = max(v_ahead(gone, pieces[-1][0]), v_min + 0.5)
        pieces = _programme(v_ref, v_end, levels, dwells)
        base = _time_below(pieces, v_ref, v_end)
        added = np.zeros(3)
        for k in range(len(levels) - 1, -1, -1):  # deepest first: its dwell counts everywhere
            above = thr > levels[k]
            j = int(np.argmax(above))
            dwells[k] = max(0.0, float(budget[j] - base[j] - added[j]))
            added[above] += dwells[k]
        pieces = _programme(v_ref, v_end, levels, dwells)
        dur = sum(pc[0] for pc in pieces)
        val = _share_loss(base + added, budget)
        if dur <= fit and val < stay:
            found.append((val, len(found), (pieces, dur, (v_ref, v_end, levels, dwells))))
    return [f[2] for f in sorted(found)[:top]]


def _slow_traffic(
    prof: MotionProfile,
    t: np.ndarray,
    speed_c: np.ndarray,
    window: float,
    draws: np.ndarray,
    plan: list | None = None,
) -> tuple[np.ndarray, np.ndarray, list]:
    """Stops and slow traffic as a pause of the cruise clock: ``(speed (T,), tau (T,))`` at real
    times ``arange(T) * dt`` (the 50 Hz spacing of the cruise grid ``t``), ``tau`` the cruise
    clock, ``d tau / dt = speed / speed_c(tau)``.

    ``speed_c`` is the cruise speed on ``t``. The frames' ``window`` s is split into one slot per
    ``_EPISODE_EVERY`` s; each slot gets the episode (designed by ``_design_episode`` to start
    at one of the times ``draws``, uniform numbers, pick) whose slot then spends closest to the
    profile's ``slow_shares`` of its time below 1/3/5 m/s, corners' braking included, or none.
    Returns the ``plan`` too (per slot the chosen start and programme, or None), which a call on
    a rescaled cruise can take to drive the same episodes without searching again.
    """
    dt = float(t[1] - t[0])
    n_ep = max(1, int(round(window / _EPISODE_EVERY)))
    slot = window / n_ep
    n_slot = int(round(slot / dt))
    want = np.asarray(prof.slow_shares) * slot
    sc = speed_c.tolist()

    def cruise(tau: float) -> float:
        i = min(int(tau / dt), len(sc) - 2)
        f = tau / dt - i
        return sc[i] * (1.0 - f) + sc[i + 1] * f

    def run(
        tau: float, n: int, i0: int, pieces: list[tuple], skip: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """``n`` samples from cruise clock ``tau``: cruise, then from sample ``i0`` on the
        programme ``pieces`` (stepped sample by sample: the cruise clock follows the car),
        less its first ``skip`` samples (an episode under way when the sequence starts)."""
        i0 = min(i0, n) if pieces else n
        taus = [tau + np.arange(i0) * dt]
        tau += i0 * dt
        v_out, tau_out = [np.zeros(0)], [np.zeros(0)]
        for dur, va, vb in pieces:
            m = int(round(dur / dt))
            w = _ramp_shape(np.arange(m) * dt, dur)
            # d tau = dt * v / cruise(tau): a fixed point, converged in a few sweeps because the
            # cruise changes little over the few metres an episode's piece covers.
            tk, vc = np.full(m, tau), np.full(m, cruise(tau))
            for _ in range(3):
                v = (1.0 - w) * (vc if va is None else va) + w * (vc if vb is None else vb)
                step = dt * v / vc
                tk = tau + np.concatenate([[0.0], np.cumsum(step[:-1])])
                vc = np.interp(tk, t, speed_c)
            v = (1.0 - w) * (vc if va is None else va) + w * (vc if vb is None else vb)
            tau_out.append(tk)
            v_out.append(v)
            tau = float(tk[-1] + dt * v[-1] / vc[-1]) if m else tau
        tau_out, v_out = np.concatenate(tau_out), np.concatenate(v_out)
        if skip:
            tau -= tau_out[skip]
            tau_out, v_out = tau_out[skip:] - tau_out[skip], v_out[skip:]
        taus.append(tau_out)
        taus.append(tau + np.arange(max(n - i0 - len(tau_out), 0)) * dt)
        tau_all = np.concatenate(taus)[:n]
        speed = np.interp(tau_all, t, speed_c)
        speed[i0 : i0 + len(v_out)] = v_out[: max(n - i0, 0)]
        return speed, tau_all

    sub = int(round(FRAME_DT / dt))

    def below(speed: np.ndarray) -> np.ndarray:
        """Time (s) of the slot's frame steps shorter than SLOW_STEPS, as the tests count."""
        v = speed[: n_slot + 1]
        d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])[::sub]
        return np.array([(np.diff(d) < x).sum() for x in SLOW_STEPS]) * FRAME_DT

    def drive(tau: float, n: int, step) -> tuple[np.ndarray, np.ndarray]:
        i0, skip, args = step
        return run(tau, n, i0, _programme(*args), skip)

    speeds, taus, tau, chosen = [], [], 0.0, []
    for e in range(n_ep):
        n = n_slot if e < n_ep - 1 else int(round((t[-1] - tau) / dt)) + 1
        choice, step = run(tau, n, 0, []), None
        if plan is not None:
            step = plan[e]
            if step is not None:
                choice = drive(tau, n, step)
        elif want[-1] > 0:
            cruise_below = below(choice[0])
            acc_cruise = max(ACC_LIMIT * dt, np.abs(np.diff(choice[0][: n_slot + 1])).max())
            budget = np.maximum.accumulate(np.maximum(want - cruise_below, 0.0))
            best = _share_loss(cruise_below, want)
            # Start times: the draws, and in the first slot an episode under way at the start
            # (the sequence begins in its slowest phase: half of it lies before the frames).
            # Or in the last slot one that has not ended when the frames end.
            starts = [(int(u * n_slot), "") for u in draws]
            starts += [(0, "start")] * (e == 0) + [(0, "end")] * (e == n_ep - 1)
            for i0, under_way in starts:
                j0 = int(tau / dt) + i0
                v_ref = cruise(tau + i0 * dt)

                def v_ahead(d: float, span: float, j0=j0, v_ref=v_ref) -> float:
                    j = j0 + int(max(d, 0.0) / v_ref / dt)
                    return float(speed_c[j : j + int(span / dt) + 2].max(initial=v_ref))

                if under_way:  # the half in the frames is not the half designed: try 3
                    designs = _design_episode(v_ref, v_ahead, 2.0 * budget, 2.0 * slot, 3)
                else:
                    designs = _design_episode(v_ref, v_ahead, budget, (n_slot - i0) * dt)
                # The live cruise differs from the design's constant one: try the dwells longer
                # and shorter too, keep what the frames say is closest.
                tries = [
                    (d[2], f)
                    for d in designs
                    for f in ((1.0, 0.5, 0.7, 1.4, 2.0) if any(d[2][3]) else (1.0,))
                ]
                for (v0, v1, levels, dwells), f in tries:
                    args = (v0, v1, levels, [f * d for d in dwells])
                    pieces, skip = _programme(*args), 0
                    if under_way:  # the frames start or end in the middle of the slowest phase
                        before = pieces[:-1]
                        mid = sum(int(round(pc[0] / dt)) for pc in before)
                        if before[-1][1] == before[-1][2]:
                            mid -= int(round(before[-1][0] / 2.0 / dt))
                        skip, i0 = (mid, 0) if under_way == "start" else (0, n_slot - mid)
                        if i0 < 0:
                            continue
                    cand = run(tau, n, i0, pieces, skip)
                    if np.abs(np.diff(cand[0][: n_slot + 1])).max() > acc_cruise:
                        continue  # stacked on a corner's braking: too hard a manoeuvre
                    val = _share_loss(below(cand[0]), want)
                    if val < best:
                        best, choice, step = val, cand, (i0, skip, args)
        chosen.append(step)
        speeds.append(choice[0])
        taus.append(choice[1])
        tau = float(choice[1][-1]) + dt * float(choice[0][-1]) / cruise(float(choice[1][-1]))
    speed, tau_all = np.concatenate(speeds), np.concatenate(taus)
    keep = tau_all <= t[-1]
    return speed[keep], tau_all[keep], chosen


def slow_step_counts(T_w_cam: np.ndarray) -> np.ndarray:
    """How many planar frame steps of poses ``(N, 4, 4)`` are shorter than each ``SLOW_STEPS``
    length: ``(3,)`` ints, the counts behind REFERENCE.md's "Stops and slow traffic" shares."""
    step = np.linalg.norm(np.diff(T_w_cam[:, [0, 2], 3], axis=0), axis=1)
    return np.array([(step < x).sum() for x in SLOW_STEPS])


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
    braking = []  # per turn: (0..1 weight of its corner speed over t, corner speed m/s)
    for t0, ramp, plateau, om, v_corner in _turn_schedule(prof, duration, rng):
        # Corners are taken at 20 km/h or more (a motorway bend at motorway speed); slower
        # traffic comes from the stops and queues of _slow_traffic.
        v_corner = max(v_corner, 0.75 * prof.mean_speed if prof.kind == "highway" else 5.5)
        up = _raised_cosine((t - t0) / ramp)
        down = 1.0 - _raised_cosine((t - t0 - ramp - plateau) / ramp)
        omega += om * up * down
        # Brake over 2.5 s before the corner, accelerate out over 2 s after it, longer where
        # the speed change needs it to keep the peak acceleration at 0.8 A_MAX (the margin is
        # for the base speed's own changes).
        dv = max(0.97 * prof.max_speed - v_corner, 0.0)
        t_in, t_out = max(2.5, np.pi * dv / (1.6 * A_MAX)), max(2.0, np.pi * dv / (1.6 * A_MAX))
        w = _raised_cosine((t - t0 + t_in) / t_in) * (
            1.0 - _raised_cosine((t - t0 - 2 * ramp - plateau) / t_out)
        )
        braking.append((w, v_corner))
    # Cruise speed: a smooth base around the mean, blended towards the corner speed in turns.
    # Stops and slow traffic pause the cruise clock (_slow_traffic); the cruise is rescaled so
    # the frames' mean speed, stops included, matches the KITTI table.
    base = 1.0 + 0.3 * _smooth_noise(t, rng, (18.0, 41.0))
    draws = np.random.default_rng((seed, int(seq_id), 4)).random(_STARTS)
    window = (n_frames - 1) * FRAME_DT
    scale, plan = prof.mean_speed, None
    for it in range(5):  # search the episodes on the first and last pass only
        vb = np.minimum(scale * base, 0.97 * prof.max_speed)
        speed_c = vb
        for w, v_corner in braking:  # the slowest demand wins, continuously
            speed_c = np.minimum(speed_c, vb - w * np.maximum(vb - v_corner, 0.0))
        speed_c = np.clip(speed_c, 1.0, prof.max_speed)
        speed, tau, plan = _slow_traffic(
            prof, t, speed_c, window, draws, None if it in (0, 4) else plan
        )
        scale *= prof.mean_speed / max(speed[: n_frames * SUBSTEPS].mean(), 1e-3)
    # Yaw per metre as on the cruise clock: a car that stands does not turn.
    omega = np.interp(tau, t, omega) * speed / np.interp(tau, t, speed_c)
    t = np.arange(tau.size) * dt  # real time from here on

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
    tau_f = tau[idx]
    body_pitch, body_roll = _body_motion(tau_f, seed, seq_id)  # still while the car stands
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

    end = min(idx[-1] + int(round(TRACK_MARGIN_S / dt)), t.size - 1) + 1
    track = MotionTrack(
        dt=dt, t=t[:end].copy(), heading=heading[:end].copy(), x=xz[:end, 0].copy(),
        z=xz[:end, 1].copy(), s=s_t[:end].copy(), speed=speed[:end].copy(),
        tau=tau[:end].copy(), elev_amp=k * amp, elev_lam=lam.copy(), elev_phase=phase.copy(),
        body=_body_terms(seed, seq_id),
    )  # fmt: skip
    return Trajectory(
        seq_id=seq_id,
        times=np.arange(n_frames) * FRAME_DT,
        T_w_cam0=T_w_cam0,
        s=s_frames,
        speed=speed[idx],
        yaw_rate=omega[idx],
        pitch=theta,
        tau=tau_f,
        road_s=road_s,
        road_xz=road_xz,
        road_heading=road_heading,
        road_h=road_h,
        road_slope=road_slope,
        road_ds=road_ds,
        G_w_raw=G_w_raw,
        motion=track,
    )


def _body_motion(t: np.ndarray, seed: int, seq_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Pitch and roll (rad) of the car body on its suspension at times ``t (N,)``.

    A few tenths of a degree at 0.5-2 Hz, as road unevenness rocks a real car. Besides
    realism this matters for LiDAR odometry: with a rigidly level sensor every beam draws the
    same circle on the ground in every frame, and ICP takes "no motion" for a perfect fit.
    Random stream ``(seed, seq, 3)``, so the path itself does not change with it.
    """
    out = [
        amp * (BODY_WEIGHTS * np.sin(2 * np.pi * freq * t[:, None] + phase)).sum(-1)
        for amp, freq, phase in _body_terms(seed, seq_id)
    ]
    return out[0], out[1]


def _body_terms(seed: int, seq_id: str) -> tuple:
    """``((amp rad, freq (3,) Hz, phase (3,) rad) of pitch, (...) of roll)`` of
    ``_body_motion``, drawn from the stream ``(seed, seq, 3)``."""
    rng = np.random.default_rng((seed, int(seq_id), 3))
    terms = []
    for amp_deg in (rng.uniform(0.25, 0.4), rng.uniform(0.15, 0.25)):
        freq = rng.uniform(0.5, 2.0, 3)
        phase = rng.uniform(0, 2 * np.pi, 3)
        terms.append((np.deg2rad(amp_deg), freq, phase))
    return tuple(terms)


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
