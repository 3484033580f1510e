"""How far the synthetic IMU drifts when dead-reckoned from its files: docs/DATA.md's figures.

A check beside imu.py: the IMU is read back from ``oxts/`` (``read_imu``), integrated
(``imu.strapdown``) from the ground-truth first pose (poses/NN.txt through calib.txt's Tr and
calib_imu_to_velo.txt) and the first record's own velocity and attitude fields, and compared
with every frame's pose. :func:`drift_figures` gives the worst errors up to 10 s, 60 s and the
whole span, for the perfect IMU and for KITTI-level noise (``ImuNoise()``) under given seeds;
:func:`gyro_heading_drift` and :func:`accel_position_drift` set the drift of each noise term
against what its figure predicts. ``tests/test_synth_imu.py`` asserts on these functions and
``benchmarks/imu_drift.py`` writes them to ``docs/results/imu_drift/drift.json``, from which
docs/DATA.md's dead-reckoning block is generated.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from egofusion.data.kitti import (
    read_calib,
    read_poses,
    read_times,
    write_calib,
    write_poses,
    write_times,
)
from egofusion.data.kitti_imu import OXTS_FIELDS, read_imu
from egofusion.data.synth.imu import (
    GRAVITY,
    ImuTruth,
    _rot,
    imu_measurements,
    strapdown,
    write_sequence_imu,
)
from egofusion.data.synth.rig import calibration_for
from egofusion.data.synth.sensors import ImuNoise
from egofusion.data.synth.trajectory import generate_trajectory

__all__ = [
    "WINDOWS",
    "TERMS",
    "vee_skew",
    "dead_reckon_from_files",
    "drift_figures",
    "heading_errors",
    "gyro_heading_drift",
    "accel_position_drift",
]

_F = {name: i for i, name in enumerate(OXTS_FIELDS)}
#: The spans the worst errors are taken over: name -> seconds (None: the whole sequence).
WINDOWS: dict[str, float | None] = {"10s": 10.0, "60s": 60.0, "all": None}
#: The gyro's noise terms, one at a time, then all together (:func:`gyro_heading_drift`).
TERMS = ("bias", "white", "walk", "scale", "all")
_FRAME_DT = 0.1  # s: every synthetic sequence is at KITTI's 10 Hz
_ZERO = ImuNoise(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def vee_skew(E: np.ndarray) -> np.ndarray:
    """Small rotation vectors ``(K, 3)`` of ``E (K, 3, 3)`` from their skew part (robust to
    the 1e-7 non-orthonormality of KITTI's Tr, which a trace-based angle magnifies to 1e-4)."""
    return 0.5 * np.stack(
        [E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], -1
    )


def dead_reckon_from_files(
    root: Path, seq_dir: Path, accel: np.ndarray | None = None, gyro: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the IMU of ``seq_dir`` (or ``accel``/``gyro (K, 3)`` in its place) from the
    poses' first pose; returns ``T_w_imu`` at the frames and the ground truth, ``(N, 4, 4)``
    each, in the poses' world."""
    rec = read_imu(seq_dir)
    calib = read_calib(seq_dir / "calib.txt")
    T_gt = read_poses(root / "poses" / f"{seq_dir.name}.txt") @ calib.T_cam0_velo @ rec.T_velo_imu
    f0 = rec.fields[0]
    # The first record's attitude (devkit: R = Rz(yaw) Ry(pitch) Rx(roll), IMU -> east-north-up)
    # against the first pose gives the east-north-up axes, hence gravity, in the poses' world.
    R_enu_imu = _rot(2, f0[_F["yaw"]]) @ _rot(1, f0[_F["pitch"]]) @ _rot(0, f0[_F["roll"]])
    R_w_enu = T_gt[0, :3, :3] @ R_enu_imu.T
    v0 = R_w_enu @ [f0[_F["ve"]], f0[_F["vn"]], f0[_F["vu"]]]
    T, _ = strapdown(
        rec.times,
        rec.accel if accel is None else accel,
        rec.gyro if gyro is None else gyro,
        T_gt[0],
        v0,
        R_w_enu @ [0.0, 0.0, -GRAVITY],
    )
    frames = np.searchsorted(rec.times, read_times(seq_dir / "times.txt") - 1e-9)
    return T[frames], T_gt


def drift_figures(
    seq: str, n_frames: int, root: Path, seeds: Iterable[int] = (0, 1, 2)
) -> list[dict]:
    """The worst errors of the dead-reckoned IMU of sequence ``seq`` (``n_frames`` frames,
    written under ``root``) up to each of :data:`WINDOWS`: the perfect IMU first, then
    ``ImuNoise()`` under each of ``seeds``.

    One row each: ``imu`` ("perfect", "seed 0", ...), ``seed`` (None for the perfect IMU),
    ``span_s`` and ``length_m`` of the sequence, and per window ``position_m``,
    ``attitude_deg``, ``heading_deg`` (about the first frame's up) and ``until_s``, the time of
    the window's last frame (the whole span where the sequence is shorter than the window).
    """
    tr = generate_trajectory(seq, n_frames, 0)
    seq_dir = Path(root) / "sequences" / seq
    seq_dir.mkdir(parents=True, exist_ok=True)
    calib = calibration_for(seq, 0.125)
    write_calib(seq_dir / "calib.txt", calib, write_scale=True)
    write_times(seq_dir / "times.txt", tr.times)
    write_poses(Path(root) / "poses" / f"{seq}.txt", tr.T_w_cam0)
    rows = []
    runs = [("perfect", None, None)] + [(f"seed {s}", ImuNoise(), int(s)) for s in seeds]
    for label, noise, seed in runs:
        write_sequence_imu(seq_dir, tr, calib.T_cam0_velo, noise, 0 if seed is None else seed)
        T, T_gt = dead_reckon_from_files(Path(root), seq_dir)
        pos = np.linalg.norm(T[:, :3, 3] - T_gt[:, :3, 3], axis=1)
        phi_b = vee_skew(np.swapaxes(T_gt[:, :3, :3], 1, 2) @ T[:, :3, :3])
        rot = np.rad2deg(np.linalg.norm(phi_b, axis=1))
        up = read_imu(seq_dir).fields[0]  # the level frame's up in the first IMU frame
        R_up = _rot(1, up[_F["pitch"]]) @ _rot(0, up[_F["roll"]])
        up_w = T_gt[0, :3, :3] @ R_up.T @ [0.0, 0.0, 1.0]
        head = np.rad2deg(np.einsum("kij,kj->ki", T_gt[:, :3, :3], phi_b) @ up_w)
        row: dict = {
            "imu": label,
            "seed": seed,
            "span_s": round((n_frames - 1) * _FRAME_DT, 6),
            "length_m": float(tr.s[-1]),
        }
        for name, t in WINDOWS.items():
            last = n_frames - 1 if t is None else min(int(round(t / _FRAME_DT)), n_frames - 1)
            row[name] = {
                "position_m": float(pos[: last + 1].max()),
                "attitude_deg": float(rot[: last + 1].max()),
                "heading_deg": float(np.abs(head[: last + 1]).max()),
                "until_s": round(last * _FRAME_DT, 6),
            }
        rows.append(row)
    return rows


def heading_errors(
    truth: ImuTruth, noise: ImuNoise, seeds: Iterable[int], span_s: float, seq: str
) -> np.ndarray:
    """Heading error (rad, about the world's up) after ``span_s`` of gyro-only dead reckoning
    (perfect accelerometer) of ``truth`` (sequence ``seq``), one per seed."""
    k = int(round(span_s * 100)) + 1
    times, up = truth.times[:k], -truth.g_w / GRAVITY
    out = []
    for seed in seeds:
        _, gyro = imu_measurements(truth, noise, seed, seq)
        T, _ = strapdown(
            times, truth.accel[:k], gyro[:k], truth.T_w_imu[0], truth.v_w[0], truth.g_w
        )
        R_true = truth.T_w_imu[k - 1, :3, :3]
        phi = R_true @ vee_skew((R_true.T @ T[-1, :3, :3])[None])[0]
        out.append(float(phi @ up))
    return np.array(out)


def gyro_heading_drift(
    truth: ImuTruth, term: str, seq: str, span_s: float = 30.0, seeds: Sequence[int] = range(12)
) -> tuple[float, float]:
    """``(measured, predicted)`` heading drift (rad) of the gyro's noise ``term`` after
    ``span_s``: the RMS over ``seeds`` of :func:`heading_errors` with only that term of
    ``ImuNoise()`` on ("all": every term), and what its figure predicts: a constant bias b gives
    b t, white noise of density q a walk q sqrt(t), a bias walk of density q_b q_b sqrt(t^3 / 3),
    a scale factor s the share s of the heading turned; all together the root sum of squares."""
    if term not in TERMS:
        raise ValueError(f"term must be one of {', '.join(TERMS)}, got {term!r}")
    full, t = ImuNoise(), span_s
    k = int(round(t * 100)) + 1
    up_imu0 = truth.T_w_imu[0, :3, :3].T @ -truth.g_w / GRAVITY
    turned = float(np.trapezoid((truth.gyro @ up_imu0)[:k], truth.times[:k]))
    parts = {
        "bias": (replace(_ZERO, gyro_bias=full.gyro_bias), full.gyro_bias * t),
        "white": (replace(_ZERO, gyro_white=full.gyro_white), full.gyro_white * np.sqrt(t)),
        "walk": (
            replace(_ZERO, gyro_bias_walk=full.gyro_bias_walk),
            full.gyro_bias_walk * np.sqrt(t**3 / 3.0),
        ),
        "scale": (replace(_ZERO, gyro_scale=full.gyro_scale), full.gyro_scale * abs(turned)),
    }
    if term == "all":
        noise, predicted = full, float(np.sqrt(sum(p**2 for _, p in parts.values())))
    else:
        noise, predicted = parts[term]
    rms = float(np.sqrt(np.mean(heading_errors(truth, noise, seeds, t, seq) ** 2)))
    return rms, float(predicted)


def accel_position_drift(
    truth: ImuTruth, seq: str, span_s: float = 30.0, seeds: Sequence[int] = range(12)
) -> tuple[float, float]:
    """``(measured, predicted)`` position drift (m) after ``span_s`` from the accelerometer's
    white noise alone (perfect gyro): the RMS over ``seeds`` of the position error, and
    q sqrt(t^3) for density q (3 axes, q^2 t^3 / 3 each)."""
    noise = replace(_ZERO, accel_white=ImuNoise().accel_white)
    k = int(round(span_s * 100)) + 1
    err = []
    for seed in seeds:
        accel, _ = imu_measurements(truth, noise, seed, seq)
        T, _ = strapdown(
            truth.times[:k], accel[:k], truth.gyro[:k], truth.T_w_imu[0], truth.v_w[0], truth.g_w
        )
        err.append(np.linalg.norm(T[-1, :3, 3] - truth.T_w_imu[k - 1, :3, 3]))
    rms = float(np.sqrt(np.mean(np.square(err))))
    return rms, float(noise.accel_white * np.sqrt(span_s**3))
