"""Ray casting of the synthetic world with Embree (trimesh + embreex): camera 2 and the LiDAR.

Third stage. The same scene is cast for both sensors: the static mesh (one Embree scene per
sequence) and the moving-car mesh of the frame (rebuilt per frame) are each cast and the nearer
hit wins. Camera pixels are shaded (solid textures, Lambert sun + ambient, hard shadows from a
second cast towards the sun) and averaged over ss x ss sub-samples; LiDAR returns keep their
range-limited points in the velodyne frame with a reflectance from the hit material.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from egofusion.data.kitti import Calibration
from egofusion.data.synth.rig import camera_rays, lidar_directions, pixel_rays
from egofusion.data.synth.scene import MovingCars, StaticScene
from egofusion.data.synth.textures import FaceAttributes, road_coordinate_map, shade_points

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


class SequenceRenderer:
    """Renders frames of one sequence; poses are the trajectory's ``T_w_cam0 (N, 4, 4)``.

    ``calib`` fixes camera 2 (P2) and the LiDAR extrinsic (Tr); ``image_size`` is (W, H).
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
        self._car_cache: tuple[int, _Target | None] | None = None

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
        ss2 = self.ss * self.ss
        img = rgb.reshape(H, W, ss2, 3).mean(axis=2)
        img = np.clip(img, 0.0, 1.0) ** (1 / 1.15)  # mild gamma, like a camera response
        dyn = hits.dynamic.reshape(H, W, ss2).any(axis=2)
        return (img * 255.0 + 0.5).astype(np.uint8), dyn

    def render_lidar(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``scan (M, 4)`` float32 (x, y, z, reflectance) in the velodyne frame, ``dynamic (M,)``."""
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
