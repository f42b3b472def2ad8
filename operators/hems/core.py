"""Hem elements, relational shape description and voting for towel grasp points (paper 000).

Pure numpy / scipy / scikit-learn; no messages, no files.  Everything is in the camera optical
frame (x right, y down, z forward); the relative descriptions are invariant to that choice.

Pipeline for one range image (sections III-V of the paper):

1. :func:`extract_hem_elements` -- pixels far in depth from several neighbours, one 4x4 frame per
   element from a PCA ellipsoid of the upper-side points in a small sphere (sec. III-A, Fig. 4).
2. :func:`posture_vectors` -- relative transforms of hem-element pairs (eq. 2) as 6-D posture
   vectors (alpha x, alpha y, alpha z, phi, theta, psi) (sec. V-A).
3. :func:`cluster_postures` -- k-means to k vectors per image (sec. V-B).
4. :func:`shape_similarity` -- eqs. 7, 9, 10 against every learning sample at once.
5. :func:`vote_grasp_likelihood` -- the matched learning sample's relative grasp transforms
   proposed from every input element (eq. 8) vote for nearby input elements (sec. IV-C).

:class:`HemGraspDetector` chains them and returns a :class:`HemGraspResult`; it never raises on
bad input.

Hem element frame convention (the paper's Fig. 4 axes, named to match the project's grasp pose
convention): x = along the hem line (gripper sliding axis), y = in the ellipsoid's major plane,
perpendicular to the hem, pointing out of the cloth across the boundary (towards the lower side),
z = x cross y = ellipsoid minor axis, pointing away from the camera (approach direction).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from geometry.camera import back_project
from geometry.planes import PlaneRansacParams, ransac_plane

# 8-neighbourhood directions (du, dv), unit steps
_DIRS = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]])


@dataclass
class HemParams:
    """Parameters of extraction, description and voting.

    Choices where the paper is silent are documented per field.
    """

    # --- sec. III-A extraction
    fill_dropouts_px: int = 5
    """Missing pixels with valid pixels in this window take the farthest of them (dropouts on a
    surface become that surface; structured-light shadow bands beside a jump become the far
    side) before the jump test; larger holes stay missing and count as far."""
    median_filter_px: int = 5
    """Median filter of the filled depth against sensor noise and quantisation (0 = off)."""
    support_plane: bool = True
    """Fit the dominant plane (table, bin bottom) by RANSAC and only keep hem pixels higher than
    ``support_margin_m`` above it; a neighbour that is not above it counts as far.  Removes the
    support's own edges and sensor noise on it, and finds the cloth border even where the cloth is
    thinner than ``jump_threshold_m``.  Skipped when no plane holds 20 % of the points."""
    support_margin_m: float = 0.0025
    """Above the 99th percentile of filtered xtion noise on the table at 1.1 m (2.0-2.4 mm) and
    below the height of a flat towel on it (sim: 3-4 mm); the mask is opened and closed 3x3."""
    support_inlier_m: float = 0.005
    neighbour_offset_px: int = 2
    """Depth is compared with the 8 neighbours this many pixels away."""
    jump_threshold_m: float = 0.004
    """A neighbour is 'far' when it is deeper by more than this (or has no data)."""
    min_far_neighbours: int = 3
    """'Several': a pixel is a hem pixel when at least this many of its 8 neighbours are far."""
    sphere_diameter_m: float = 0.012
    """'A dozen millimetre' sphere around each element for the ellipsoid fit."""
    min_sphere_points: int = 6
    element_spacing_m: float = 0.01
    """Hem pixels are thinned greedily (most far neighbours first) so that no two elements are
    closer than this; gives ~100-250 elements for a 0.4 x 0.3 m towel."""
    max_elements: int = 400
    """Hard cap (evenly strided over the voxel order) to bound the pair count."""

    # --- sec. V-A / V-B description
    alpha_per_m: float = 10.0
    """Weight of position against angle in the posture vector: 0.1 m counts like 1 rad."""
    n_clusters: int = 200
    """k of the k-means representation (sec. V-B); 0 = no clustering (the 'original')."""
    max_pairs_for_clustering: int = 6000
    """The ordered pairs are randomly subsampled (seeded) to this many before k-means.  With
    ``kmeans_max_iter`` = 5 this is 0.07 s CPU at k = 1000 instead of 0.69 s (20000 pairs, 20
    iterations); 120 synthetic leave-one-out queries, k = 1000: best 5 / best 3 75.8 / 65.0 %
    against 68.3 / 63.3 % (within query noise; docs/experiments/hems.md)."""
    kmeans_seed: int = 0
    kmeans_max_iter: int = 5
    coarse_clusters: int = 50
    """Size of the coarse descriptor stored per learning sample for the shortlist."""
    match_shortlist: int = 16
    """Samples scored exactly after the coarse pass (0 = score every sample exactly)."""

    # --- sec. IV-C voting
    vote_position_sigma_m: float = 0.015
    vote_angle_sigma_rad: float = 0.5
    vote_exclude_radius_m: float = 0.05
    """Learning elements C_k this close to a grasp point do not vote: their proposals land next to
    the proposing element itself and carry no shape information."""
    vote_pair_consistency: bool = True
    """A proposal counts as sqrt(w_i w_j): both tentative grasp frames must match (see voting)."""
    max_voters: int = 300
    """Learning elements C_k used for voting (evenly strided) to bound N_in x N_k proposals."""

    # --- output
    n_candidates: int = 5
    candidate_separation_m: float = 0.03
    min_elements: int = 4


@dataclass
class HemElements:
    """Hem elements of one range image."""

    frames: np.ndarray          # (N,4,4) T_camera_element
    pixels: np.ndarray          # (N,2) int (u, v)
    sphere_points: np.ndarray   # (N,) int points used in each ellipsoid fit
    hem_pixel_mask: np.ndarray  # (H,W) bool, all hem pixels before thinning

    def __len__(self):
        return len(self.frames)


@dataclass
class HemGraspResult:
    """Output of :meth:`HemGraspDetector.detect`.

    ``likelihood`` is the normalised vote map in [0, 1] (see :func:`vote_grasp_likelihood`).
    ``grasp_poses`` (M<=5,4,4) ranked best first, ``grasp_scores`` their likelihoods,
    ``grasp_element_index`` their rows in ``elements``.
    """

    status: str
    elements: np.ndarray
    element_pixels: np.ndarray
    likelihood: np.ndarray
    element_likelihood: np.ndarray
    grasp_poses: np.ndarray
    grasp_scores: np.ndarray
    grasp_element_index: np.ndarray
    matched_sample_id: str = ""
    similarity: float = 0.0
    timings_s: dict = field(default_factory=dict)
    message: str = ""


# ----------------------------------------------------------------------------- geometry helpers

def _shift(img: np.ndarray, du: int, dv: int, fill) -> np.ndarray:
    """out[v, u] = img[v + dv, u + du], ``fill`` outside the image."""
    H, W = img.shape
    out = np.full_like(img, fill)
    vs = slice(max(0, -dv), min(H, H - dv))
    us = slice(max(0, -du), min(W, W - du))
    vs2 = slice(max(0, dv), min(H, H + dv))
    us2 = slice(max(0, du), min(W, W + du))
    out[vs, us] = img[vs2, us2]
    return out


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotation stacks (..., 3, 3)."""
    c = (np.einsum("...ij,...ij->...", Ra, Rb) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def _quaternions(R: np.ndarray) -> np.ndarray:
    """(n,3,3) rotations -> (n,4) unit quaternions (x, y, z, w)."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(R).as_quat() if len(R) else np.zeros((0, 4))


def _quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (x, y, z, w), broadcasting."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def invert_frames(T: np.ndarray) -> np.ndarray:
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


# ----------------------------------------------------------------------------- sec. III-A

def prepare_depth(depth_m: np.ndarray, params: HemParams) -> np.ndarray:
    """Dropout filling and median filtering before hem extraction (see ``HemParams``)."""
    d = np.asarray(depth_m, dtype=np.float32)
    missing = ~np.isfinite(d)
    if params.fill_dropouts_px > 1 and missing.any():
        far = ndimage.grey_dilation(np.where(missing, -np.inf, d), size=params.fill_dropouts_px)
        d = np.where(missing & np.isfinite(far), far, d).astype(np.float32)
        missing = ~np.isfinite(d)
    if params.median_filter_px > 1:
        m = ndimage.median_filter(np.where(missing, np.inf, d), size=params.median_filter_px)
        d = np.where(missing | ~np.isfinite(m), np.nan, m).astype(np.float32)
    else:
        d = np.where(missing, np.nan, d).astype(np.float32)
    return d


def fit_support_plane(points: np.ndarray, inlier_m: float, iterations: int = 150, sample: int = 3000,
                      seed: int = 0):
    """The support plane (n, d) with n . p + d = 0 and d > 0, so n . p + d is the height above the
    plane on the camera's side: ``geometry.planes.ransac_plane`` (every hypothesis scored on all points,
    always refitted) on a seeded random ``sample`` of ``points`` (M,3) (finite camera-frame points); None when there are
    fewer than 50 points or the best plane holds fewer than 20 % of the sample."""
    if len(points) < 50:
        return None
    rng = np.random.default_rng(seed)
    pts = points[rng.choice(len(points), min(sample, len(points)), replace=False)].astype(np.float64)
    fit = ransac_plane(pts, PlaneRansacParams(distance_m=inlier_m, iterations=iterations, preview_points=None,
                                              min_inlier_fraction=0.2, refit_always=True), rng)
    if fit.status != "ok":
        return None
    return fit.plane[:3], float(fit.plane[3])


def hem_pixels(depth_m: np.ndarray, params: HemParams, above: np.ndarray | None = None):
    """Hem pixels: valid pixels with at least ``min_far_neighbours`` of their 8 neighbours (at
    ``neighbour_offset_px``) deeper by more than ``jump_threshold_m``, without data, or (with
    ``above`` (H,W) bool given) not above the support plane; hem pixels must be ``above``.

    Returns (mask (H,W) bool, far_count (H,W) int, outward (H,W,2) float unit image direction
    towards the far neighbours)."""
    d = depth_m.astype(np.float32)
    valid = np.isfinite(d)
    if above is not None:
        valid &= above
        below = (~above).astype(np.float32)
    s = params.neighbour_offset_px
    count = np.zeros(d.shape, np.int16)
    out = np.zeros(d.shape + (2,), np.float32)
    with np.errstate(invalid="ignore"):
        for du, dv in _DIRS:
            nb = _shift(d, du * s, dv * s, np.inf)   # outside the image: not far
            far = np.isnan(nb) | ((nb - d) > params.jump_threshold_m)
            far &= ~np.isinf(nb)
            if above is not None:
                far |= _shift(below, du * s, dv * s, 0.0) > 0.5
            count += far
            n = np.hypot(du, dv)
            out[far] += np.array([du / n, dv / n], np.float32)
    mask = valid & (count >= params.min_far_neighbours)
    norm = np.linalg.norm(out, axis=-1, keepdims=True)
    out = np.where(norm > 1e-6, out / np.maximum(norm, 1e-6), 0.0)
    mask &= norm[..., 0] > 1e-6
    return mask, count, out


def extract_hem_elements(depth_m: np.ndarray, K: np.ndarray, params: HemParams | None = None) -> HemElements:
    """Hem elements of a range image as 4x4 frames (sec. III-A, Fig. 4).

    The depth is first cleaned by :func:`prepare_depth` (dropout filling, median filter).
    For every hem pixel kept after thinning (``element_spacing_m`` apart), the 3D points in
    a sphere of ``sphere_diameter_m`` around it that lie on the upper side of the boundary (depth
    no more than ``jump_threshold_m / 2`` behind the centre) are fitted with an ellipsoid (PCA of
    their covariance).  The two major axes span the plane; in that plane y is the direction
    across the hem towards the far neighbours (the outward image direction back-projected at the
    centre depth and projected onto the plane), x = y x z lies along the hem, and z (minor axis)
    points away from the camera.  The frame origin is the hem pixel's 3D point.
    """
    p = params or HemParams()
    H, W = depth_m.shape
    empty = HemElements(np.zeros((0, 4, 4)), np.zeros((0, 2), int), np.zeros(0, int), np.zeros((H, W), bool))
    if depth_m.ndim != 2 or not np.isfinite(depth_m).any():
        return empty
    plane, (v0, v1, u0, u1) = None, (0, H, 0, W)
    if p.support_plane:
        P = back_project(np.asarray(depth_m, np.float32), K, organized=True)[0]
        fin = np.isfinite(P[..., 2])
        plane = fit_support_plane(P[fin], p.support_inlier_m)
        if plane is not None:
            v0, v1, u0, u1 = _cloth_window(P, plane, p)
    Kw = np.array(K, dtype=np.float64)
    Kw[0, 2] -= u0
    Kw[1, 2] -= v0
    el = _extract_in_window(np.asarray(depth_m, np.float32)[v0:v1, u0:u1], Kw, p, plane)
    full_mask = np.zeros((H, W), bool)
    full_mask[v0:v1, u0:u1] = el.hem_pixel_mask
    el.hem_pixel_mask = full_mask
    if len(el.pixels):
        el.pixels = el.pixels + np.array([u0, v0])
    return el


def _cloth_window(P: np.ndarray, plane, p: HemParams):
    """Bounding box (v0, v1, u0, u1) of the pixels more than ``support_margin_m`` above the support
    plane (raw depth on every 4th pixel, 3x3 opening there against noise specks), grown by the filters' reach and the
    ellipsoid sphere (24 px); the whole image when nothing is above the plane.  Choice: the
    filters, jump test and fits then run on the towel's window only (640x480 xtion image,
    towel ~300x250 px: extraction 0.27 -> ~0.1 s CPU, docs/experiments/hems.md)."""
    H, W = P.shape[:2]
    s = 4                                     # on every 4th pixel: the opening is 16x cheaper
    with np.errstate(invalid="ignore"):
        above = (P[::s, ::s] @ plane[0] + plane[1]) > p.support_margin_m
    above = ndimage.binary_opening(above, np.ones((3, 3), bool))
    rows, cols = np.nonzero(above.any(axis=1))[0] * s, np.nonzero(above.any(axis=0))[0] * s
    if len(rows) == 0:
        return 0, H, 0, W
    m = 24 + s
    return max(rows[0] - m, 0), min(rows[-1] + m + 1, H), max(cols[0] - m, 0), min(cols[-1] + m + 1, W)


def _extract_in_window(depth_m: np.ndarray, K: np.ndarray, p: HemParams, plane) -> HemElements:
    """:func:`extract_hem_elements` on one window with the support ``plane`` (or None) known."""
    H, W = depth_m.shape
    empty = HemElements(np.zeros((0, 4, 4)), np.zeros((0, 2), int), np.zeros(0, int), np.zeros((H, W), bool))
    depth_m = prepare_depth(depth_m, p)
    P = back_project(depth_m, K, organized=True)[0]
    above = None
    if plane is not None:
        with np.errstate(invalid="ignore"):
            above = (P @ plane[0] + plane[1]) > p.support_margin_m   # height above the plane
            # drop specks of sensor noise above the support, fill pinholes in the cloth
            above = ndimage.binary_closing(ndimage.binary_opening(above, np.ones((3, 3), bool)),
                                           np.ones((3, 3), bool))
    mask, count, outward = hem_pixels(depth_m, p, above)
    empty.hem_pixel_mask = mask
    vs, us = np.nonzero(mask)
    if len(vs) == 0:
        return empty
    pts = P[vs, us].astype(np.float64)
    # thinning: greedy, best first (most far neighbours, then raster order), drop every hem
    # pixel closer than element_spacing_m to an accepted one
    order = np.lexsort((np.arange(len(vs)), -count[vs, us]))
    neighbours = cKDTree(pts).query_ball_point(pts[order], p.element_spacing_m)
    rank = np.empty(len(order), int)
    rank[order] = np.arange(len(order))
    taken = np.zeros(len(order), bool)
    suppressed = np.zeros(len(order), bool)
    for r, nb in enumerate(neighbours):
        if suppressed[r]:
            continue
        taken[r] = True
        suppressed[rank[nb]] = True
    sel = order[taken]
    if len(sel) > p.max_elements:
        sel = sel[np.linspace(0, len(sel) - 1, p.max_elements).astype(int)]
    radius = p.sphere_diameter_m / 2
    frames, pix, npts = [], [], []
    fx = K[0, 0]
    for i in sel:
        v, u = vs[i], us[i]
        c = pts[i]
        r_px = int(np.ceil(radius * fx / c[2])) + 1
        wv, wu = slice(max(v - r_px, 0), v + r_px + 1), slice(max(u - r_px, 0), u + r_px + 1)
        win = P[wv, wu].reshape(-1, 3)
        with np.errstate(invalid="ignore"):
            ok = (np.sum((win - c) ** 2, axis=1) <= radius * radius) & (win[:, 2] <= c[2] + p.jump_threshold_m / 2)
        if above is not None:
            ok &= above[wv, wu].reshape(-1)
        q = win[ok].astype(np.float64)
        if len(q) < p.min_sphere_points:
            continue
        q = q - q.mean(axis=0)
        _, vecs = np.linalg.eigh(q.T @ q)
        z = vecs[:, 0]
        if z @ c < 0:
            z = -z
        du, dv = outward[v, u]
        zc = c[2]
        g = np.array([du / K[0, 0] * zc, dv / K[1, 1] * zc, 0.0])
        y = g - (g @ z) * z
        ny = np.linalg.norm(y)
        if ny < 1e-9:
            continue
        y /= ny
        x = np.cross(y, z)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, c
        frames.append(T)
        pix.append((u, v))
        npts.append(len(q))
    if not frames:
        return empty
    return HemElements(np.array(frames), np.array(pix, int), np.array(npts, int), mask)


# ----------------------------------------------------------------------------- sec. III-B, V-A

def euler_xyz(R: np.ndarray) -> np.ndarray:
    """(phi, theta, psi) with R = Rz(psi) Ry(theta) Rx(phi) (roll-pitch-yaw), for (...,3,3)."""
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def posture_vectors(frames: np.ndarray, alpha_per_m: float, max_pairs: int | None = None,
                    seed: int = 0) -> np.ndarray:
    """6-D posture vectors x' = (alpha x, alpha y, alpha z, phi, theta, psi) of iT_j = (oT_i)^-1 oT_j
    (eq. 2) for all ordered pairs i != j (sec. V-A).  Ordered pairs are used so the description
    does not depend on element order.  If ``max_pairs`` is given and smaller than N(N-1), a seeded
    random subset of pairs is used.  Returns (P,6) float32."""
    n = len(frames)
    if n < 2:
        return np.zeros((0, 6), np.float32)
    total = n * (n - 1)
    if max_pairs is not None and total > max_pairs:
        rng = np.random.default_rng(seed)
        flat = rng.choice(total, size=max_pairs, replace=False)
        i = flat // (n - 1)
        j = flat % (n - 1)
        j = j + (j >= i)
    else:
        i, j = np.nonzero(~np.eye(n, dtype=bool))
    Ri, ti = frames[i, :3, :3], frames[i, :3, 3]
    Rj, tj = frames[j, :3, :3], frames[j, :3, 3]
    Rit = np.swapaxes(Ri, -1, -2)
    t = np.einsum("pij,pj->pi", Rit, tj - ti)
    R = Rit @ Rj
    return np.concatenate([alpha_per_m * t, euler_xyz(R)], axis=1).astype(np.float32)


def cluster_postures(vectors: np.ndarray, k: int, seed: int = 0, max_iter: int = 30) -> np.ndarray:
    """k-means (scikit-learn Lloyd, seeded, initialised with k random vectors -- k-means++ init
    costs 10x more at k = 1000 -- at most ``max_iter`` iterations) of posture vectors to k
    centres (sec. V-B).  Fewer vectors than k: the vectors themselves, repeated cyclically to k rows
    (repeats do not change eq. 9).  k = 0 returns the vectors unchanged."""
    if k <= 0 or len(vectors) == 0:
        return vectors.astype(np.float32)
    if len(vectors) <= k:
        reps = np.resize(np.arange(len(vectors)), k)
        return vectors[reps].astype(np.float32)
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    km = KMeans(n_clusters=k, init="random", n_init=1, max_iter=max_iter, random_state=seed, algorithm="lloyd")
    with threadpool_limits(1):   # OpenMP spin-waiting makes small fits 10x slower on a busy machine
        km.fit(vectors)
    return km.cluster_centers_.astype(np.float32)


def describe_shape(frames: np.ndarray, params: HemParams) -> np.ndarray:
    """Global shape information of one image: posture vectors, clustered to ``n_clusters``."""
    vecs = posture_vectors(frames, params.alpha_per_m, params.max_pairs_for_clustering if params.n_clusters > 0 else None,
                           seed=params.kmeans_seed)
    return cluster_postures(vecs, params.n_clusters, params.kmeans_seed, params.kmeans_max_iter)


# ----------------------------------------------------------------------------- sec. IV-B, V-A

def unit_rows(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return (x / np.maximum(n, 1e-12)).astype(np.float32)


def shape_similarity(query: np.ndarray, samples, workers: int = 2) -> np.ndarray:
    """Similarity of one image to every learning sample, eqs. 7, 9, 10:

        S_n = (1/A) sum_a max_b  x_a . nx_b / (|x_a| |nx_b|)

    ``query`` (A,6); ``samples`` (S,B,6) (the clustered database) or a list of (B_n,6) arrays.
    Dividing by A (not in the paper) keeps S in [-1, 1] and leaves the argmax unchanged.
    Vectors must be pre-normalised with :func:`unit_rows`.  One (B,6)x(6,A) product per sample,
    BLAS limited to one thread, ``workers`` Python threads over the samples.
    """
    if len(query) == 0 or len(samples) == 0:
        return np.zeros(len(samples), np.float32)
    qt = np.ascontiguousarray(np.asarray(query, dtype=np.float32).T)

    def run(n):
        b = samples[n]
        return float((b @ qt).max(axis=0).mean()) if len(b) else -1.0
    try:
        from threadpoolctl import threadpool_limits
        ctx = threadpool_limits(1, user_api="blas")
    except ImportError:  # pragma: no cover
        import contextlib
        ctx = contextlib.nullcontext()
    with ctx:
        if workers > 1 and len(samples) >= 64:
            with ThreadPoolExecutor(workers) as ex:
                out = list(ex.map(run, range(len(samples))))
        else:
            out = [run(n) for n in range(len(samples))]
    return np.array(out, np.float32)


def coarse_descriptor(descriptor: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """The k-means centres of a sample's descriptor clustered again to ``k`` (for the shortlist)."""
    return unit_rows(cluster_postures(descriptor, k, seed))


