"""Headless CPU depth rendering of a scene: a static mesh plus a cloth mesh whose vertices change between
frames, one ray per pixel (``geometry.raycast.RayCaster``: Open3D's ``RaycastingScene``, pixel centres at
integer coordinates, ray z = 1 in the camera frame so ``t_hit`` is the depth). Per pixel the renderer also
returns which geometry and triangle was hit and the barycentric coordinates of the hit, which make
ground-truth labels exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.raycast import NO_HIT, RayCaster

STATIC_ID = 0
CLOTH_ID = 1
__all__ = ["CLOTH_ID", "NO_HIT", "RenderResult", "Renderer", "STATIC_ID"]


@dataclass
class RenderResult:
    depth_m: np.ndarray        # (H, W) float32, NaN where no surface
    geometry_id: np.ndarray    # (H, W) uint32: STATIC_ID, CLOTH_ID or NO_HIT
    triangle_id: np.ndarray    # (H, W) int64, -1 where no surface
    barycentric: np.ndarray    # (H, W, 2) float32 (b1, b2): point = (1-b1-b2) v0 + b1 v1 + b2 v2
    normal_world: np.ndarray   # (H, W, 3) float32 unit geometric normal of the hit triangle
    points_world: np.ndarray   # (H, W, 3) float32 hit points, NaN where no surface


class Renderer:
    """A static mesh (the scene) plus a cloth mesh whose vertices change between frames."""

    def __init__(self, static_vertices: np.ndarray, static_faces: np.ndarray,
                 cloth_vertices: np.ndarray | None, cloth_faces: np.ndarray | None):
        self.caster = RayCaster()
        sid = self.caster.add(static_vertices, static_faces)
        assert sid == STATIC_ID
        self.has_cloth = cloth_vertices is not None
        if self.has_cloth:
            cid = self.caster.add(cloth_vertices, cloth_faces)
            assert cid == CLOTH_ID

    def render(self, K: np.ndarray, T_world_camera: np.ndarray, width: int, height: int) -> RenderResult:
        hit = self.caster.render(K, T_world_camera, width, height)
        valid = np.isfinite(hit.depth_m)
        pts = hit.origin + hit.rays * np.where(valid, hit.depth_m, np.float32(np.nan))[..., None]
        n = hit.normal.astype(np.float32)
        # orient normals toward the camera (the cloth is two-sided)
        flip = np.einsum("hwc,hwc->hw", n, hit.rays) > 0
        n[flip] *= -1
        tri = np.where(valid, hit.triangle_id.astype(np.int64), -1)
        return RenderResult(depth_m=hit.depth_m, geometry_id=hit.geometry_id, triangle_id=tri,
                            barycentric=hit.barycentric.astype(np.float32), normal_world=n,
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
        occ = self.caster.occluded(rays, tnear=0.0, tfar=1.0)
        vis = np.ones(len(pts), bool)
        vis[ok] = ~occ
        return vis.reshape(shp)
