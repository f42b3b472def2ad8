"""Small geometry helpers shared by the scene builders, the renderer and the world node (numpy only)."""

from __future__ import annotations

import numpy as np

from geometry.meshes import box_vertices, convex_triangles, merge_convex_parts  # noqa: F401 (used across sim)
from geometry.rotations import quat_wxyz, rot_axis, rot_z  # noqa: F401 (used across sim)


def pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def transform(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


def robot_from_sim(sim_origin_m, sim_yaw_rad: float = 0.0) -> np.ndarray:
    """4x4 ``T_robot_sim``: the simulated world (floor z = 0) placed in the robot's world, turned by
    ``sim_yaw_rad`` about the vertical and its origin at ``sim_origin_m``."""
    T = np.eye(4)
    T[:3, :3] = rot_z(float(sim_yaw_rad))
    T[:3, 3] = np.asarray(sim_origin_m, float)
    return T


def projected_area_m2(P: np.ndarray, faces: np.ndarray, cell_m: float) -> float:
    """Area (m^2) of the union of triangles ``faces`` over 2-D points ``P`` (V, 2) metres, rasterised on
    a square grid of ``cell_m`` (a cell counts if its centre lies in a triangle): overlapping layers
    count once."""
    P = np.asarray(P, float)
    if len(P) == 0 or len(faces) == 0:
        return 0.0
    P = (P - P.min(axis=0)) / cell_m
    ns, nz = int(P[:, 0].max()) + 2, int(P[:, 1].max()) + 2
    grid = np.zeros((nz, ns), bool)
    for f in faces:
        t = P[f]
        lo = np.floor(t.min(0)).astype(int)
        hi = np.ceil(t.max(0)).astype(int)
        xs, ys = np.meshgrid(np.arange(lo[0], hi[0] + 1) + 0.5, np.arange(lo[1], hi[1] + 1) + 0.5)
        q = np.stack([xs.ravel(), ys.ravel()], axis=1)
        e0, e1 = t[1] - t[0], t[2] - t[0]
        den = e0[0] * e1[1] - e0[1] * e1[0]
        if abs(den) < 1e-12:
            continue
        r = q - t[0]
        l1 = (r[:, 0] * e1[1] - r[:, 1] * e1[0]) / den
        l2 = (e0[0] * r[:, 1] - e0[1] * r[:, 0]) / den
        ok = (l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1)
        qi = np.floor(q[ok]).astype(int)
        qi = qi[(qi[:, 0] < ns) & (qi[:, 1] < nz)]
        grid[qi[:, 1], qi[:, 0]] = True
    return float(grid.sum() * cell_m**2)
