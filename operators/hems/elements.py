"""Extraction of hem elements from one range image (paper 000, sec. III-A, Fig. 4).

Hem pixels are pixels far in depth from several of their neighbours; each hem pixel kept after
thinning gets one 4x4 frame from a PCA ellipsoid of the upper-side points in a small sphere around
it.  Everything is in the camera optical frame
(x right, y down, z forward).

Hem element frame convention (the paper's Fig. 4 axes, named to match the project's grasp pose
convention): x = along the hem line (gripper sliding axis), y = in the ellipsoid's major plane,
perpendicular to the hem, pointing out of the cloth across the boundary (towards the lower side),
z = x cross y = ellipsoid minor axis, pointing away from the camera (approach direction).

The support plane comes from ``geometry.planes.ransac_plane`` and the 3D points from
``geometry.camera.back_project``.  With ``HemParams.cloth_mask == "layer"`` (default) the cloth is
first found as a region above the support (:func:`layer_cloth_mask`) and a neighbour off it counts
as far: a departure from the paper's jump test alone (sec. III-A), which on a Kinect-class sensor
at 1 m cannot see a single 2-4 mm layer's edge (one quantisation step) and puts elements on the
table and the cloth's interior; measured side by side in docs/experiments/hems.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from geometry.camera import back_project
from geometry.planes import PlaneRansacParams, ransac_plane

from .params import HemParams

# 8-neighbourhood directions (du, dv), unit steps
_DIRS = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]])


@dataclass
class HemElements:
    """Hem elements of one range image."""

    frames: np.ndarray          # (N,4,4) T_camera_element
    pixels: np.ndarray          # (N,2) int (u, v)
    sphere_points: np.ndarray   # (N,) int points used in each ellipsoid fit
    hem_pixel_mask: np.ndarray  # (H,W) bool, all hem pixels before thinning
    cloth_px: int = -1          # pixels found on the cloth above the support plane; -1 = no support plane

    def __len__(self):
        return len(self.frames)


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
    s = params.neighbour_offset_px
    count = np.zeros(d.shape, np.int16)
    ox = np.zeros(d.shape, np.float32)
    oy = np.zeros(d.shape, np.float32)
    # the jump test on the depth padded by s: missing = NaN, outside the image = +inf (not far); the
    # neighbour (du, dv) of every pixel is then one slice of the padded arrays (no per-direction copies)
    H, W = d.shape
    pad = np.pad(d, s, constant_values=np.inf)
    gone = np.isnan(pad)
    if above is not None:
        below_pad = np.pad(~above, s, constant_values=False)
    with np.errstate(invalid="ignore"):
        for du, dv in _DIRS:
            win = (slice(s + dv * s, s + dv * s + H), slice(s + du * s, s + du * s + W))
            nb = pad[win]
            far = gone[win] | ((nb - d) > params.jump_threshold_m)
            far &= ~np.isinf(nb)
            if above is not None:
                far |= below_pad[win]
            count += far
            n = np.hypot(du, dv)
            ox += far * np.float32(du / n)          # + 0.0 where not far: the same sums
            oy += far * np.float32(dv / n)
    out = np.stack([ox, oy], axis=-1)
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
    plane, (v0, v1, u0, u1), cloth = None, (0, H, 0, W), None
    if p.support_plane:
        P = back_project(np.asarray(depth_m, np.float32), K, organized=True)[0]
        fin = np.isfinite(P[..., 2])
        plane = fit_support_plane(P[fin], p.support_inlier_m)
        if plane is not None and p.cloth_mask == "layer":
            cloth = layer_cloth_mask(P, plane, K, p)
            v0, v1, u0, u1 = _mask_window(cloth, 24)
        elif plane is not None:
            v0, v1, u0, u1 = _cloth_window(P, plane, p)
    Kw = np.array(K, dtype=np.float64)
    Kw[0, 2] -= u0
    Kw[1, 2] -= v0
    el = _extract_in_window(np.asarray(depth_m, np.float32)[v0:v1, u0:u1], Kw, p, plane,
                            None if cloth is None else cloth[v0:v1, u0:u1])
    full_mask = np.zeros((H, W), bool)
    full_mask[v0:v1, u0:u1] = el.hem_pixel_mask
    el.hem_pixel_mask = full_mask
    if len(el.pixels):
        el.pixels = el.pixels + np.array([u0, v0])
    return el


def _normalized_blur(x: np.ndarray, mask: np.ndarray, sigma_px: float,
                     weight: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian mean of ``x`` over ``mask`` pixels only, and the mask's own blurred weight (``weight``:
    that weight computed before, for the same mask and sigma)."""
    w = ndimage.gaussian_filter(mask.astype(np.float32), sigma_px) if weight is None else weight
    return ndimage.gaussian_filter(np.where(mask, x, 0.0).astype(np.float32), sigma_px) / np.maximum(w, 1e-6), w


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """``scipy.ndimage.binary_fill_holes`` (its default 4-connected structure), by one labelling of the
    background instead of an iterated dilation: the background components that touch no image border
    are holes.  Same output, ~10x faster on a 320 x 240 mask."""
    bg, n = ndimage.label(~mask)
    if n == 0:
        return mask.copy()
    hole = np.ones(n + 1, bool)
    hole[0] = False
    hole[bg[0]] = hole[bg[-1]] = hole[bg[:, 0]] = hole[bg[:, -1]] = False
    return mask | hole[bg]


