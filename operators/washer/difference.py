"""The difference map P_D between the scene P_S and the aligned model P_Ô (paper 001 sec. IV-B).

The reference plane is the machine's front face of P_Ô (``model.WasherModel.plane`` moved by the
registration result). Each scene point is matched with a model point, both point-to-plane distances are
computed, and their difference is stored in P_D; P_D is segmented by a user threshold
(``min_difference_m``); when no point passes, there is no misplaced cloth.

Choices (the paper does not say how points are matched):

- matching is along the line of sight: P_Ô is projected into the depth image with a z-buffer (nearest
  model point per pixel), holes between the 5 mm model points are closed by a ``fill_px`` x ``fill_px``
  minimum filter, and each scene pixel is matched with the model point on its pixel. Nearest-neighbour
  matching in 3D (a KD-tree on P_Ô) compares a cloth point lying across the door opening with the rim a
  few cm away (plane distances almost equal: the cloth is missed) and a point of the drum wall with the
  front face; along the line of sight the cloth is compared with the drum behind it. The minimum filter
  makes the model nearer at depth edges, which can only lower differences there (no false cloth);
- the difference is signed, scene minus model along the plane normal (toward the camera): something in
  front of the machine's surface is positive. Only positive differences are misplaced cloth;
- ToF depth noise (1 % of the range, ~7 mm at 0.7 m) is of the order of a towel hanging against the
  front, so the difference image is median filtered over ``median_px`` x ``median_px`` pixels before the
  threshold. Cloth hanging against the front stands off it by only 3-15 mm in the simulator (the
  difference of its lower 25 % of pixels is under 10-15 mm in 4 of 6 scenes), so a single threshold
  either misses it or lets noise through: the segmentation is a hysteresis threshold, pixels above
  ``grow_difference_m`` joined into the connected regions (8-neighbour) that contain a pixel above the
  user threshold ``min_difference_m``; regions smaller than ``min_region_px`` pixels are dropped;
- scene pixels with no model point (beyond the model's floor patch, background) are not judged;
- pixels without depth (ToF drop-outs, flying-pixel rejection at depth jumps) next to the segmented
  region (8-neighbour) join the mask image, not P_D (they have no point): in the simulator 2-6 % of the
  cloth's pixels have no depth and were the larger part of the missed cloth pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from geometry.camera import pixel_rays, project

STATUSES = ("ok", "no_misplaced_cloth", "no_overlap")


@dataclass
class DifferenceParams:
    min_difference_m: float = 0.02
    grow_difference_m: float = 0.004
    fill_px: int = 3
    median_px: int = 5
    min_region_px: int = 30
    min_points: int = 30


@dataclass
class DifferenceResult:
    status: str
    detail: str
    difference_m: np.ndarray            # (H, W) float32 difference map, NaN where not judged
    mask: np.ndarray                    # (H, W) bool, segmented P_D (misplaced cloth)
    points: np.ndarray                  # (M, 3) camera-frame points of the segmented P_D
    point_difference_m: np.ndarray      # (M,) their differences
    plane: np.ndarray                   # (4,) reference plane in the camera frame, n toward the camera
    judged_px: int = 0
    interior_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # >= 2 px inside the region

    @property
    def found(self) -> bool:
        return self.status == "ok"


def transform_plane(plane: np.ndarray, T_b_a: np.ndarray) -> np.ndarray:
    """A plane n.x + d = 0 given in frame a, expressed in frame b (``T_b_a`` maps a-points to b)."""
    n = T_b_a[:3, :3] @ plane[:3]
    return np.r_[n, plane[3] - n @ T_b_a[:3, 3]]


def model_depth(points_camera: np.ndarray, K: np.ndarray, shape: tuple[int, int], fill_px: int) -> np.ndarray:
    """Z-buffer of camera-frame points on the image grid (nearest z per pixel, NaN = none), hole-filled by a
    ``fill_px`` minimum filter."""
    h, w = shape
    p = points_camera[points_camera[:, 2] > 1e-3]
    u, v = np.rint(project(p, K)).astype(np.int64).T
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    zbuf = np.full(h * w, np.inf)
    np.minimum.at(zbuf, v[ok] * w + u[ok], p[ok, 2])
    zbuf = zbuf.reshape(h, w)
    if fill_px > 1:
        zbuf = ndimage.minimum_filter(zbuf, size=fill_px, mode="nearest")
    return np.where(np.isfinite(zbuf), zbuf, np.nan)


def difference_map(depth_m: np.ndarray, K: np.ndarray, T_camera_washer: np.ndarray, model_points: np.ndarray,
                   plane_washer: np.ndarray, p: DifferenceParams = DifferenceParams()) -> DifferenceResult:
    """P_D of a depth image (H, W float32 metres, NaN = no data) against the model (washer-frame points and
    front plane) posed by ``T_camera_washer``; see the module docstring."""
    depth = np.asarray(depth_m, dtype=np.float64)
    h, w = depth.shape
    plane = transform_plane(np.asarray(plane_washer, np.float64), T_camera_washer)
    plane = plane / np.linalg.norm(plane[:3])
    P = np.asarray(model_points, np.float64) @ T_camera_washer[:3, :3].T + T_camera_washer[:3, 3]
    z_model = model_depth(P, K, (h, w), p.fill_px)
    ray = pixel_rays(K, w, h)
    n_dot_ray = ray @ plane[:3]
    # point-to-plane distances of the scene point and the model point on the same pixel (same ray)
    d_scene = depth * n_dot_ray + plane[3]
    d_model = z_model * n_dot_ray + plane[3]
    diff = d_scene - d_model
    judged = np.isfinite(diff)
    if p.median_px > 1 and judged.any():
        filled = np.where(judged, diff, 0.0)
        med = ndimage.median_filter(filled, size=p.median_px, mode="nearest")
        # median over valid pixels only would be exact; zeros in the holes bias toward "no difference"
        diff = np.where(judged, med, np.nan)
    diff = diff.astype(np.float32)
    dz = np.nan_to_num(diff, nan=-1.0)
    strong = judged & (dz > p.min_difference_m)
    mask = strong
    if strong.any():
        weak = judged & (dz > min(p.grow_difference_m, p.min_difference_m))
        lab, n = ndimage.label(weak, structure=np.ones((3, 3)))
        sizes = np.bincount(lab.ravel(), minlength=n + 1)
        keep = np.zeros(n + 1, bool)
        keep[np.unique(lab[strong])] = True
        keep &= sizes >= p.min_region_px
        keep[0] = False
        mask = keep[lab]
    n_judged = int(judged.sum())
    pts = (ray[mask] * depth[mask, None]).astype(np.float64)
    pd = diff[mask].astype(np.float64)
    inner = ndimage.binary_erosion(mask, structure=np.ones((5, 5))) & np.isfinite(depth)
    interior = (ray[inner] * depth[inner, None]).astype(np.float64)
    if mask.any():
        mask = mask | (~np.isfinite(depth) & ndimage.binary_dilation(mask, structure=np.ones((3, 3))))
    res = DifferenceResult("ok", "", diff, mask, pts, pd, plane, n_judged, interior)
    if n_judged == 0:
        res.status, res.detail = "no_overlap", "no scene pixel has a model point on its line of sight"
    elif len(pts) < p.min_points:
        res.status = "no_misplaced_cloth"
        res.detail = f"{len(pts)} of {n_judged} pixels differ by more than {p.min_difference_m * 100:.1f} cm"
    else:
        res.detail = f"{len(pts)} of {n_judged} pixels differ by more than {p.min_difference_m * 100:.1f} cm"
    return res