def match_sample(query: np.ndarray, descriptors: np.ndarray, coarse: np.ndarray | None,
                 shortlist: int, exclude: int | None = None):
    """Most similar learning sample by eq. 9: ``(index, similarity)``; (-1, nan) if none.

    Choice (measured in evaluate.py as ``shortlist_recall``): with ``coarse`` descriptors and
    ``shortlist > 0``, eq. 9 is first evaluated against every sample's coarse descriptor
    (~50 vectors), then exactly against the ``shortlist`` best; this is ~10x cheaper at
    k = 1000 and returns the exact argmax whenever it is in the shortlist."""
    S = len(descriptors)
    valid = np.ones(S, bool)
    if exclude is not None and 0 <= exclude < S:
        valid[exclude] = False
    cand = np.nonzero(valid)[0]
    if len(cand) == 0:
        return -1, float("nan")
    if coarse is not None and 0 < shortlist < len(cand):
        cs = shape_similarity(query, coarse[cand])
        cand = cand[np.argsort(-cs, kind="stable")[:shortlist]]
    sims = shape_similarity(query, descriptors[cand])
    i = int(np.argmax(sims))
    return int(cand[i]), float(sims[i])


# ----------------------------------------------------------------------------- sec. IV-C

def relative_grasp_transforms(frames: np.ndarray, grasp_index, exclude_radius_m: float,
                              max_voters: int) -> np.ndarray:
    """For every learning element C_k not within ``exclude_radius_m`` of a grasp point:
    (kT_i, kT_j) = ((oT_k)^-1 oT_i, (oT_k)^-1 oT_j) (Fig. 6, eq. 2).  Returns (M,2,4,4)."""
    gi = np.asarray(grasp_index, int)
    pos = frames[:, :3, 3]
    d = np.linalg.norm(pos[:, None, :] - pos[gi][None], axis=2).min(axis=1)
    keep = np.nonzero(d > exclude_radius_m)[0]
    if len(keep) > max_voters:
        keep = keep[np.linspace(0, len(keep) - 1, max_voters).astype(int)]
    inv = invert_frames(frames[keep])
    return inv[:, None] @ frames[gi][None]


