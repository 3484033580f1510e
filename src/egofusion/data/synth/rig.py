"""The sensor rig of the synthetic world: KITTI-like cameras and an HDL-64E-like LiDAR.

Calibration follows KITTI's calib.txt (P0..P3 rectified projections from cam0, Tr velodyne ->
cam0); a preset's image scale multiplies the first two rows of every P. Camera 2 shares cam0's
orientation and sits at ``-t2`` in cam0 with ``t2 = K2^-1 P2[:, 3]``, so rendering image_2 from
there makes ``P2 @ Tr`` project LiDAR points exactly where the camera saw them.
"""

from __future__ import annotations

import numpy as np

from egofusion.data.kitti import Calibration

__all__ = [
    "T_CAM0_VELO",
    "calibration_for",
    "image_size_for",
    "camera_rays",
    "lidar_directions",
    "lidar_beam_directions",
    "LIDAR_ELEVATION_DEG",
]

#: KITTI sequence 00 Tr (velodyne -> cam0, REFERENCE.md); velodyne frame x fwd, y left, z up.
T_CAM0_VELO = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)

#: HDL-64E-like: 64 beams evenly from +2.0 to -24.9 deg (KITTI setup paper).
LIDAR_ELEVATION_DEG = np.linspace(2.0, -24.9, 64)


def _P(f: float, cx: float, cy: float, t: tuple[float, float, float]) -> np.ndarray:
    return np.array([[f, 0.0, cx, t[0]], [0.0, f, cy, t[1]], [0.0, 0.0, 1.0, t[2]]])


# KITTI odometry calibrations: sequences 00-02 (1241x376) and 04-10 (1226x370); 03 uses the
# latter here, as the brief of this world fixes two camera models only.
_KITTI_CAMS = {
    "A": (
        (1241, 376),
        {
            "P0": _P(718.856, 607.1928, 185.2157, (0.0, 0.0, 0.0)),
            "P1": _P(718.856, 607.1928, 185.2157, (-386.1448, 0.0, 0.0)),
            "P2": _P(718.856, 607.1928, 185.2157, (45.38225, -0.1130887, 0.003779761)),
            "P3": _P(718.856, 607.1928, 185.2157, (-337.2877, 2.369057, 0.004915215)),
        },
    ),
    "B": (
        (1226, 370),
        {
            "P0": _P(707.0912, 601.8873, 183.1104, (0.0, 0.0, 0.0)),
            "P1": _P(707.0912, 601.8873, 183.1104, (-379.8145, 0.0, 0.0)),
            "P2": _P(707.0912, 601.8873, 183.1104, (46.88783, 0.1178601, 0.006203223)),
            "P3": _P(707.0912, 601.8873, 183.1104, (-333.4597, 1.930130, 0.003318498)),
        },
    ),
}


def _group(seq_id: str) -> str:
    return "A" if int(seq_id) <= 2 else "B"


def image_size_for(seq_id: str, scale: float) -> tuple[int, int]:
    """``(W, H)`` of image_2 for a sequence at an image scale: ``round(1241 * scale)`` etc."""
    (W, H), _ = _KITTI_CAMS[_group(seq_id)]
    return int(round(W * scale)), int(round(H * scale))


def calibration_for(seq_id: str, scale: float) -> Calibration:
    """Calibration of a sequence at an image scale (``S: scale`` in calib.txt)."""
    _, P = _KITTI_CAMS[_group(seq_id)]
    S = np.diag([scale, scale, 1.0])
    return Calibration(
        P={k: S @ v for k, v in P.items()}, T_cam0_velo=T_CAM0_VELO.copy(), scale=scale
    )


def camera_rays(
    calib: Calibration, image_size: tuple[int, int], supersample: int
) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions in cam0 axes for every sub-pixel sample, and cam2's centre in cam0.

    Returns ``dirs (H * W * ss^2, 3)`` ordered (row, col, sub-sample) and ``c2 (3,)``. Pixel
    ``(i, j)`` is centred at ``(u=j, v=i)`` (as depth.py projects); sub-samples sit on a
    regular ss x ss grid inside the pixel.
    """
    W, H = image_size
    ss = int(supersample)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    u = np.arange(W)[None, :, None, None] + off[None, None, None, :]
    v = np.arange(H)[:, None, None, None] + off[None, None, :, None]
    u, v = np.broadcast_arrays(u, v)
    uv1 = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=-1)
    return pixel_rays(calib, uv1[:, :2]), camera2_centre(calib)


def pixel_rays(calib: Calibration, uv: np.ndarray) -> np.ndarray:
    """Unit directions ``(K, 3)`` in cam0 axes of the camera-2 rays through image points ``uv (K, 2)``."""
    K2 = calib.P2[:, :3]
    uv1 = np.concatenate([np.asarray(uv, dtype=np.float64), np.ones((len(uv), 1))], axis=-1)
    d = np.linalg.solve(K2, uv1.T).T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def camera2_centre(calib: Calibration) -> np.ndarray:
    """Centre of camera 2 in cam0 coordinates, ``-K2^-1 P2[:, 3]`` (about 6 cm to the left)."""
    return -np.linalg.solve(calib.P2[:, :3], calib.P2[:, 3])


def lidar_directions(n_azimuth: int) -> np.ndarray:
    """Unit beam directions ``(64 * n_azimuth, 3)`` in the velodyne frame (x fwd, y left, z up)."""
    return lidar_beam_directions(n_azimuth)


def lidar_beam_directions(
    n_azimuth: int, d_elevation: np.ndarray | None = None, d_azimuth: np.ndarray | None = None
) -> np.ndarray:
    """Beam directions ``(64 * n_azimuth, 3)`` (beam-major) with per-beam offsets (rad, ``(64,)``)
    added to the nominal elevations and azimuths: the true directions of a miscalibrated unit."""
    n_b = len(LIDAR_ELEVATION_DEG)
    d_el = np.zeros(n_b) if d_elevation is None else np.asarray(d_elevation, np.float64)
    d_az = np.zeros(n_b) if d_azimuth is None else np.asarray(d_azimuth, np.float64)
    el = (np.deg2rad(LIDAR_ELEVATION_DEG) + d_el)[:, None]
    az = (2.0 * np.pi * np.arange(n_azimuth) / n_azimuth)[None, :] + d_az[:, None]
    d = np.stack(
        np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1
    )
    return d.reshape(-1, 3)
