"""Ray casting against triangle meshes with Open3D's ``RaycastingScene`` (Embree, CPU): depth images with
per-pixel geometry and triangle ids, first hits along a direction, distances, occlusion tests.

Depth images use the rays of ``geometry.camera.pixel_rays`` (z = 1 in the camera frame, pixel centres at
integer coordinates), so the ray parameter ``t_hit`` is the depth directly. Per pixel the result also says
which mesh (in the order they were added) and which triangle was hit, and where on it (barycentric
coordinates): ground-truth labels are exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from .camera import pixel_rays

NO_HIT = np.iinfo(np.uint32).max        # geometry id of a ray that hit nothing


@dataclass
class DepthHits:
    """One ray-cast depth image (``RayCaster.render``)."""

    depth_m: np.ndarray        # (H, W) float32, NaN where no surface
    geometry_id: np.ndarray    # (H, W) uint32: index of the mesh hit (in the order added), NO_HIT where none
    triangle_id: np.ndarray    # (H, W) uint32: triangle of that mesh (meaningless where no hit)
    barycentric: np.ndarray    # (H, W, 2) float32 (b1, b2): point = (1-b1-b2) v0 + b1 v1 + b2 v2
    normal: np.ndarray         # (H, W, 3) float32 unit geometric normal of the hit triangle (meshes' frame)
    rays: np.ndarray           # (H, W, 3) float32 ray directions in the meshes' frame (camera z = 1)
    origin: np.ndarray         # (3,) float32 the camera centre in the meshes' frame


class RayCaster:
    """Triangle meshes (vertices (V, 3), faces (F, 3)) in one frame, cast against together."""

    def __init__(self, meshes=()):
        self.scene = o3d.t.geometry.RaycastingScene()
        self.count = 0
        for v, f in meshes:
            self.add(v, f)

    def add(self, vertices: np.ndarray, faces: np.ndarray) -> int:
        """Add a mesh; returns its geometry id (meshes without faces are skipped: -1)."""
        if len(faces) == 0:
            return -1
        gid = self.scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                                       o3d.core.Tensor(np.asarray(faces, np.uint32)))
        self.count += 1
        return int(gid)

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> dict:
        """``cast_rays`` of rays (..., 6) built from ``origins`` (broadcast) and ``dirs`` (..., 3), float32:
        numpy arrays ``t_hit``, ``geometry_ids``, ``primitive_ids``, ``primitive_uvs``, ``primitive_normals``."""
        rays = np.empty(np.shape(dirs)[:-1] + (6,), np.float32)
        rays[..., :3] = origins
        rays[..., 3:] = dirs
        return self.cast_rays(rays)

    def cast_rays(self, rays) -> dict:
        """``cast_rays`` of prepared rays ((..., 6) float32 array or Open3D tensor)."""
        t = rays if isinstance(rays, o3d.core.Tensor) else o3d.core.Tensor(np.asarray(rays, np.float32))
        out = self.scene.cast_rays(t)
        return {k: out[k].numpy() for k in out}

    def first_hit(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Ray parameter (float64, inf = no hit) of the first surface along ``direction`` from each of
        ``origins`` (N, 3)."""
        rays = np.concatenate([origins, np.broadcast_to(direction, origins.shape)], axis=1).astype(np.float32)
        return self.scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (float32) from each of ``points`` (N, 3) to the nearest surface."""
        return self.scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy()

    def occluded(self, rays: np.ndarray, tnear: float = 0.0, tfar: float = 1.0) -> np.ndarray:
        """``test_occlusions`` of rays (N, 6): True where a surface lies between ``tnear`` and ``tfar``."""
        return self.scene.test_occlusions(o3d.core.Tensor(np.asarray(rays, np.float32)),
                                          tnear=tnear, tfar=tfar).numpy().astype(bool)

    def render(self, K: np.ndarray, T_frame_camera: np.ndarray, width: int, height: int) -> DepthHits:
        """Depth image of a camera with intrinsics ``K`` at pose ``T_frame_camera`` (camera -> the meshes'
        frame), one ray per pixel centre (ray directions rotated in float32)."""
        R = np.asarray(T_frame_camera)[:3, :3].astype(np.float32)
        o = np.asarray(T_frame_camera)[:3, 3].astype(np.float32)
        d = pixel_rays(K, width, height, np.float32) @ R.T
        hit = self.cast(o, d)
        t = hit["t_hit"]
        return DepthHits(depth_m=np.where(np.isfinite(t), t, np.nan).astype(np.float32),
                         geometry_id=hit["geometry_ids"], triangle_id=hit["primitive_ids"],
                         barycentric=hit["primitive_uvs"], normal=hit["primitive_normals"], rays=d, origin=o)


def render_depth(meshes, K: np.ndarray, T_frame_camera: np.ndarray, width: int, height: int) -> DepthHits:
    """``RayCaster(meshes).render(K, T_frame_camera, width, height)``."""
    return RayCaster(meshes).render(K, T_frame_camera, width, height)