def vote_grasp_likelihood(frames: np.ndarray, relative: np.ndarray, params: HemParams):
    """Voting of sec. IV-C (eq. 8) with a normalisation that makes the value a fraction.

    Every input element C_l, taken as each learning element C_k, proposes the tentative grasp
    frames oT^_i = oT_l kT_i and oT^_j = oT_l kT_j.  A tentative frame matches the input element m
    nearest to it (within 3 sigma_p) with w = exp(-d^2 / 2 sigma_p^2 - angle^2 / 2 sigma_a^2)
    (position distance d, geodesic angle between the frames).

    Choices (the paper gives none), measured in tests and evaluate.py:

    * a proposal counts only as much as *both* of its tentative frames match: its weight is
      sqrt(w_i w_j), credited to both matched elements.  A true correspondence predicts both grasp
      points; a chance alignment rarely hits twice, so clutter drops from p to about p^2;
    * each C_l supports an element m at most once (the max over its proposals k), and the
      support is averaged over the other input elements:

          L(m) = 1/(N-1) sum_{l != m} max_{k, g} sqrt(w_i w_j) [m is matched by oT^_g]   in [0, 1]

      i.e. the fraction of the input's hem elements that agree m is a grasp point of the matched
      learning shape.  A crumpled towel without visible corners stays low everywhere.

    ``params.vote_pair_consistency = False`` uses w_g alone (the plain vote).  Returns (N,).
    """
    n = len(frames)
    if n < 2 or len(relative) == 0:
        return np.zeros(n)
    M = len(relative)
    # positions of the tentative frames only (N*M*2 x 3); rotations below only for the hits
    Rl, tl = frames[:, :3, :3], frames[:, :3, 3]
    Rk, tk = relative[..., :3, :3], relative[..., :3, 3]               # (M, 2, 3, 3), (M, 2, 3)
    pos = (np.swapaxes(Rl @ tk.reshape(-1, 3).T, 1, 2) + tl[:, None]).reshape(-1, 3)
    tree = cKDTree(tl)
    r = 3.0 * params.vote_position_sigma_m
    knn = min(4, n)
    dist, idx = tree.query(pos, k=knn, distance_upper_bound=r)
    dist = dist.reshape(len(pos), knn)
    idx = idx.reshape(len(pos), knn)
    w = np.zeros((len(pos), knn))
    hit = np.isfinite(dist)
    hp, hc = np.nonzero(hit)
    # geodesic angle between the tentative frame R_l kR_g and R_m, with unit quaternions:
    # 2 acos |q_m . (q_l q_g)| (4 products per hit instead of a 3x3 matrix product)
    q_el = _quaternions(Rl)
    q_prop = _quaternion_product(q_el[:, None], _quaternions(Rk.reshape(-1, 3, 3))[None]).reshape(-1, 4)
    dot = np.abs(np.einsum("hi,hi->h", q_prop[hp], q_el[idx[hp, hc]]))
    ang = 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    w[hp, hc] = np.exp(-dist[hp, hc] ** 2 / (2 * params.vote_position_sigma_m ** 2)
                       - ang ** 2 / (2 * params.vote_angle_sigma_rad ** 2))
    best = np.argmax(w, axis=1)
    bw = w[np.arange(len(pos)), best].reshape(n, M, 2)
    bm = np.where(hit[np.arange(len(pos)), best], idx[np.arange(len(pos)), best], 0).reshape(n, M, 2)
    if params.vote_pair_consistency:
        pw = np.sqrt(bw[..., 0] * bw[..., 1])
        bw = np.stack([pw, pw], axis=-1)
    l = np.broadcast_to(np.arange(n)[:, None, None], bm.shape).ravel()
    m = bm.ravel()
    wv = bw.ravel()
    keep = (wv > 0) & (l != m)
    support = np.zeros((n, n))
    np.maximum.at(support, (l[keep], m[keep]), wv[keep])
    return support.sum(axis=0) / (n - 1)


