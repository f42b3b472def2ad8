"""Procedural front-loading washing machine: a front panel with a circular door opening and a
cylindrical drum behind it, as convex parts (so MuJoCo collides with it exactly as rendered).

Washer frame: origin on the floor below the door centre, x out of the front face (toward the robot),
y to the machine's left, z up. The front face is the plane x = 0, the machine extends to x = -depth.
The open door is a disc swung outward about a vertical hinge on the opening's +y side.
The circular opening and the drum are regular ``n_segments``-gons (24 by default): the panel around the
opening is split into angular sectors, each a convex prism; the drum wall is a ring of trapezoid prisms
plus a back disc. ``washer_mesh`` gives the whole machine as one small triangle mesh, ``write_obj``
stores it for viewers; ``sim/washer.obj`` (26 KB, package data) is that file for the default parameters,
regenerate it with ``python -c "from geometry.washer import write_obj; write_obj('sim/washer.obj')"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .meshes import box_vertices, merge_convex_parts


@dataclass
class WasherParams:
    width_m: float = 0.60
    height_m: float = 0.85
    depth_m: float = 0.55
    panel_thickness_m: float = 0.02
    door_center_height_m: float = 0.50
    door_radius_m: float = 0.16
    drum_radius_m: float = 0.23
    drum_depth_m: float = 0.42
    wall_m: float = 0.01
    n_segments: int = 24
    door_open_rad: float = 1.9          # about 110 deg, swung outward about a vertical hinge
    door_thickness_m: float = 0.05
    door_rim_m: float = 0.04            # door radius = opening radius + rim


def _yz_prism(poly_yz: np.ndarray, x0: float, x1: float) -> np.ndarray:
    """Prism from a convex polygon in the (y, z) plane extruded over x in [x0, x1]."""
    n = len(poly_yz)
    a = np.column_stack([np.full(n, x0), poly_yz])
    b = np.column_stack([np.full(n, x1), poly_yz])
    return np.concatenate([a, b])


def _square_ray_point(angle: float, half: float) -> np.ndarray:
    d = np.array([np.cos(angle), np.sin(angle)])
    return d * (half / np.max(np.abs(d)))


def washer_parts(p: WasherParams = WasherParams()) -> list[np.ndarray]:
    """Convex parts (vertex sets, washer frame) of the machine."""
    parts: list[np.ndarray] = []
    zc, r, t = p.door_center_height_m, p.door_radius_m, p.panel_thickness_m
    half = min(p.width_m / 2, zc, p.height_m - zc) - 1e-3  # square block around the opening
    angles = np.linspace(0, 2 * np.pi, p.n_segments + 1)
    c = np.array([0.0, zc])
    for a0, a1 in zip(angles[:-1], angles[1:]):
        poly = [c + r * np.array([np.cos(a0), np.sin(a0)]), c + r * np.array([np.cos(a1), np.sin(a1)]),
                c + _square_ray_point(a1, half)]
        # square corners swept between the two rays
        for k in range(4):
            ca = np.pi / 4 + k * np.pi / 2
            if a0 < ca < a1:
                poly.append(c + _square_ray_point(ca, half))
        poly.append(c + _square_ray_point(a0, half))
        parts.append(_yz_prism(np.array(poly), -t, 0.0))
    # panel strips outside the square block
    w2 = p.width_m / 2
    if w2 - half > 1e-4:
        for s in (-1, 1):
            yc = s * (half + (w2 - half) / 2)
            parts.append(box_vertices([-t / 2, yc, p.height_m / 2], [t / 2, (w2 - half) / 2, p.height_m / 2]))
    zb, zt = zc - half, zc + half
    if zb > 1e-4:
        parts.append(box_vertices([-t / 2, 0, zb / 2], [t / 2, half, zb / 2]))
    if p.height_m - zt > 1e-4:
        parts.append(box_vertices([-t / 2, 0, (zt + p.height_m) / 2], [t / 2, half, (p.height_m - zt) / 2]))
    # drum: ring of trapezoid prisms + back disc
    R, w = p.drum_radius_m, p.wall_m
    x0, x1 = -t - p.drum_depth_m, -t
    for a0, a1 in zip(angles[:-1], angles[1:]):
        d0, d1 = np.array([np.cos(a0), np.sin(a0)]), np.array([np.cos(a1), np.sin(a1)])
        poly = np.array([c + R * d0, c + R * d1, c + (R + w) * d1, c + (R + w) * d0])
        parts.append(_yz_prism(poly, x0, x1))
    disc = np.array([c + (R + w) * np.array([np.cos(a), np.sin(a)]) for a in angles[:-1]])
    parts.append(_yz_prism(disc, x0 - w, x0))
    # cabinet: top, sides, back (the floor closes the bottom)
    d, hgt = p.depth_m, p.height_m
    parts.append(box_vertices([-(t + d) / 2, 0, hgt - w / 2], [(d - t) / 2, w2, w / 2]))
    for s in (-1, 1):
        parts.append(box_vertices([-(t + d) / 2, s * (w2 - w / 2), hgt / 2], [(d - t) / 2, w / 2, hgt / 2]))
    parts.append(box_vertices([-d + w / 2, 0, hgt / 2], [w / 2, w2, hgt / 2]))
    parts.append(door_part(p))
    return parts


def door_part(p: WasherParams) -> np.ndarray:
    """The open door: a disc (n-gon prism) of radius opening + rim, hinged on a vertical axis at the
    opening's +y side, swung outward by ``door_open_rad``."""
    zc, R = p.door_center_height_m, p.door_radius_m + p.door_rim_m
    angles = np.linspace(0, 2 * np.pi, p.n_segments + 1)[:-1]
    disc = np.stack([R * np.cos(angles), zc + R * np.sin(angles)], axis=1)
    closed = _yz_prism(disc, 0.0, p.door_thickness_m)
    hinge = np.array([0.0, R + 0.01, 0.0])
    c, s = np.cos(p.door_open_rad), np.sin(p.door_open_rad)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return (closed - hinge) @ Rz.T + hinge


def washer_mesh(p: WasherParams = WasherParams()) -> tuple[np.ndarray, np.ndarray]:
    """The machine as one triangle mesh: vertices (V, 3) in the washer frame, faces (F, 3)."""
    return merge_convex_parts(washer_parts(p))


def write_obj(path: str | Path, p: WasherParams = WasherParams()) -> Path:
    """Write the washer mesh as a Wavefront OBJ (about 30 KB) and return its path."""
    v, f = washer_mesh(p)
    path = Path(path)
    with path.open("w") as fh:
        fh.write("# procedural front-loader, laundry-pipeline sim.washer\n")
        fh.writelines(f"v {a:.5f} {b:.5f} {c:.5f}\n" for a, b, c in v)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
    return path