def column_nanmedian(r: np.ndarray) -> np.ndarray:
    """``np.nanmedian(r, axis=0)`` of a 2-D float array by one sort (NaN last) and two lookups, the
    even case as (low + high) / 2 in the array's dtype like NumPy's; NaN for columns without data."""
    srt = np.sort(np.ascontiguousarray(r.T), axis=1)          # a column per contiguous row: faster
    counts = np.isfinite(srt).sum(axis=1)
    h = counts // 2
    lo = np.where(counts % 2 == 1, h, h - 1)
    cols = np.arange(r.shape[1])
    out = (srt[cols, np.maximum(lo, 0)] + srt[cols, np.minimum(h, len(r) - 1)]) / 2.0
    return np.where(counts > 0, out, np.nan).astype(r.dtype)


def _hysteresis(x: np.ndarray, seed: float, grow: float) -> np.ndarray:
    lab, n = ndimage.label(x > grow)
    keep = np.zeros(n + 1, bool)
    keep[lab[x > seed]] = True                 # components holding a seed (label 0 is the background)
    keep[0] = False
    return keep[lab]


def _table_model(h: np.ndarray, table: np.ndarray, trim: bool, degree: int = 3) -> np.ndarray:
    """The table's residual height as a smooth surface plus vertical bands: a cubic in (u, v) fitted
    to the ``table`` pixels of ``h``, then the median of what is left per column (columns with
    fewer than 20 % table pixels get 0).  ``trim``: the cloth is not known yet, fit twice and keep
    the lower 70 % of the residuals the second time (cloth only adds height)."""
    H, W = h.shape
    xs = ((np.arange(W, dtype=np.float32) - W / 2) / W)
    ys = ((np.arange(H, dtype=np.float32) - H / 2) / W)
    ij = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]
    xp = [xs ** i for i in range(degree + 1)]
    yp = [ys ** j for j in range(degree + 1)]
    m = table.copy()
    sub = np.zeros_like(m)
    sub[::3, ::3] = True
    smooth = np.zeros_like(h)
    for k in range(2 if trim else 1):
        vv, uu = np.nonzero(m & sub)
        if len(vv) < len(ij) * 5:
            return np.zeros_like(h)
        A = np.stack([xp[i][uu] * yp[j][vv] for i, j in ij], axis=1).astype(np.float64)
        c = np.linalg.solve(A.T @ A + 1e-12 * np.eye(len(ij)), A.T @ h[vv, uu].astype(np.float64))
        smooth = np.zeros_like(h)
        for ci, (i, j) in zip(c, ij):
            smooth += np.float32(ci) * np.outer(yp[j], xp[i])
        if trim and k == 0:
            r = h - smooth
            m = table & (r <= np.quantile(r[table], 0.7))
    r = np.where(m, h - smooth, np.nan)
    frac = m.mean(axis=0)
    col = column_nanmedian(r) if m.any() else np.zeros(W)     # NaN in columns without table pixels
    col = np.where((frac >= 0.2) & np.isfinite(col), col, 0.0)
    col = ndimage.gaussian_filter1d(col, 1.0)
    return smooth + col[None, :].astype(np.float32)