def likelihood_image(shape, pixels: np.ndarray, values: np.ndarray, radius_px: int) -> np.ndarray:
    """Splat element likelihoods into an image (max over discs of ``radius_px``): each element
    writes its disc directly (a few hundred discs of ~30 px instead of dilating the whole image)."""
    img = np.zeros(shape, np.float32)
    if len(pixels):
        yy, xx = np.mgrid[-radius_px:radius_px + 1, -radius_px:radius_px + 1]
        disc = (xx ** 2 + yy ** 2) <= radius_px ** 2
        du, dv = xx[disc], yy[disc]
        u = (pixels[:, 0, None] + du[None]).ravel()
        v = (pixels[:, 1, None] + dv[None]).ravel()
        val = np.repeat(values.astype(np.float32), len(du))
        ok = (u >= 0) & (u < shape[1]) & (v >= 0) & (v < shape[0])
        np.maximum.at(img, (v[ok], u[ok]), val[ok])
    return img


def select_candidates(frames: np.ndarray, scores: np.ndarray, n: int, separation_m: float) -> np.ndarray:
    """Indices of the n best elements, greedily suppressing any closer than ``separation_m`` to
    an already chosen one (ranked best first)."""
    order = np.argsort(-scores, kind="stable")
    chosen = []
    pos = frames[:, :3, 3]
    for i in order:
        if scores[i] <= 0:
            break
        if all(np.linalg.norm(pos[i] - pos[j]) >= separation_m for j in chosen):
            chosen.append(i)
            if len(chosen) == n:
                break
    return np.array(chosen, int)


