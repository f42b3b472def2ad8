"""Step 2 of paper 001 sec. III (Fig. 2): the entropy (wrinkledness) map on the projected cloud.

Paper 001 takes the map from its reference [3] (Caporali & Palli, ETFA 2020) and gives no formulas:
the "entropy map is built utilizing the knowledge embedded into the convexity, curvature and combined
(depth + edges) maps". The formulas below are our choice:

* The segmented cloud is projected on the reference (bin bottom) plane and rasterised on a square grid
  of ``voxel_resolution_m`` cells: per-cell mean height ``h`` above the plane (the "projected" map the
  supervoxels of sec. III-A run on). Holes are filled from the nearest data cell, then ``h`` is smoothed
  by normalised Gaussian convolution (sigma ``smoothing_m``).
* Wrinkledness ``W`` = Shannon entropy of the distribution of surface-normal orientations in a square
  window of side ``entropy_window_m``, after Ramisa et al., "Using depth and appearance features for
  informed robot grasping of highly wrinkled clothes", ICRA 2012 (the wrinkledness measure that [3]
  builds on). Normals are binned by inclination from the plane normal (rings with edges
  ``inclination_edges_rad``) and azimuth (``azimuth_bins`` sectors); the first ring (near-flat) is a
  single bin so a flat but noisy patch scores zero. ``W`` is normalised by ``log(n_bins)`` to [0, 1].
* Convexity ``C`` = clip((h - max(h(x + r e), h(x - r e))) / convexity_scale_m, 0, 1), with e the
  direction of the most negative principal curvature (Hessian of ``h``) and r = ``convexity_offset_m``:
  the cell is above *both* sides, as a ridge the fingers can straddle is (paper 001 sec. II) and a
  step (the border of a flat stack of cloth) is not. Measured: a one-sided version
  (h - box mean) made paths follow cloth borders on simulated towels.
* Curvature ``K`` = 1 - exp(-k / curvature_scale_per_m) with k = |lambda|_max of the Hessian of ``h``
  (small-slope approximation of the largest principal curvature).
* Combined depth + edges ``D`` = (h / h_99) * (1 - edge), edge = 3x3 height range > ``edge_jump_m``
  (occlusion / fold / cut-cloth boundaries, dilated by ``edge_dilation_m``): high cloth is preferred,
  jumps are avoided.
* Entropy map ``E = W * C * (K + D) / 2 * (1 - edge)``: wrinkled neighbourhood, on a crest, curved or
  high, and not on a cliff (a cliff scores high on W, C and K but cannot be pinched); also zero within
  ``border_clearance_m`` of unobserved space (the walls, the image border: the fingers need room, and
  the maps are truncated there); the *segmented* map keeps ``E >= entropy_threshold`` and
  sets the rest to zero (nodes of sec. III-A are built only on the non-zero cells).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass
class EntropyParams:
    voxel_resolution_m: float = 0.005          # grid cell of the projected map (also the supervoxel voxel)
    smoothing_m: float = 0.006                 # Gaussian sigma on the height map
    entropy_window_m: float = 0.035
    inclination_edges_rad: tuple[float, ...] = (np.deg2rad(12.0), np.deg2rad(25.0), np.deg2rad(40.0),
                                                np.deg2rad(60.0))
    azimuth_bins: int = 8
    convexity_offset_m: float = 0.025
    convexity_scale_m: float = 0.01
    curvature_scale_per_m: float = 40.0
    edge_jump_m: float = 0.025
    edge_dilation_m: float = 0.01
    border_clearance_m: float = 0.02
    entropy_threshold: float = 0.12


@dataclass
class ProjectedMap:
    """The projected grid: plane frame (origin, e1, e2, n), cell indices of the input points, maps."""

    origin: np.ndarray            # (3,) on the plane, camera frame
    axes: np.ndarray              # (3,3) rows e1, e2, n (n = plane normal towards the camera)
    lower_uv_m: np.ndarray        # (2,) grid corner in plane coordinates
    resolution_m: float
    point_cell: np.ndarray        # (N,) flat cell index of each input point
    height_m: np.ndarray          # (Gu,Gv) smoothed, hole-filled height above the plane
    valid: np.ndarray             # (Gu,Gv) bool: cell has data nearby
    wrinkledness: np.ndarray
    convexity: np.ndarray
    curvature: np.ndarray
    depth_edges: np.ndarray
    entropy: np.ndarray           # E (zero outside valid)
    segmented: np.ndarray         # E thresholded
    height_raw_m: np.ndarray | None = None   # (Gu,Gv) cell means, hole-filled, not smoothed

    def to_camera(self, uvh: np.ndarray) -> np.ndarray:
        """Plane coordinates (u, v, h) -> camera-frame points."""
        return self.origin + np.asarray(uvh) @ self.axes


def plane_axes(plane: np.ndarray, axis_hint: np.ndarray | None) -> np.ndarray:
    """Rows e1, e2, n: an orthonormal basis with n the plane normal and e1 along ``axis_hint``."""
    n = plane[:3] / np.linalg.norm(plane[:3])
    hint = np.array([1.0, 0.0, 0.0]) if axis_hint is None else np.asarray(axis_hint, float)
    e1 = hint - (hint @ n) * n
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([0.0, 1.0, 0.0]) - n[1] * n
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(n, e1), n])


def normal_orientation_entropy(height_m, valid, resolution_m, p: EntropyParams) -> np.ndarray:
    """Ramisa et al. (2012) wrinkledness: local entropy of the normal-orientation histogram, in [0, 1]."""
    gu, gv = np.gradient(height_m, resolution_m)
    incl = np.arctan(np.hypot(gu, gv))
    az = np.arctan2(gv, gu)
    ring = np.searchsorted(np.asarray(p.inclination_edges_rad), incl)          # 0 = flat cap
    sector = np.minimum(((az + np.pi) / (2 * np.pi) * p.azimuth_bins).astype(np.int64), p.azimuth_bins - 1)
    label = np.where(ring == 0, 0, 1 + (ring - 1) * p.azimuth_bins + sector)
    n_bins = 1 + len(p.inclination_edges_rad) * p.azimuth_bins
    size = max(3, int(round(p.entropy_window_m / resolution_m)) | 1)
    vf = valid.astype(np.float32)
    norm = ndimage.uniform_filter(vf, size, mode="constant")
    # all occupied bins' indicator maps at once: (bins, Gu, Gv), box-filtered along the grid axes only
    # (the same separable 1-D passes uniform_filter makes per map)
    bins = np.unique(label[valid])
    onehot = vf[None] * (label[None] == bins[:, None, None])
    for axis in (1, 2):
        onehot = ndimage.uniform_filter1d(onehot, size, axis=axis, mode="constant")
    pb = onehot / np.maximum(norm, 1e-6)
    terms = np.where(pb > 1e-6, pb * np.log(np.maximum(pb, 1e-12)), 0.0).astype(np.float32)
    H = np.zeros(height_m.shape, np.float32)
    for t in terms:          # accumulated in the same order as one map at a time
        H -= t
    return np.where(valid, H / np.log(n_bins), 0.0).astype(np.float32)


def cell_means(points_uvh: np.ndarray, lower_uv_m: np.ndarray, resolution_m: float,
               shape: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Per cell of a projected grid (``lower_uv_m``, ``resolution_m``, ``shape``): the mean height of the
    points (N,3 plane coordinates u, v, h; NaN where no point falls) and the point count."""
    pts = np.asarray(points_uvh, dtype=np.float64).reshape(-1, 3)
    ij = np.floor((pts[:, :2] - lower_uv_m) / resolution_m).astype(np.int64)
    m = np.all((ij >= 0) & (ij < np.array(shape)), axis=1) & np.isfinite(pts[:, 2])
    flat = ij[m, 0] * shape[1] + ij[m, 1]
    count = np.bincount(flat, minlength=shape[0] * shape[1]).reshape(shape)
    total = np.bincount(flat, weights=pts[m, 2], minlength=shape[0] * shape[1]).reshape(shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan), count