def layer_cloth_mask(P: np.ndarray, plane, K: np.ndarray, p: HemParams) -> np.ndarray:
    """(H, W) bool cloth mask from organized camera-frame points ``P`` (H, W, 3) on the support
    ``plane`` (``HemParams.cloth_mask == "layer"``; the field's docstring).  Departure from the paper
    (sec. III-A takes hem pixels from depth jumps alone): a single cloth layer on a table is a step of
    about one quantisation level of a Kinect-class sensor, below any jump threshold that the sensor's
    noise allows, so the cloth is first found as a region and its outline counts as a jump.  Runs on
    every 2nd pixel (the smoothing is 15 mm: nothing finer is lost) and is upsampled."""
    H, W = P.shape[:2]
    Q = P[::2, ::2]
    with np.errstate(invalid="ignore"):
        h = Q @ plane[0] + plane[1]
    fin = np.isfinite(h)
    if not fin.any():
        return np.zeros((H, W), bool)
    z = float(np.median(Q[..., 2][fin]))
    px = float(K[0][0]) / 2 / z                               # pixels (of the half image) per metre
    h = np.where(fin, h, 0.0).astype(np.float32)
    flat = fin & (np.abs(h) < 0.01)
    w_fin = ndimage.gaussian_filter(fin.astype(np.float32), p.layer_smooth_m * px)
    min_px = p.min_cloth_area_m2 * px * px

    def clean(c):
        c = fill_holes(c)
        lab, n = ndimage.label(c)
        if n:
            sizes = np.bincount(lab.ravel(), minlength=n + 1)[1:].astype(np.float64)   # pixels per component
            keep = (sizes >= min_px) & (sizes >= p.min_cloth_fraction_of_largest * sizes.max())
            c = np.concatenate([[False], keep])[lab]
        return c

    if p.layer_background == "model":
        cloth = np.zeros_like(fin)
        bg = np.zeros_like(h)
        for k in range(p.layer_rounds + 1):
            table = flat & ~ndimage.binary_dilation(cloth, iterations=2)
            bg = _table_model(h, table, trim=k == 0)
            hs, _ = _normalized_blur(h - bg, fin, p.layer_smooth_m * px, w_fin)
            cloth = clean(_hysteresis(np.where(fin, hs, 0.0), p.layer_seed_m, p.layer_grow_m))
    else:
        hs, _ = _normalized_blur(h, fin, p.layer_smooth_m * px, w_fin)
        cloth = clean(_hysteresis(np.where(fin, hs, 0.0), p.layer_init_seed_m, p.layer_grow_m))
        if not cloth.any():
            # nothing stands a layer pair above the plane (a single flat layer): start from the
            # height above the table's large-scale residual instead
            bg, _ = _normalized_blur(h, flat, 6 * p.layer_background_m * px)
            hs, _ = _normalized_blur(h - bg, fin, p.layer_smooth_m * px, w_fin)
            cloth = clean(_hysteresis(np.where(fin, hs, 0.0), p.layer_seed_m, p.layer_grow_m))
        bg = np.zeros_like(h)
        for _ in range(p.layer_rounds):
            table = flat & ~ndimage.binary_dilation(cloth, iterations=2)
            bg, w = _normalized_blur(h, table, p.layer_background_m * px)
            bg_far, _ = _normalized_blur(h, table, 6 * p.layer_background_m * px)
            bg = np.where(w > 0.05, bg, bg_far)
            hs, _ = _normalized_blur(h - bg, fin, p.layer_smooth_m * px, w_fin)
            cloth = clean(_hysteresis(np.where(fin, hs, 0.0), p.layer_seed_m, p.layer_grow_m))
    tall = np.zeros_like(cloth)
    if cloth.any():
        # the smoothing moves the outline of a tall step outwards by about its width: there, where
        # the cloth stands clearly above the table, the lightly smoothed height decides the outline
        band = int(np.ceil(2 * p.layer_smooth_m * px))
        fine, _ = _normalized_blur(h - bg, fin, 1.0)
        tall = ndimage.maximum_filter(np.where(cloth, hs, 0.0), 2 * band + 1) > 3 * p.layer_grow_m
        near_edge = cloth & ~ndimage.binary_erosion(cloth, iterations=band)
        cloth &= ~(near_edge & tall & (fine < p.layer_grow_m))
        cloth = fill_holes(ndimage.binary_opening(cloth))
    up = lambda a: np.repeat(np.repeat(a, 2, axis=0), 2, axis=1)[:H, :W]   # noqa: E731
    full = up(cloth)
    if full.any():
        # the same at full resolution on the 3 pixels inside the upsampled outline
        with np.errstate(invalid="ignore"):
            h_full = P @ plane[0] + plane[1] - up(bg)
        rim = full & ~ndimage.binary_erosion(full, iterations=3)
        full &= ~(rim & up(tall) & ~(h_full > p.layer_grow_m))
    return full