# ----------------------------------------------------------------------------- detector

@dataclass
class Database:
    """Learning data in memory (see ``operators.hems.database`` for training and the file format).

    ``descriptors`` (S,k,6) unit-normalised clustered posture vectors; ``elements`` (E,4,4) all
    samples' hem elements concatenated, ``element_offsets`` (S+1,) CSR offsets into it;
    ``grasp_index`` (S,2) indices (local to the sample) of the two grasp elements.
    """

    sample_ids: np.ndarray
    descriptors: np.ndarray
    elements: np.ndarray
    element_offsets: np.ndarray
    grasp_index: np.ndarray
    params: HemParams = field(default_factory=HemParams)
    grasp_corner_ids: np.ndarray | None = None
    coarse_descriptors: np.ndarray | None = None

    def __len__(self):
        return len(self.sample_ids)

    def sample_elements(self, n: int) -> np.ndarray:
        return self.elements[self.element_offsets[n]:self.element_offsets[n + 1]]

    def subset(self, keep) -> "Database":
        keep = np.asarray(keep, int)
        counts = np.diff(self.element_offsets)[keep]
        offs = np.concatenate([[0], np.cumsum(counts)])
        elems = [self.sample_elements(n) for n in keep]
        return Database(self.sample_ids[keep], self.descriptors[keep],
                        np.concatenate(elems) if elems else np.zeros((0, 4, 4)),
                        offs, self.grasp_index[keep], self.params,
                        None if self.grasp_corner_ids is None else self.grasp_corner_ids[keep],
                        None if self.coarse_descriptors is None else self.coarse_descriptors[keep])


