"""Ray casting of the synthetic world with Embree (trimesh + embreex): camera 2 and the LiDAR.

Third stage. The same scene is cast for both sensors: the static mesh (one Embree scene per
sequence) and the moving-car mesh of the frame (rebuilt per frame) are each cast and the nearer
hit wins. Camera pixels are shaded (solid textures, Lambert sun + ambient, hard shadows from a
second cast towards the sun) and averaged over ss x ss sub-samples; LiDAR returns keep their
range-limited points in the velodyne frame with a reflectance from the hit material.
With a sensor model (sensors.py) the LiDAR beams fire along their miscalibrated directions from
the pose of their firing time within the sweep, and the camera's radiance goes through
vignetting, auto exposure, motion blur, shot/read noise and clipping before the 8-bit write.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from egofusion.data.kitti import Calibration
from egofusion.data.synth import sensors as sn
from egofusion.data.synth.rig import (
    LIDAR_ELEVATION_DEG,
    camera_rays,
    lidar_beam_directions,
    lidar_directions,
    pixel_rays,
)
from egofusion.data.synth.scene import MovingCars, StaticScene
from egofusion.data.synth.textures import (
    DEFAULT_TEXTURE,
    WINDOW_REFLECTANCE,
    FaceAttributes,
    Material,
    TextureStyle,
    road_coordinate_map,
    shade_points,
)

__all__ = ["Hits", "FrameRender", "SequenceRenderer"]


@dataclass
class Hits:
    """First hits of n rays: ``dist (n,)`` (inf = miss), ``point (n, 3)`` world, ``tri (n,)``,
    ``dynamic (n,)`` True where a moving car was hit (then ``tri`` indexes the car mesh)."""

    dist: np.ndarray
    point: np.ndarray
    tri: np.ndarray
    dynamic: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.dist)


@dataclass
class FrameRender:
    """One rendered frame: ``image (H, W, 3)`` uint8 RGB, ``pixel_dynamic (H, W)`` bool,
    ``scan (M, 4)`` float32 velodyne x, y, z, reflectance, ``scan_dynamic (M,)`` bool."""

    image: np.ndarray
    pixel_dynamic: np.ndarray
    scan: np.ndarray
    scan_dynamic: np.ndarray


class _Target:
    """A mesh with its Embree scene and attributes (static scene or a frame's cars).

    The Embree scene is built directly with embreex (trimesh's wrapper copies, re-normalises
    and re-indexes every batch of rays, which cost about a fifth of a frame); vertices are
    shifted to the mesh's corner before the float32 conversion, as trimesh does.
    """

    def __init__(self, mesh: trimesh.Trimesh, attrs: FaceAttributes) -> None:
        self.mesh = mesh
        self.attrs = attrs
        self.triangles = mesh.triangles
        self.normals = mesh.face_normals
        self.plane_d = np.einsum("ij,ij->i", self.triangles[:, 0], self.normals)
        self.sd_map = road_coordinate_map(self.triangles, attrs.sd)
        self._shift = mesh.vertices.min(axis=0)
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self._scene,
            vertices=(mesh.vertices - self._shift).astype(np.float32),
            indices=np.asarray(mesh.faces, dtype=np.int32),
        )

    def _run(self, origins: np.ndarray, dirs: np.ndarray, query: str = "INTERSECT") -> np.ndarray:
        o = (origins - self._shift).astype(np.float32)
        return self._scene.run(o, dirs.astype(np.float32), query=query)

    def occluded(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the ray from each origin along its direction hits something."""
        return self._run(origins, dirs, "OCCLUDED") != -1

    def cast(
        self, origins: np.ndarray, dirs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distances ``(n,)`` (inf = miss), points ``(n, 3)`` and faces ``(n,)`` of first hits.

        ``dirs`` must be unit vectors. Embree (float32) finds the face; the hit itself is the
        float64 intersection of the ray with that face's plane, as trimesh's
        ``return_locations`` does.
        """
        n = len(dirs)
        dist = np.full(n, np.inf)
        tri = np.full(n, -1, np.int64)
        prim = self._run(origins, dirs)
        idx_ray = np.flatnonzero(prim >= 0)
        idx_tri = prim[idx_ray].astype(np.int64)
        nrm = self.normals[idx_tri]
        o = origins[idx_ray]
        d = dirs[idx_ray]
        den = np.einsum("ij,ij->i", d, nrm)
        ok = np.abs(den) > 1e-12
        t = (self.plane_d[idx_tri] - np.einsum("ij,ij->i", o, nrm)) / np.where(ok, den, 1.0)
        ok &= t > 0
        dist[idx_ray[ok]] = t[ok]
        tri[idx_ray[ok]] = idx_tri[ok]
        point = origins + dirs * np.where(np.isfinite(dist), dist, 0.0)[:, None]
        return dist, point, tri


def _per_column(R: np.ndarray, v_by_column: np.ndarray) -> np.ndarray:
    """``R (n_az, 3, 3)`` applied to vectors ``(n_az, 3, n_beams)`` of each azimuth column;
    returns them beam-major ``(n_beams * n_az, 3)``, the order of the LiDAR's rays."""
    out = np.matmul(R, v_by_column)  # (n_az, 3, n_beams)
    return np.ascontiguousarray(out.transpose(2, 0, 1)).reshape(-1, 3)


class SequenceRenderer:
    """Renders frames of one sequence; poses are the trajectory's ``T_w_cam0 (N, 4, 4)``.

    ``calib`` fixes camera 2 (P2) and the LiDAR extrinsic (Tr); ``image_size`` is (W, H).
    ``sensor_noise`` (None = perfect sensors) with ``seed`` and ``seq_id`` seeds the sensor
    models' random streams (sensors.py). ``texture`` is the solid textures' fine detail;
    ``haze`` (1/m, 0 = clear air) the extinction of the camera's view: a surface at distance d
    keeps ``exp(-haze d)`` of its radiance and takes the rest from the horizon sky (airlight,
    Koschmieder's law); the LiDAR is not affected. The randomized world (randomize.py) sets them.
    """

    def __init__(
        self,
        *,
        scene: StaticScene,
        cars: MovingCars,
        T_w_cam0: np.ndarray,
        times: np.ndarray,
        s_ego: np.ndarray,
        calib: Calibration,
        image_size: tuple[int, int],
        supersample: int = 2,
        lidar_azimuth: int = 720,
        lidar_range: float = 120.0,
        shadows: bool = True,
        texture_octaves: int = 4,
        lidar_min_return: float = 0.0,
        sensor_noise: sn.SensorNoise | None = None,
        seed: int = 0,
        seq_id: str = "00",
        texture: TextureStyle = DEFAULT_TEXTURE,
        haze: float = 0.0,
    ) -> None:
        self.scene = scene
        self.static = _Target(scene.mesh, scene.attrs)
        self.cars = cars
        self.T_w_cam0 = T_w_cam0
        self.times = times
        self.s_ego = s_ego
        self.calib = calib
        self.image_size = image_size
        self.ss = int(supersample)
        self.cam_dirs, self.c2 = camera_rays(calib, image_size, self.ss)  # cam0 axes, (n, 3)
        self.lidar_dirs = lidar_directions(lidar_azimuth)  # velodyne frame, (64 * n_az, 3)
        self.lidar_range = float(lidar_range)
        self.lidar_min_return = float(lidar_min_return)
        self.shadows = shadows
        self.octaves = texture_octaves
        self.texture = texture
        self.haze = float(haze)
        self._car_cache: tuple[int, _Target | None] | None = None
        self.noise = sn.get_sensor_noise("none") if sensor_noise is None else sensor_noise
        self.seed, self.seq_id = int(seed), f"{int(seq_id):02d}"
        self.n_azimuth = int(lidar_azimuth)
        if self.noise.lidar is not None:
            d_el, d_az = sn.beam_calibration(self.noise.lidar, self.seed, len(LIDAR_ELEVATION_DEG))
            self.lidar_true_dirs = lidar_beam_directions(self.n_azimuth, d_el, d_az)
            n_b = len(LIDAR_ELEVATION_DEG)
            self._true_dirs_by_column = np.ascontiguousarray(
                self.lidar_true_dirs.reshape(n_b, self.n_azimuth, 3).transpose(1, 2, 0)
            )  # (n_az, 3, n_beams)
            self.sweep_tau = sn.sweep_offsets(self.n_azimuth)  # (n_az,) s from the stamp
        if self.noise.camera is not None:
            W, H = image_size
            K2 = calib.P2
            self.vignette = sn.vignetting_map(self.noise.camera, image_size, (K2[0, 2], K2[1, 2]))
            self.ae_bias = sn.sequence_exposure_bias(
                self.noise.camera, self.seed, self.seq_id, times
            )
            ss2 = self.ss * self.ss
            d = self.cam_dirs.reshape(H, W, ss2, 3).mean(axis=2)
            self.pixel_dirs = d / np.linalg.norm(d, axis=-1, keepdims=True)  # (H, W, 3) cam0

    # ----------------------------------------------------------------------------- casting
    def _cars_at(self, i: int) -> _Target | None:
        if self._car_cache is None or self._car_cache[0] != i:
            m = self.cars.mesh_at(float(self.times[i]), float(self.s_ego[i]))
            self._car_cache = (i, None if m is None else _Target(*m))
        return self._car_cache[1]

    def cast(self, i: int, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        """First hits of world rays at frame ``i``: static mesh and the frame's cars, nearer wins."""
        origins = np.broadcast_to(origins, dirs.shape)
        dist, point, tri = self.static.cast(origins, dirs)
        dynamic = np.zeros(len(dirs), bool)
        cars = self._cars_at(i)
        if cars is not None:
            d2, p2, t2 = cars.cast(origins, dirs)
            take = d2 < dist
            dist[take], point[take], tri[take], dynamic[take] = d2[take], p2[take], t2[take], True
        return Hits(dist=dist, point=point, tri=tri, dynamic=dynamic)

    def _material(self, i: int, hits: Hits, sel: np.ndarray, need_rgb: bool):
        """Albedo/reflectance at the hits ``sel`` (indices), static and car hits separately."""
        albedo = np.zeros((len(sel), 3)) if need_rgb else None
        refl = np.zeros(len(sel))
        up = self.scene.lighting.up
        dyn = hits.dynamic[sel]
        for target, mask in ((self.static, ~dyn), (self._cars_at(i), dyn)):
            if target is None or not mask.any():
                continue
            k = sel[mask]
            a, r = shade_points(
                hits.point[k],
                hits.tri[k],
                target.attrs,
                target.triangles,
                up,
                self.octaves,
                need_rgb,
                sd_map=target.sd_map,
                style=self.texture,
            )
            refl[mask] = r
            if need_rgb:
                albedo[mask] = a
        return albedo, refl

    def _normals(self, i: int, hits: Hits, sel: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        n = np.zeros((len(sel), 3))
        dyn = hits.dynamic[sel]
        n[~dyn] = self.static.mesh.face_normals[hits.tri[sel[~dyn]]]
        if dyn.any():
            n[dyn] = self._cars_at(i).mesh.face_normals[hits.tri[sel[dyn]]]
        # Meshes are not consistently wound: face the normal towards the viewer.
        flip = np.einsum("ij,ij->i", n, dirs[sel]) > 0
        n[flip] *= -1
        return n

    # ----------------------------------------------------------------------------- sensors
    def camera_origin_dirs(
        self, i: int, cam_dirs: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World origin ``(3,)`` (camera 2 centre) and world ray directions of frame ``i``."""
        T = self.T_w_cam0[i]
        d = self.cam_dirs if cam_dirs is None else cam_dirs
        return T[:3, :3] @ self.c2 + T[:3, 3], d @ T[:3, :3].T

    def render_camera(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``image (H, W, 3)`` uint8 RGB and ``pixel_dynamic (H, W)`` bool of frame ``i``."""
        W, H = self.image_size
        origin, dirs = self.camera_origin_dirs(i)
        hits = self.cast(i, origin, dirs)
        light = self.scene.lighting
        # Sky where nothing is hit: horizon haze to zenith blue.
        elev = np.clip(dirs @ light.up * 3.0, 0.0, 1.0)[:, None]
        rgb = light.sky_horizon * (1 - elev) + light.sky_zenith * elev
        sel = np.flatnonzero(hits.hit)
        if sel.size:
            albedo, _ = self._material(i, hits, sel, need_rgb=True)
            n = self._normals(i, hits, sel, dirs)
            lam = np.clip(n @ light.sun_dir, 0.0, None)
            if self.shadows:
                lit = lam > 0
                k = sel[lit]
                o = hits.point[k] + 0.02 * n[lit]
                sdir = np.broadcast_to(light.sun_dir, o.shape)
                blocked = self.static.occluded(o, sdir)
                cars = self._cars_at(i)
                if cars is not None:
                    blocked |= cars.occluded(o, sdir)
                lam[np.flatnonzero(lit)[blocked]] = 0.0
            rgb[sel] = albedo * (light.ambient + lam[:, None] * light.sun_color)
            if self.haze > 0:
                rgb[sel] = self._hazed(rgb[sel], hits.dist[sel])
        ss2 = self.ss * self.ss
        dyn = hits.dynamic.reshape(H, W, ss2).any(axis=2)
        if self.noise.camera is not None:
            rgb[~hits.hit] *= self.noise.camera.sky_radiance
            img = self._camera_response(i, rgb.reshape(H, W, ss2, 3).mean(axis=2), hits)
        else:
            img = np.clip(rgb.reshape(H, W, ss2, 3).mean(axis=2), 0.0, 1.0)
        img = img ** (1 / 1.15)  # mild gamma, like a camera response
        return (img * 255.0 + 0.5).astype(np.uint8), dyn

    def _hazed(self, radiance: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """Koschmieder's law: ``L t + A (1 - t)``, ``t = exp(-haze d)``, for surface radiance
        ``(n, 3)`` at distances ``d (n,)`` m; the airlight A is the horizon sky as this camera
        records it (times its sky radiance), so a far wall fades into the sky behind it."""
        light = self.scene.lighting
        sky = self.noise.camera.sky_radiance if self.noise.camera is not None else 1.0
        t = np.exp(-self.haze * dist)[:, None]
        return radiance * t + (light.sky_horizon * sky) * (1.0 - t)

    def _frame_twist(self, i: int, T_w_x: np.ndarray) -> np.ndarray:
        """Velocity twist ``(6,)`` (m/s, rad/s; rho, omega) in the frame of sensor poses
        ``T_w_x (N, 4, 4)`` at frame ``i``, from the step to the next frame (the last: previous)."""
        n = len(T_w_x)
        if n < 2:
            return np.zeros(6)
        j = i + 1 if i + 1 < n else i - 1
        xi = sn.se3_log(np.linalg.inv(T_w_x[i]) @ T_w_x[j])
        return xi / float(self.times[j] - self.times[i])

    def _camera_response(self, i: int, radiance: np.ndarray, hits: Hits) -> np.ndarray:
        """Linear image ``(H, W, 3)`` in 0..1 that camera 2 records of ``radiance`` at frame i."""
        cam = self.noise.camera
        if cam.vignetting > 0:
            radiance = radiance * self.vignette[..., None]
        exposure = sn.choose_exposure(cam, radiance, float(self.ae_bias[i]))
        if cam.motion_blur:
            radiance = self._motion_blur(i, radiance, hits, exposure.time_s)
        rng = sn.camera_rng(self.seed, self.seq_id, i)
        return sn.expose(cam, radiance, exposure, self.calib.scale, rng)

    def _motion_blur(self, i: int, img: np.ndarray, hits: Hits, t_exp: float) -> np.ndarray:
        """Average of the image over the exposure: each pixel is smeared along the image motion
        of its surface point (depth from the cast, ego velocity from the poses) during ``t_exp``;
        skipped where the smear stays under 0.2 px (the default scale at KITTI's <= 2 ms)."""
        import cv2

        W, H = self.image_size
        T_c2 = self.T_w_cam0.copy()
        T_c2[:, :3, 3] += T_c2[:, :3, :3] @ self.c2
        xi = self._frame_twist(i, T_c2)
        rho, om = xi[:3], xi[3:]
        ss2 = self.ss * self.ss
        z_ray = self.cam_dirs[:, 2]
        with np.errstate(invalid="ignore"):
            depth = (hits.dist * z_ray).reshape(H, W, ss2)
            depth = np.where(np.isfinite(depth), depth, np.nan)
            any_hit = np.isfinite(depth).any(axis=2)
            z = np.full((H, W), np.nan)
            z[any_hit] = np.nanmin(depth[any_hit], axis=1)  # nearest surface in the pixel
        d = self.pixel_dirs
        finite = np.isfinite(z)
        P = np.where(finite[..., None], d * (np.where(finite, z, 1.0) / d[..., 2])[..., None], d)
        # Point velocity in the camera frame: -(omega x P + rho), rho only for finite depth.
        dP = -(np.cross(om, P) + finite[..., None] * rho) * t_exp
        f = self.calib.P2[0, 0]
        Q = P + dP
        du = f * (Q[..., 0] / Q[..., 2] - P[..., 0] / P[..., 2])
        dv = f * (Q[..., 1] / Q[..., 2] - P[..., 1] / P[..., 2])
        smear = float(np.nanmax(np.hypot(du, dv)))
        if not np.isfinite(smear) or smear < 0.2:
            return img
        k = int(min(9, np.ceil(smear) + 1))
        u0, v0 = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        du, dv = np.nan_to_num(du).astype(np.float32), np.nan_to_num(dv).astype(np.float32)
        src = img.astype(np.float32)
        acc = np.zeros_like(src)
        for a in np.linspace(-0.5, 0.5, k).astype(np.float32):
            acc += cv2.remap(src, u0 + a * du, v0 + a * dv, cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
        return acc.astype(np.float64) / k

    def render_lidar(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``scan (M, 4)`` float32 (x, y, z, reflectance) in the velodyne frame, ``dynamic (M,)``."""
        if self.noise.lidar is not None:
            return self._render_lidar_noisy(i)
        T_w_velo = self.T_w_cam0[i] @ self.calib.T_cam0_velo
        dirs = self.lidar_dirs @ T_w_velo[:3, :3].T
        hits = self.cast(i, T_w_velo[:3, 3], dirs)
        sel = np.flatnonzero(hits.dist <= self.lidar_range)
        if self.lidar_min_return > 0 and sel.size:
            # A return needs enough echo: reflectance * cos(incidence) / range^2 (Lambertian
            # target) above the detector's threshold, so dark ground at grazing incidence
            # fades out at a few tens of metres while walls answer to the full range. Rays
            # too weak even at reflectance 1 are dropped before shading (same result, cheaper).
            cos_inc = np.abs(np.einsum("ij,ij->i", self._normals(i, hits, sel, dirs), dirs[sel]))
            need = self.lidar_min_return * hits.dist[sel] ** 2
            maybe = cos_inc >= need
            sel, cos_inc, need = sel[maybe], cos_inc[maybe], need[maybe]
            _, refl = self._material(i, hits, sel, need_rgb=False)
            strong = refl * cos_inc >= need
            sel, refl = sel[strong], refl[strong]
        else:
            _, refl = self._material(i, hits, sel, need_rgb=False)
        xyz = self.lidar_dirs[sel] * hits.dist[sel, None]
        scan = np.concatenate([xyz, refl[:, None]], axis=1).astype(np.float32)
        return scan, hits.dynamic[sel]

    def _render_lidar_noisy(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The HDL-64E model of sensors.py: each beam fires along its true (miscalibrated)
        direction from the pose of its firing time; the scan reports the nominal direction
        times a noisy range, compensated for the sweep's motion up to ``sweep_residual``."""
        ln = self.noise.lidar
        rng = sn.lidar_rng(self.seed, self.seq_id, i)
        T_w_velo_all = self.T_w_cam0 @ self.calib.T_cam0_velo
        T_w_velo = T_w_velo_all[i]
        xi = self._frame_twist(i, T_w_velo_all)
        M = sn.se3_exp(self.sweep_tau[:, None] * xi[None, :])  # (n_az, 4, 4) firing <- stamp
        n_beams = len(self.lidar_dirs) // self.n_azimuth
        T_w_fire = T_w_velo @ M  # (n_az, 4, 4)
        # Rays are beam-major, (beam, azimuth column): transform per column, no gathers.
        dirs = _per_column(T_w_fire[:, :3, :3], self._true_dirs_by_column)
        shape = (n_beams, self.n_azimuth, 3)
        origins = np.broadcast_to(T_w_fire[None, :, :3, 3], shape).reshape(-1, 3)
        hits = self.cast(i, origins, dirs)
        sel = np.flatnonzero(hits.dist <= self.lidar_range)
        u_detect = rng.random(len(self.lidar_dirs))
        if self.lidar_min_return > 0 and sel.size:
            cos_inc = np.abs(np.einsum("ij,ij->i", self._normals(i, hits, sel, dirs), dirs[sel]))
            need = self.lidar_min_return * hits.dist[sel] ** 2
            # Beams 3 widths below the threshold even at reflectance 1 (detected < 5 % of the
            # time there, < 0.3 % at the street's reflectances <= 0.5) are not shaded at all.
            maybe = cos_inc >= need * np.exp(-3.0 * ln.detection_width)
            sel, cos_inc, need = sel[maybe], cos_inc[maybe], need[maybe]
            _, refl = self._material(i, hits, sel, need_rgb=False)
            p = sn.detection_probability(refl * cos_inc / need, 1.0, ln.detection_width)
        else:
            _, refl = self._material(i, hits, sel, need_rgb=False)
            p = np.ones(len(sel))
        if ln.glass_drop > 0 and sel.size:
            glass = refl == WINDOW_REFLECTANCE
            static = ~hits.dynamic[sel]
            glass[static] |= self.static.attrs.material[hits.tri[sel[static]]] == Material.CAR_GLASS
            cars = self._cars_at(i)
            if cars is not None and (~static).any():
                mat = cars.attrs.material[hits.tri[sel[~static]]]
                glass[~static] |= mat == Material.CAR_GLASS
            p = np.where(glass, p * (1.0 - ln.glass_drop), p)
        ok = u_detect[sel] < p
        sel, refl = sel[ok], refl[ok]
        r = hits.dist[sel]
        sigma = ln.range_sigma + ln.range_sigma_per_m * r
        r = r + sigma * rng.standard_normal(len(sel))
        p_fire = self.lidar_dirs[sel] * r[:, None]  # in the sensor frame at its firing time
        if ln.sweep_residual < 1.0:
            # Compensation: the point in the stamp's frame, M p; a residual share stays out.
            # (Rotated on the whole beam x column grid: batched 3x3 products, no gathers.)
            grid = np.zeros((n_beams, self.n_azimuth, 3))
            grid.reshape(-1, 3)[sel] = p_fire
            by_col = np.ascontiguousarray(grid.transpose(1, 2, 0))  # (n_az, 3, n_beams)
            moved = _per_column(M[:, :3, :3], by_col)[sel] + M[sel % self.n_azimuth, :3, 3]
            xyz = p_fire + (1.0 - ln.sweep_residual) * (moved - p_fire)
        else:
            xyz = p_fire
        if ln.reflectance_sigma > 0:
            refl = np.clip(refl + ln.reflectance_sigma * rng.standard_normal(len(sel)), 0.0, 1.0)
        scan = np.concatenate([xyz, refl[:, None]], axis=1).astype(np.float32)
        return scan, hits.dynamic[sel]

    def render(self, i: int, lidar: bool = True) -> FrameRender:
        """Camera and (optionally) LiDAR of frame ``i``."""
        image, pdyn = self.render_camera(i)
        if lidar:
            scan, sdyn = self.render_lidar(i)
        else:
            scan, sdyn = np.zeros((0, 4), np.float32), np.zeros(0, bool)
        return FrameRender(image=image, pixel_dynamic=pdyn, scan=scan, scan_dynamic=sdyn)

    def cast_camera_depth(self, i: int, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Depth (z in camera 2, m; inf = sky) and dynamic flag of the rays through ``uv (K, 2)``.

        The rays are exactly those the renderer casts for image points ``uv`` of frame ``i``, so
        tests can check LiDAR / camera consistency at sub-pixel positions.
        """
        d_cam = pixel_rays(self.calib, uv)
        origin, dirs = self.camera_origin_dirs(i, d_cam)
        hits = self.cast(i, origin, dirs)
        return hits.dist * d_cam[:, 2], hits.dynamic
