"""Per-frame ground truth from an exact render of the settled cloth mesh.

* ``cloth_mask``: pixels whose ray hits a cloth triangle first.
* ``uv``: material coordinates of the hit point, barycentric interpolation of the vertices' (u, v).
* ``hem_mask``: cloth pixels whose material point lies within ``hem_width_m`` of the cloth's border,
  measured on the flat cloth (choice: 3 cm, about a towel's hem band plus one grid cell).
* corners: the 4 cloth corners (ids as in ``sim.cloth``) projected to pixels; ``corner_visible`` if the
  corner projects inside the image and the camera ray toward it is not blocked more than ``corner_tol_m``
  (1 cm) in front of it.
* ``ridge_map``: +1 ridge, -1 valley, 0 neither, on cloth pixels. Computed from the clean depth as the
  principal curvatures of the depth surface z(x, y) seen from the camera (x, y lateral metres on the
  cloth, pixel size z / f): depth smoothed by a Gaussian of ``ridge_sigma_m`` (1 cm) with normalised
  convolution over cloth pixels only; Hessian by central differences. A ridge (a fold toward the
  camera) has depth curving up across it: largest eigenvalue > ``ridge_min_curvature_per_m``
  (choice: 25 1/m, folds tighter than a 4 cm radius); a valley has the smallest eigenvalue below minus
  that; where both, the larger magnitude wins. Pixels within 2 px of a depth jump over 2 cm or of the
  cloth's silhouette are 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from geometry.camera import project

from .cloth import ClothSpec, border_distance_m, corner_vertex_ids, material_uv
from .render import CLOTH_ID, Renderer, RenderResult


@dataclass(frozen=True)
class GroundTruthParams:
    hem_width_m: float = 0.03
    corner_tol_m: float = 0.01
    ridge_sigma_m: float = 0.01
    ridge_min_curvature_per_m: float = 25.0


@dataclass
class GroundTruth:
    cloth_mask: np.ndarray
    hem_mask: np.ndarray
    uv: np.ndarray
    corner_px: np.ndarray
    corner_visible: np.ndarray
    corner_ids: np.ndarray
    ridge_map: np.ndarray


def ridge_valley_map(depth_m: np.ndarray, mask: np.ndarray, focal_px: float,
                     sigma_m: float = 0.01, min_curvature_per_m: float = 25.0) -> np.ndarray:
    """int8 map: +1 ridge, -1 valley, 0 (see module docstring)."""
    out = np.zeros(depth_m.shape, np.int8)
    if not mask.any():
        return out
    # work on the cloth's bounding box plus a margin (the filters only reach that far)
    rows, cols = np.nonzero(mask)
    zmed = float(np.median(depth_m[mask]))
    m = int(np.ceil(4 * max(0.7, sigma_m * focal_px / zmed))) + 3
    r0, r1 = max(0, rows.min() - m), min(mask.shape[0], rows.max() + m + 1)
    c0, c1 = max(0, cols.min() - m), min(mask.shape[1], cols.max() + m + 1)
    out[r0:r1, c0:c1] = _ridge_valley(depth_m[r0:r1, c0:c1], mask[r0:r1, c0:c1], focal_px, sigma_m,
                                      min_curvature_per_m, zmed)
    return out


def _ridge_valley(depth_m, mask, focal_px, sigma_m, min_curvature_per_m, zmed):
    out = np.zeros(depth_m.shape, np.int8)
    z = np.where(mask, depth_m, 0.0).astype(np.float64)
    sigma_px = max(0.7, sigma_m * focal_px / zmed)
    w = ndimage.gaussian_filter(mask.astype(np.float64), sigma_px)
    zs = ndimage.gaussian_filter(z, sigma_px) / np.maximum(w, 1e-9)
    zs = np.where(mask, zs, np.nan)
    pix = zs / focal_px  # metres per pixel at each pixel
    zyy = (np.roll(zs, -1, 0) - 2 * zs + np.roll(zs, 1, 0)) / pix**2
    zxx = (np.roll(zs, -1, 1) - 2 * zs + np.roll(zs, 1, 1)) / pix**2
    zxy = (np.roll(np.roll(zs, -1, 0), -1, 1) - np.roll(np.roll(zs, -1, 0), 1, 1)
           - np.roll(np.roll(zs, 1, 0), -1, 1) + np.roll(np.roll(zs, 1, 0), 1, 1)) / (4 * pix**2)
    tr, det = zxx + zyy, zxx * zyy - zxy**2
    disc = np.sqrt(np.maximum(tr**2 / 4 - det, 0.0))
    lmax, lmin = tr / 2 + disc, tr / 2 - disc
    # exclude silhouettes and depth jumps
    zf = np.where(mask, depth_m, np.inf)
    jump = (ndimage.maximum_filter(np.where(mask, depth_m, -np.inf), 3) - ndimage.minimum_filter(zf, 3)) > 0.02
    bad = ndimage.binary_dilation(jump | ~mask, iterations=2) | ~np.isfinite(lmax)
    ridge = lmax > min_curvature_per_m
    valley = lmin < -min_curvature_per_m
    both = ridge & valley
    out[ridge] = 1
    out[valley] = -1
    out[both & (np.abs(lmax) >= np.abs(lmin))] = 1
    out[bad] = 0
    return out


def ground_truth(render: RenderResult, renderer: Renderer, spec: ClothSpec, cloth_vertices: np.ndarray,
                 cloth_faces: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray,
                 params: GroundTruthParams = GroundTruthParams()) -> GroundTruth:
    H, W = render.depth_m.shape
    cloth = (render.geometry_id == CLOTH_ID) & np.isfinite(render.depth_m)
    uv = np.full((H, W, 2), np.nan, np.float32)
    if cloth.any():
        tri = cloth_faces[render.triangle_id[cloth]]
        vuv = material_uv(spec)
        b = render.barycentric[cloth]
        uv[cloth] = ((1 - b[:, :1] - b[:, 1:]) * vuv[tri[:, 0]] + b[:, :1] * vuv[tri[:, 1]]
                     + b[:, 1:] * vuv[tri[:, 2]])
    hem = cloth & (border_distance_m(spec, np.nan_to_num(uv, nan=0.5)) < params.hem_width_m)
    cid = corner_vertex_ids(spec)
    P = cloth_vertices[cid]
    T_cw = np.linalg.inv(T_world_camera)
    pc = P @ T_cw[:3, :3].T + T_cw[:3, 3]
    px = project(pc, K)
    inside = (pc[:, 2] > 0) & (px[:, 0] >= -0.5) & (px[:, 0] <= W - 0.5) & (px[:, 1] >= -0.5) & (px[:, 1] <= H - 0.5)
    seen = renderer.visible_from(T_world_camera[:3, 3], P, tol_m=params.corner_tol_m)
    ridge = ridge_valley_map(render.depth_m, cloth, K[0, 0], params.ridge_sigma_m, params.ridge_min_curvature_per_m)
    return GroundTruth(cloth_mask=cloth, hem_mask=hem, uv=uv, corner_px=px.astype(np.float64),
                       corner_visible=inside & seen, corner_ids=np.arange(len(cid)), ridge_map=ridge)