def projected_entropy_map(points: np.ndarray, plane: np.ndarray, p: EntropyParams,
                          axis_hint: np.ndarray | None = None) -> ProjectedMap:
    """Rasterise ``points`` (N,3, camera frame) on ``plane`` and compute W, C, K, D and E."""
    axes = plane_axes(plane, axis_hint)
    c = points.mean(axis=0)
    origin = c - (axes[2] @ c + plane[3] / np.linalg.norm(plane[:3])) * axes[2]
    rel = points - origin
    uvh = np.stack([rel @ axes[0], rel @ axes[1], rel @ axes[2]], axis=1)   # mat-vec: cheaper than (N,3)x(3,3)
    res = p.voxel_resolution_m
    lower = uvh[:, :2].min(axis=0) - 2 * res
    ij = np.floor((uvh[:, :2] - lower) / res).astype(np.int64)
    shape = tuple(ij.max(axis=0) + 3)
    flat = ij[:, 0] * shape[1] + ij[:, 1]          # each point's cell (``ProjectedMap.point_cell``)
    mean, count = cell_means(uvh, lower, res, shape)
    occ = count > 0
    h_raw = np.where(occ, mean, 0.0)
    # fill holes from the nearest data cell, then normalised Gaussian smoothing
    idx = ndimage.distance_transform_edt(~occ, return_distances=False, return_indices=True)
    h_fill = h_raw[idx[0], idx[1]]
    sigma = p.smoothing_m / res
    w = ndimage.gaussian_filter(occ.astype(np.float64), sigma, mode="constant")
    valid = w > 0.2
    h = ndimage.gaussian_filter(h_fill * occ, sigma, mode="constant") / np.maximum(w, 1e-6)
    h = np.where(valid, h, h_fill)

    W = normal_orientation_entropy(h, valid, res, p)
    gu, gv = np.gradient(h, res)
    huu, huv = np.gradient(gu, res)
    _, hvv = np.gradient(gv, res)
    k = np.abs(0.5 * (huu + hvv)) + np.sqrt((0.5 * (huu - hvv)) ** 2 + huv ** 2)
    # two-sided convexity across the direction of the most negative principal curvature
    theta = 0.5 * np.arctan2(2.0 * huv, huu - hvv) + 0.5 * np.pi
    off = p.convexity_offset_m / res
    iu, iv = np.indices(h.shape, dtype=np.float64)
    du, dv = off * np.cos(theta), off * np.sin(theta)
    h_a = ndimage.map_coordinates(h, [iu + du, iv + dv], order=1, mode="nearest")
    h_b = ndimage.map_coordinates(h, [iu - du, iv - dv], order=1, mode="nearest")
    C = np.clip((h - np.maximum(h_a, h_b)) / p.convexity_scale_m, 0.0, 1.0)
    K = 1.0 - np.exp(-k / p.curvature_scale_per_m)
    h_range = ndimage.maximum_filter(h_fill, 3) - ndimage.minimum_filter(h_fill, 3)
    edge = ndimage.binary_dilation(h_range > p.edge_jump_m, iterations=max(1, int(round(p.edge_dilation_m / res))))
    h_top = max(float(np.percentile(h[valid], 99)), 1e-3) if valid.any() else 1.0
    D = np.clip(h / h_top, 0.0, 1.0) * (~edge)
    clear = ndimage.distance_transform_edt(valid) * res >= p.border_clearance_m
    E = np.where(valid & ~edge & clear, W * C * (K + D) / 2.0, 0.0).astype(np.float32)
    S = np.where(E >= p.entropy_threshold, E, 0.0).astype(np.float32)
    return ProjectedMap(origin, axes, lower, res, flat, h, valid, W, C.astype(np.float32),
                        K.astype(np.float32), D.astype(np.float32), E, S, h_fill)
