"""Pinhole camera: intrinsics, pixel rays, depth back-projection and projection of points to pixels.

Conventions: the optical frame (x right, y down, z forward); pixel (u, v) has its centre at integer
coordinates (OpenCV); ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; depth is z in the camera frame in
metres, a pixel without data is NaN or <= 0.

The ray of pixel (u, v) is ``r = ((u - cx) / fx, (v - cy) / fy, 1)`` (``pixel_rays``), so a pixel of depth
z back-projects to ``z r`` and a ray-cast hit at parameter t along ``r`` has depth t (``geometry.raycast``).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def pinhole(width: int, height: int, f_px: float) -> np.ndarray:
    """K of a pinhole camera with square pixels and the principal point at the image centre."""
    return np.array([[f_px, 0, (width - 1) / 2], [0, f_px, (height - 1) / 2], [0, 0, 1.0]])


def pinhole_from_fov(width: int, height: int, horizontal_fov_rad: float) -> np.ndarray:
    """``pinhole`` with the focal length of a horizontal field of view ``horizontal_fov_rad``."""
    fx = 0.5 * width / np.tan(0.5 * horizontal_fov_rad)
    return np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fx, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """Pose (4x4, maps camera-frame points to the parent frame) of an optical-frame camera at ``eye``
    looking at ``target``, the image's up direction as close to ``up`` as possible."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    y = -np.asarray(up, float)
    y = y - np.dot(y, z) * z
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, :3] = np.stack([np.cross(y, z), y, z], axis=1)
    T[:3, 3] = eye
    return T


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``T`` (4x4) applied to points (..., 3), float64."""
    points = np.asarray(points, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


def pixel_rays(K: np.ndarray, width: int, height: int, dtype=np.float64) -> np.ndarray:
    """(H, W, 3) camera-frame rays with z = 1 through every pixel centre, computed in float64 and cast to
    ``dtype`` (cached, read-only)."""
    return _pixel_rays(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height),
                       np.dtype(dtype).str)


@lru_cache(maxsize=16)
def _pixel_rays(fx: float, fy: float, cx: float, cy: float, width: int, height: int, dtype: str) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1).astype(dtype)
    rays.setflags(write=False)
    return rays


def back_project(depth_m: np.ndarray, K: np.ndarray, *, stride: int = 1, organized: bool = False,
                 return_pixels: bool = False, dtype=np.float64):
    """Camera-frame points of a depth image (H, W): pixel (u, v) of depth z goes to ``z * pixel_rays[v, u]``,
    every ``stride``-th pixel in u and v, computed in ``dtype``.

    - ``organized=False`` (default): the valid pixels' points (N, 3) (finite depth > 0), in row-major
      pixel order; with ``return_pixels`` also their pixel coordinates (N, 2) int64 (u, v).
    - ``organized=True``: ``(points (H', W', 3), valid (H', W') bool)`` of the strided image; invalid
      pixels keep ``z * ray`` of their raw depth (NaN stays NaN)."""
    d = np.asarray(depth_m)[::stride, ::stride]
    rays = pixel_rays(K, depth_m.shape[1], depth_m.shape[0], dtype)[::stride, ::stride]
    z = d.astype(dtype, copy=False)
    valid = np.isfinite(z) & (z > 0)
    if organized:
        return rays * z[..., None], valid
    pts = rays[valid] * z[valid][:, None]
    if not return_pixels:
        return pts
    v, u = np.nonzero(valid)
    return pts, np.column_stack([u * stride, v * stride]).astype(np.int64)


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel coordinates (..., 2) float ``(fx x / z + cx, fy y / z + cy)`` of camera-frame points (..., 3);
    inf / NaN where z = 0 (points behind the camera, z < 0, project too: test z first)."""
    p = np.asarray(points)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([K[0, 0] * p[..., 0] / p[..., 2] + K[0, 2], K[1, 1] * p[..., 1] / p[..., 2] + K[1, 2]], axis=-1)