def _mask_window(mask: np.ndarray, margin: int):
    """Bounding box (v0, v1, u0, u1) of ``mask`` grown by ``margin``; the whole image when empty."""
    H, W = mask.shape
    rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    if len(rows) == 0:
        return 0, H, 0, W
    return max(rows[0] - margin, 0), min(rows[-1] + margin + 1, H), max(cols[0] - margin, 0), min(cols[-1] + margin + 1, W)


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


def _extract_in_window(depth_m: np.ndarray, K: np.ndarray, p: HemParams, plane,
                       cloth: np.ndarray | None = None) -> HemElements:
    """:func:`extract_hem_elements` on one window with the support ``plane`` (or None) known and,
    with ``cloth_mask == "layer"``, the window's ``cloth`` mask."""
    H, W = depth_m.shape
    empty = HemElements(np.zeros((0, 4, 4)), np.zeros((0, 2), int), np.zeros(0, int), np.zeros((H, W), bool))
    depth_m = prepare_depth(depth_m, p)
    P = back_project(depth_m, K, organized=True)[0]
    above = None
    if cloth is not None:
        above = cloth & np.isfinite(depth_m)
    elif plane is not None:
        with np.errstate(invalid="ignore"):
            above = (P @ plane[0] + plane[1]) > p.support_margin_m   # height above the plane
            # drop specks of sensor noise above the support, fill pinholes in the cloth
            above = ndimage.binary_closing(ndimage.binary_opening(above, np.ones((3, 3), bool)),
                                           np.ones((3, 3), bool))
    mask, count, outward = hem_pixels(depth_m, p, above)
    empty.hem_pixel_mask = mask
    empty.cloth_px = -1 if above is None else int(above.sum())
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
        x = np.array([y[1] * z[2] - y[2] * z[1], y[2] * z[0] - y[0] * z[2], y[0] * z[1] - y[1] * z[0]])
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, c
        frames.append(T)
        pix.append((u, v))
        npts.append(len(q))
    if not frames:
        return empty
    return HemElements(np.array(frames), np.array(pix, int), np.array(npts, int), mask, empty.cloth_px)