def _empty_result(status, shape, elements=None, message="", timings=None):
    frames = np.zeros((0, 4, 4)) if elements is None else elements.frames
    pixels = np.zeros((0, 2), int) if elements is None else elements.pixels
    return HemGraspResult(status=status, elements=frames, element_pixels=pixels,
                          likelihood=np.zeros(shape, np.float32), element_likelihood=np.zeros(len(frames)),
                          grasp_poses=np.zeros((0, 4, 4)), grasp_scores=np.zeros(0),
                          grasp_element_index=np.zeros(0, int), timings_s=timings or {}, message=message)


class HemGraspDetector:
    """Grasp points of a towel from one range image, against a learning database."""

    def __init__(self, database: Database | None, params: HemParams | None = None):
        self.params = params or (database.params if database is not None else HemParams())
        self.database = database
        self._relative_cache: dict[int, np.ndarray] = {}

    def relative_for(self, n: int) -> np.ndarray:
        if n not in self._relative_cache:
            db, p = self.database, self.params
            self._relative_cache[n] = relative_grasp_transforms(
                db.sample_elements(n), db.grasp_index[n], p.vote_exclude_radius_m, p.max_voters)
        return self._relative_cache[n]

    def detect(self, depth_m, K, descriptor: np.ndarray | None = None,
               elements: HemElements | None = None, exclude_sample: int | None = None) -> HemGraspResult:
        """Run the whole chain.  ``descriptor``/``elements`` may be passed precomputed (evaluation),
        ``exclude_sample`` leaves one database row out (leave-one-out)."""
        p = self.params
        t0 = time.perf_counter()
        try:
            depth = np.asarray(depth_m, dtype=np.float32)
            K = np.asarray(K, dtype=np.float64)
            shape = depth.shape if depth.ndim == 2 else (0, 0)
            if depth.ndim != 2 or K.shape != (3, 3):
                return _empty_result("no_hem_elements", shape, message="depth must be (H,W), K (3,3)")
            if elements is None:
                elements = extract_hem_elements(depth, K, p)
        except Exception as exc:  # never raise on bad input
            return _empty_result("no_hem_elements", (0, 0), message=f"extraction failed: {exc}")
        t1 = time.perf_counter()
        timings = {"extract_s": t1 - t0}
        if len(elements) == 0:
            return _empty_result("no_hem_elements", shape, elements, "no hem pixels", timings)
        if len(elements) < p.min_elements:
            return _empty_result("too_few_hem_elements", shape, elements, f"{len(elements)} hem elements", timings)
        if descriptor is None:
            descriptor = unit_rows(describe_shape(elements.frames, p))
        t2 = time.perf_counter()
        timings["describe_s"] = t2 - t1
        db = self.database
        if db is None or len(db) == 0 or (exclude_sample is not None and len(db) == 1):
            res = _empty_result("empty_database", shape, elements, "no learning data", timings)
            return res
        best, similarity = match_sample(descriptor, db.descriptors, db.coarse_descriptors,
                                        p.match_shortlist, exclude_sample)
        t3 = time.perf_counter()
        timings["match_s"] = t3 - t2
        L = vote_grasp_likelihood(elements.frames, self.relative_for(best), p)
        cand = select_candidates(elements.frames, L, p.n_candidates, p.candidate_separation_m)
        t4 = time.perf_counter()
        timings["vote_s"] = t4 - t3
        fx = K[0, 0]
        zmed = float(np.median(elements.frames[:, 2, 3]))
        radius_px = max(1, int(round(p.element_spacing_m / 2 * fx / max(zmed, 1e-3))))
        img = likelihood_image(shape, elements.pixels, L, radius_px)
        timings["total_s"] = time.perf_counter() - t0
        return HemGraspResult(status="ok", elements=elements.frames, element_pixels=elements.pixels,
                              likelihood=img, element_likelihood=L,
                              grasp_poses=elements.frames[cand], grasp_scores=L[cand],
                              grasp_element_index=cand, matched_sample_id=str(db.sample_ids[best]),
                              similarity=similarity, timings_s=timings)
