"""Steps 5-7 of paper 001 sec. III: degree-2 splines, grasp frames (sec. III-B), selection (sec. VI).

Spline: scipy ``splprep`` with k = 2 and s = 0 (interpolating, as the paper interpolates the nodes),
parameterised by chord length, sampled every ``spline_sample_spacing_m``.

Poses: the spline and its tangent are projected on the reference plane; for each control node the
target point is the projected-spline sample closest to the projected node. Pose x axis = projected
tangent (the gripper sliding axis, sign chosen so that x . e1 >= 0 for determinism), z axis = -n (the
approach direction, from the camera into the cloth towards the bottom), y = z x x. Choice: the frame
origin is the *3D* spline point at the target point (the paper does not say at which height the frame
sits; the projected point would lie on the bin bottom, useless for a grasp), so the frame keeps the
wrinkle's height. Choice: a frame is only made where a tangent line does approximate the projected
curve, i.e. the curve turns by at most ``max_turn_rad`` between the chords ``tangent_window_m`` / 2
before and after the target point (paths hook where wrinkles cross; a hook's tangent is meaningless).
Measured and rejected: dropping the frames within ``tangent_window_m`` / 2 of the spline ends (where
most wrong top-ranked axes are) leaves half the scenes without any frame (synthetic success
0.90 -> 0.38, simulated towels 0.6 -> 0.3).

Selection: bin picking ranks by height above the bottom plane, highest first (sec. VI: "the one with the
greatest depth from the bin bottom plane"); washer recovery ranks by distance from the drum centre,
farthest first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import splev, splprep


@dataclass
class PoseParams:
    spline_sample_spacing_m: float = 0.0025
    spline_smoothing_m: float = 0.003      # 0 = interpolating spline (the paper); see fit_spline
    tangent_window_m: float = 0.03         # 0 = spline derivative; see fit_spline
    max_turn_rad: float = np.deg2rad(30.0)   # a frame needs the projected spline this straight
    min_tangent_norm: float = 1e-6


def fit_spline(nodes_xyz: np.ndarray, spacing_m: float, smoothing_m: float = 0.0,
               tangent_window_m: float = 0.0) -> tuple[np.ndarray, np.ndarray] | None:
    """Degree-2 3D spline through ordered nodes: (M,3) samples and (M,3) unit tangents.

    ``smoothing_m`` = 0 interpolates the nodes (the paper); > 0 lets the spline pass within about that
    RMS distance of them (splprep s = n * smoothing_m**2). Tangents are chords between the samples
    ``tangent_window_m`` / 2 of arc length either side (0: the analytic derivative).
    """
    pts = np.asarray(nodes_xyz, dtype=np.float64)
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
    pts = pts[keep]
    if len(pts) < 3:
        return None
    try:
        tck, _ = splprep(pts.T, k=2, s=len(pts) * smoothing_m ** 2)
    except (ValueError, TypeError):
        return None
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    u = np.linspace(0.0, 1.0, max(10, int(np.ceil(length / spacing_m)) + 1))
    samples = np.array(splev(u, tck)).T
    if tangent_window_m > 0:
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(samples, axis=0), axis=1))]
        lo = np.searchsorted(arc, arc - tangent_window_m / 2)
        hi = np.minimum(np.searchsorted(arc, arc + tangent_window_m / 2), len(arc) - 1)
        tangents = samples[hi] - samples[lo]
    else:
        tangents = np.array(splev(u, tck, der=1)).T
    return samples, tangents / np.maximum(np.linalg.norm(tangents, axis=1, keepdims=True), 1e-12)


def frames_on_spline(samples: np.ndarray, tangents: np.ndarray, nodes_xyz: np.ndarray, plane: np.ndarray,
                     e1: np.ndarray, p: PoseParams) -> np.ndarray:
    """Sec. III-B: one frame per control node, (n,4,4) in the input (camera) frame."""
    n = plane[:3] / np.linalg.norm(plane[:3])
    proj = samples - np.outer(samples @ n + plane[3], n)
    t_proj = tangents - np.outer(tangents @ n, n)
    nodes_proj = nodes_xyz - np.outer(nodes_xyz @ n + plane[3], n)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(proj, axis=0), axis=1))]
    half = 0.5 * max(p.tangent_window_m, 2 * p.spline_sample_spacing_m)
    out = []
    for q in nodes_proj:
        j = int(np.argmin(np.linalg.norm(proj - q, axis=1)))
        lo = int(np.searchsorted(arc, arc[j] - half))
        hi = min(int(np.searchsorted(arc, arc[j] + half)), len(arc) - 1)
        a, b = proj[j] - proj[lo], proj[hi] - proj[j]
        if np.linalg.norm(a) > 1e-9 and np.linalg.norm(b) > 1e-9:
            turn = np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0))
            if turn > p.max_turn_rad:          # no tangent line approximates the curve here
                continue
        t = t_proj[j]
        norm = np.linalg.norm(t)
        if norm < p.min_tangent_norm:
            continue
        x = t / norm
        if x @ e1 < 0:
            x = -x
        z = -n
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, samples[j]
        out.append(T)
    return np.array(out).reshape(-1, 4, 4)


def rank_by_height(poses: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Indices of ``poses`` by height of their origin above ``plane``, highest first (bin picking)."""
    n = plane[:3] / np.linalg.norm(plane[:3])
    return np.argsort(-(poses[:, :3, 3] @ n + plane[3]), kind="stable")


def rank_by_distance(poses: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Indices of ``poses`` by distance of their origin from ``centre``, farthest first (washer drum)."""
    return np.argsort(-np.linalg.norm(poses[:, :3, 3] - np.asarray(centre), axis=1), kind="stable")
