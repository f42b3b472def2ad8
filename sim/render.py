"""Headless CPU depth rendering with Open3D's ``RaycastingScene`` (Embree), one ray per pixel.

Rays are ``R @ K^-1 [u, v, 1]`` with pixel centres at integer coordinates (the OpenCV
convention: pixel (u, v) has its centre at (u, v)), direction z = 1 in the camera frame, so the ray
parameter ``t_hit`` is the depth (z) directly. Per pixel the renderer also returns which geometry and
triangle was hit and the barycentric coordinates of the hit, which make ground-truth labels exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d

STATIC_ID = 0
CLOTH_ID = 1
NO_HIT = np.iinfo(np.uint32).max


@dataclass
class RenderResult:
    depth_m: np.ndarray        # (H, W) float32, NaN where no surface
    geometry_id: np.ndarray    # (H, W) uint32: STATIC_ID, CLOTH_ID or NO_HIT
    triangle_id: np.ndarray    # (H, W) int64, -1 where no surface
    barycentric: np.ndarray    # (H, W, 2) float32 (b1, b2): point = (1-b1-b2) v0 + b1 v1 + b2 v2
    normal_world: np.ndarray   # (H, W, 3) float32 unit geometric normal of the hit triangle
    points_world: np.ndarray   # (H, W, 3) float32 hit points, NaN where no surface


def pixel_rays_camera(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) camera-frame ray directions with z = 1 through every pixel centre (cached, read-only)."""
    return _pixel_rays(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))


@lru_cache(maxsize=8)
def _pixel_rays(fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> np.ndarray:
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    rays = np.stack([x, y, np.ones_like(x)], axis=-1).astype(np.float32)
    rays.setflags(write=False)
    return rays


class Renderer:
    """A static mesh (the scene) plus a cloth mesh whose vertices change between frames."""

    def __init__(self, static_vertices: np.ndarray, static_faces: np.ndarray,
                 cloth_vertices: np.ndarray | None, cloth_faces: np.ndarray | None):
        self.scene = o3d.t.geometry.RaycastingScene()
        sid = self.scene.add_triangles(o3d.core.Tensor(np.asarray(static_vertices, np.float32)),
                                       o3d.core.Tensor(np.asarray(static_faces, np.uint32)))
        assert sid == STATIC_ID
        self.has_cloth = cloth_vertices is not None
        if self.has_cloth:
            cid = self.scene.add_triangles(o3d.core.Tensor(np.asarray(cloth_vertices, np.float32)),
                                           o3d.core.Tensor(np.asarray(cloth_faces, np.uint32)))
            assert cid == CLOTH_ID

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> dict:
        rays = np.empty(dirs.shape[:-1] + (6,), np.float32)
        rays[..., :3] = origins
        rays[..., 3:] = dirs
        out = self.scene.cast_rays(o3d.core.Tensor(rays))
        return {k: out[k].numpy() for k in out}

    def render(self, K: np.ndarray, T_world_camera: np.ndarray, width: int, height: int) -> RenderResult:
        d_cam = pixel_rays_camera(K, width, height)
        R, t = T_world_camera[:3, :3].astype(np.float32), T_world_camera[:3, 3].astype(np.float32)
        d_world = d_cam @ R.T
        hit = self.cast(t, d_world)
        t_hit = hit["t_hit"]
        valid = np.isfinite(t_hit)
        depth = np.where(valid, t_hit, np.nan).astype(np.float32)
        pts = t + d_world * np.where(valid, t_hit, np.float32(np.nan))[..., None]
        n = hit["primitive_normals"].astype(np.float32)
        # orient normals toward the camera (the cloth is two-sided)
        flip = np.einsum("hwc,hwc->hw", n, d_world) > 0
        n[flip] *= -1
        tri = np.where(valid, hit["primitive_ids"].astype(np.int64), -1)
        return RenderResult(depth_m=depth, geometry_id=hit["geometry_ids"], triangle_id=tri,
                            barycentric=hit["primitive_uvs"].astype(np.float32), normal_world=n,
                            points_world=pts)

    def visible_from(self, origin: np.ndarray, points: np.ndarray, tol_m: float = 2e-3) -> np.ndarray:
        """Which ``points`` (..., 3) have a free line of sight to ``origin`` (nothing closer than
        ``tol_m`` before the point). Non-finite points count as visible."""
        shp = points.shape[:-1]
        pts = points.reshape(-1, 3)
        ok = np.isfinite(pts[:, 0])
        d = pts[ok].astype(np.float32) - np.asarray(origin, np.float32)
        dist = np.sqrt(np.einsum("nc,nc->n", d, d))
        rays = np.empty((len(d), 6), np.float32)
        rays[:, :3] = origin
        # test_occlusions takes one tfar for all rays: scale each ray to reach tol_m before its point at t = 1
        np.multiply(d, ((dist - tol_m) / np.maximum(dist, 1e-12))[:, None], out=rays[:, 3:])
        occ = self.scene.test_occlusions(o3d.core.Tensor(rays), tnear=0.0, tfar=1.0).numpy().astype(bool)
        vis = np.ones(len(pts), bool)
        vis[ok] = ~occ
        return vis.reshape(shp)
