"""The learned grasp-pair scorer: the hem operator's second method (``HemParams.method = "learned"``).

Beyond paper 000: instead of retrieving one similar learning image and voting with its labelled
grasp transforms (sec. IV-C), two boosted-tree classifiers score the input's own hem elements
(sec. III-A), trained on the simulator's free labels:

1. **unary** -- for every element, "is one end of a grasp pair that spreads the towel": features
   :func:`element_features` (the element's place in the layout of all elements, its neighbours in
   its own frame, a height patch around it, its frame's tilt) and :func:`cloth_features` (the
   cloth's share on rings around it in the :class:`ClothMap`, its place in the cloth's extent);
2. **pair** -- for the ``shortlist`` best elements of stage 1, every pair (i, j): the eq. 2
   relative posture of j seen from i and of i seen from j, their distance (absolute and over the
   layout's size), both elements' features and unary scores (:func:`pair_features`), and the
   cloth along and to either side of the segment i-j (:func:`segment_features`).

Candidates: pairs in descending pair score give their two elements in turn (3 cm suppression),
until ``n_candidates``: the best pair is candidates 1 and 2.  Training labels
(:func:`fit_scorer`, :func:`training_images`): a pair is positive when its two material points
lie on one outer edge of the flat towel at least ``EdgeProxyParams.min_span_fraction`` of its length apart (the judge of
``laundry eval hems``), an element when it belongs to such a pair.

The model file is one ``.npz`` of plain arrays (no pickle; format in :func:`save_scorer`): each
classifier is scikit-learn's ``HistGradientBoostingClassifier``, its trees exported as node
arrays and evaluated here with numpy (:class:`TreeEnsemble`), so loading needs no
scikit-learn and runs no code from the file.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, cKDTree

from geometry.camera import back_project

from .elements import fit_support_plane
from .frames import euler_xyz, invert_frames
from .params import HemParams

FORMAT = "laundry.hems.scorer/1"
DEFAULT_MODEL = Path(__file__).parent / "models" / "pair_scorer.npz"
"""The packaged model (``make hems-model`` rebuilds it), used when no other is given."""
_DIRECTIONS = np.deg2rad(np.arange(0.0, 180.0, 22.5))
_PATCH = np.array([-0.03, -0.015, 0.0, 0.015, 0.03])
_RADII = np.array([0.02, 0.04, 0.07, 0.11])
_ANGLES = np.linspace(0, 2 * np.pi, 16, endpoint=False)
_ALONG = np.linspace(0.1, 0.9, 9)
_STRIDE = 2


@dataclass
class ClothMap:
    """What the scorer reads of the image besides the elements: the cloth (pixels higher than the
    support margin above the RANSAC support plane, on a 2x-strided, median-filtered depth image),
    the plane, and the cloth points projected into it."""

    cloth: np.ndarray          # (H/2, W/2) bool
    height_m: np.ndarray       # (H/2, W/2) float, height above the plane (NaN = no data)
    normal: np.ndarray         # (3,) plane normal towards the camera
    K: np.ndarray
    cloth_xy: np.ndarray       # (M, 2) cloth points in the plane's 2-D basis
    basis: np.ndarray          # (2, 3) in-plane axes

    def lookup(self, pts: np.ndarray):
        """(cloth bool, height) at camera-frame points (..., 3): projected into the image; outside
        it or without data: not cloth, height 0."""
        z = np.maximum(pts[..., 2], 1e-3)
        u = np.round((self.K[0, 0] * pts[..., 0] / z + self.K[0, 2]) / _STRIDE).astype(int)
        v = np.round((self.K[1, 1] * pts[..., 1] / z + self.K[1, 2]) / _STRIDE).astype(int)
        H, W = self.cloth.shape
        ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        uc, vc = np.clip(u, 0, W - 1), np.clip(v, 0, H - 1)
        h = self.height_m[vc, uc]
        return ok & self.cloth[vc, uc], np.where(ok & np.isfinite(h), h, 0.0)


def cloth_map(depth_m: np.ndarray, K: np.ndarray, hem: HemParams) -> ClothMap:
    """:class:`ClothMap` of one depth image (camera frame)."""
    d = np.asarray(depth_m, np.float32)[::_STRIDE, ::_STRIDE]
    d = np.where(np.isfinite(d), d, np.nan)
    P, valid = back_project(np.asarray(depth_m, np.float32), K, stride=_STRIDE, organized=True)
    plane = fit_support_plane(P[valid], hem.support_inlier_m)
    if plane is None:
        n, off = np.array([0.0, 0.0, -1.0]), float(np.nanmax(np.where(valid, P[..., 2], np.nan))) if valid.any() else 1.0
    else:
        n, off = np.asarray(plane[0], float), float(plane[1])
    h = np.where(valid, P @ n + off, np.nan)
    hf = ndimage.median_filter(np.where(valid, h, 0.0), size=3)
    cloth = valid & (hf > hem.support_margin_m)
    a = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 0.1:
        a = np.cross(n, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    basis = np.stack([a, np.cross(n, a)])
    pts = P[cloth][::4]
    return ClothMap(cloth, np.where(valid, hf, np.nan), n, np.asarray(K, float), pts @ basis.T, basis)


def _ring_points(p: np.ndarray, basis: np.ndarray, radii: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(N, R, A, 3) points on circles of ``radii`` around ``p`` (N, 3) in the plane spanned by ``basis``."""
    c, s_ = np.cos(angles), np.sin(angles)
    off = (radii[:, None, None] * (c[None, :, None] * basis[0] + s_[None, :, None] * basis[1]))   # (R, A, 3)
    return p[:, None, None, :] + off[None]


def cloth_features(frames: np.ndarray, cm: ClothMap) -> np.ndarray:
    """(N, F) per element: the cloth's share on circles of 2-11 cm around it, the longest run of
    non-cloth directions at 4 and 7 cm, its height, and where it lies in the cloth's own extent
    (8 directions, distance to the cloth's convex hull)."""
    p = frames[:, :3, 3]
    cl, h = cm.lookup(_ring_points(p, cm.basis, _RADII, _ANGLES))       # (N, R, A)
    share = cl.mean(axis=2)
    runs = []
    for r in (1, 2):
        off = ~cl[:, r, :]
        doubled = np.concatenate([off, off], axis=1).astype(int)
        best = np.zeros(len(p))
        run = np.zeros(len(p))
        for k in range(doubled.shape[1]):
            run = (run + 1) * doubled[:, k]
            best = np.maximum(best, run)
        runs.append(np.minimum(best, len(_ANGLES)) / len(_ANGLES))
    _, h0 = cm.lookup(p)
    ring_h = np.where(cl[:, 1], h[:, 1], np.nan)
    mean_h = np.nan_to_num(np.nanmean(np.where(cl[:, 1].any(axis=1)[:, None], ring_h, 0.0), axis=1))
    q = p @ cm.basis.T
    ang = np.stack([np.cos(_DIRECTIONS), np.sin(_DIRECTIONS)])
    if len(cm.cloth_xy) >= 10:
        proj = cm.cloth_xy @ ang
        lo, hi = proj.min(axis=0), proj.max(axis=0)
        ext = (q @ ang - lo) / np.maximum(hi - lo, 1e-6)
        hull_d = _hull_distance(np.concatenate([cm.cloth_xy, q]))[len(cm.cloth_xy):]
        size = hi - lo
    else:
        ext, hull_d, size = np.full((len(p), 8), 0.5), np.zeros(len(p)), np.zeros(8)
    e2 = np.abs(ext - 0.5) * 2
    return np.concatenate([share, np.stack(runs, axis=1), np.clip(h0, -0.05, 0.05)[:, None],
                           np.clip(mean_h, -0.05, 0.05)[:, None], ext, e2, e2.max(axis=1, keepdims=True),
                           np.sort(e2, axis=1)[:, -2:-1], hull_d[:, None],
                           np.broadcast_to(np.array([size.max(), size.min()]), (len(p), 2))], axis=1)


def segment_features(frames: np.ndarray, cm: ClothMap, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(P, 6) per pair: the cloth's share along the segment i-j, and 3 cm to each side of it in the
    support plane (an outer edge has cloth on one side only): centre, min and max of the sides,
    their difference, and the share within 1.5 cm of each side."""
    p = frames[:, :3, 3]
    a, b = p[i], p[j]
    dvec = b - a
    dplane = dvec - np.outer(dvec @ cm.normal, cm.normal)
    side = np.cross(cm.normal, dplane)
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-9)
    line = a[:, None, :] + _ALONG[None, :, None] * dvec[:, None, :]           # (P, 9, 3)
    out = []
    for off in (0.0, 0.03, -0.03, 0.015, -0.015):
        cl, _ = cm.lookup(line + off * side[:, None, :])
        out.append(cl.mean(axis=1))
    c, l3, r3, l1, r1 = out
    return np.stack([c, np.minimum(l3, r3), np.maximum(l3, r3), np.abs(l3 - r3), np.minimum(l1, r1),
                     np.maximum(l1, r1)], axis=1)


@dataclass
class ScorerParams:
    """Training and inference settings of the learned scorer."""

    shortlist: int = 40
    """Elements kept by the unary stage for the pair stage: 40 give 780 pairs per image."""
    neighbour_radius_m: float = 0.05
    """Neighbourhood of an element for its direction histogram (5 hem elements along a hem)."""
    far_neighbour_radius_m: float = 0.12
    patch_clip_m: float = 0.05
    """Height-patch values (depth at the sample minus the sample's own depth) are clipped to
    +- this; missing depth counts as +clip (far)."""
    n_trees: int = 100
    max_leaf_nodes: int = 15
    learning_rate: float = 0.1
    l2_regularization: float = 1.0
    max_elements_per_image: int = 150
    """Training: elements per image for the unary stage (all positives plus a seeded sample)."""
    max_pairs_per_image: int = 200
    """Training: pairs per image (all positives plus a seeded sample of negatives)."""
    seed: int = 0


# ----------------------------------------------------------------------------- features

def _layout(frames: np.ndarray):
    """2-D coordinates of the element positions in their own principal plane, and its scale."""
    p = frames[:, :3, 3]
    c = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    q = (p - c) @ vt[:2].T
    scale = np.maximum(s[:2] / np.sqrt(max(len(p), 1)), 1e-3)
    return q, scale


def _hull_distance(q: np.ndarray) -> np.ndarray:
    """Distance of each 2-D point to the boundary of the convex hull of all of them."""
    if len(q) < 4:
        return np.zeros(len(q))
    try:
        hull = ConvexHull(q)
    except Exception:  # degenerate (collinear) layouts
        return np.zeros(len(q))
    # hull.equations: n . x + d <= 0 inside; distance to the boundary = min over facets of -(n.x+d)
    return np.maximum(0.0, -(q @ hull.equations[:, :2].T + hull.equations[:, 2]).max(axis=1))


def element_features(frames: np.ndarray, depth_m: np.ndarray, K: np.ndarray,
                     sp: ScorerParams = ScorerParams(), cm: ClothMap | None = None) -> np.ndarray:
    """(N, F) float32 features of every hem element (see the module docstring); ``cm``: the
    image's :class:`ClothMap` (none: the element-only features)."""
    n = len(frames)
    p = frames[:, :3, 3]
    R = frames[:, :3, :3]
    q, scale = _layout(frames)
    qn = q / scale
    ang = np.stack([np.cos(_DIRECTIONS), np.sin(_DIRECTIONS)])            # (2, 8)
    proj = q @ ang
    lo, hi = proj.min(axis=0), proj.max(axis=0)
    extreme = (proj - lo) / np.maximum(hi - lo, 1e-6)                     # (N, 8) in [0, 1]
    ext = np.abs(extreme - 0.5) * 2
    hull_d = _hull_distance(q)
    # neighbours in the element's own frame
    tree = cKDTree(p)
    feats_nb = []
    for radius in (sp.neighbour_radius_m, sp.far_neighbour_radius_m):
        ab = tree.query_pairs(radius, output_type="ndarray")
        a = np.concatenate([ab[:, 0], ab[:, 1]]) if len(ab) else np.zeros(0, int)
        b = np.concatenate([ab[:, 1], ab[:, 0]]) if len(ab) else np.zeros(0, int)
        local = np.einsum("mi,mij->mj", p[b] - p[a], R[a])                 # b in the frame of a
        sector = ((np.arctan2(local[:, 1], local[:, 0]) + np.pi) / (2 * np.pi) * 8).astype(int) % 8
        hist = np.bincount(a * 8 + sector, minlength=8 * n).reshape(n, 8).astype(float)
        count = hist.sum(axis=1)
        mean_xy = np.stack([np.bincount(a, local[:, c], minlength=n) for c in (0, 1)], axis=1)
        mean_xy /= np.maximum(count, 1)[:, None] * radius
        feats_nb += [hist / np.maximum(count, 1)[:, None], mean_xy, count[:, None]]
    # height patch in the element's x-y plane, read from the depth image
    gx, gy = np.meshgrid(_PATCH, _PATCH)
    offs = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)   # (25, 3)
    pts = p[:, None, :] + np.einsum("nij,mj->nmi", R, offs)               # (N, 25, 3)
    z = np.maximum(pts[..., 2], 1e-3)
    u = np.round(K[0, 0] * pts[..., 0] / z + K[0, 2]).astype(int)
    v = np.round(K[1, 1] * pts[..., 1] / z + K[1, 2]).astype(int)
    H, W = depth_m.shape
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    d = np.full(u.shape, np.nan)
    d[inside] = depth_m[v[inside], u[inside]]
    patch = np.where(np.isfinite(d), np.clip(d - z, -sp.patch_clip_m, sp.patch_clip_m), sp.patch_clip_m)
    glob = np.broadcast_to(np.array([n, scale[0], scale[1]], float), (n, 3))
    return np.concatenate([qn, np.abs(qn), np.linalg.norm(qn, axis=1, keepdims=True), extreme, ext,
                           ext.max(axis=1, keepdims=True), hull_d[:, None], (hull_d / scale.mean())[:, None],
                           *feats_nb, patch, R[:, :, 2], R[:, 2, :2], glob,
                           *([cloth_features(frames, cm)] if cm is not None else [])], axis=1).astype(np.float32)


def pair_features(frames: np.ndarray, feats: np.ndarray, unary: np.ndarray, i: np.ndarray, j: np.ndarray,
                  alpha_per_m: float, cm: ClothMap | None = None) -> np.ndarray:
    """(P, G) float32 features of the element pairs (i[k], j[k]): eq. 2 postures both ways,
    distances, both elements' features and unary scores."""
    inv = invert_frames(frames)
    Tij = inv[i] @ frames[j]
    Tji = inv[j] @ frames[i]
    p = frames[:, :3, 3]
    dist = np.linalg.norm(p[i] - p[j], axis=1)
    _, scale = _layout(frames)
    return np.concatenate([alpha_per_m * Tij[:, :3, 3], euler_xyz(Tij[:, :3, :3]),
                           alpha_per_m * Tji[:, :3, 3], euler_xyz(Tji[:, :3, :3]),
                           dist[:, None], (dist / scale.mean())[:, None],
                           unary[i, None], unary[j, None], feats[i], feats[j],
                           *([segment_features(frames, cm, i, j)] if cm is not None else [])],
                          axis=1).astype(np.float32)


def shortlist_pairs(unary: np.ndarray, m: int):
    """Indices (i, j) of every pair among the ``m`` best elements by unary score, the better one first."""
    top = np.argsort(-unary, kind="stable")[:m]
    a, b = np.triu_indices(len(top), 1)
    return top[a], top[b]


# ----------------------------------------------------------------------------- the model

@dataclass
class TreeEnsemble:
    """A boosted binary classifier as node arrays: ``feature``/``threshold``/``left``/``right``/
    ``value`` (T, nodes), leaves have ``left == -1``; score = sigmoid(init + rate * sum leaves)."""

    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray
    init: float
    rate: float
    depth: int

    @classmethod
    def from_sklearn(cls, model) -> "TreeEnsemble":
        """Export a fitted binary ``HistGradientBoostingClassifier``.  scikit-learn has no public
        tree export for it, so this reads its predictor node arrays (``_predictors``, checked
        against ``predict_proba`` in the tests); features here are never NaN."""
        trees = [pred[0].nodes for pred in model._predictors]
        nodes = max(len(t) for t in trees)
        out = {k: np.full((len(trees), nodes), fill, dt) for k, fill, dt in
               (("feature", 0, np.int32), ("threshold", 0.0, np.float64), ("left", -1, np.int32),
                ("right", -1, np.int32), ("value", 0.0, np.float64))}
        for k, t in enumerate(trees):
            m = len(t)
            leaf = t["is_leaf"].astype(bool)
            out["feature"][k, :m] = t["feature_idx"]
            out["threshold"][k, :m] = t["num_threshold"]
            out["left"][k, :m] = np.where(leaf, -1, t["left"].astype(np.int64))
            out["right"][k, :m] = np.where(leaf, -1, t["right"].astype(np.int64))
            out["value"][k, :m] = t["value"]
        depth = int(max(t["depth"].max() for t in trees)) if trees else 0
        return cls(**out, init=float(np.ravel(model._baseline_prediction)[0]), rate=1.0, depth=depth)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Probability of the positive class for rows of ``X`` (n, F): all trees walked at once,
        one level per step, on flat node arrays."""
        X = np.ascontiguousarray(X, np.float64)
        n, (T, m) = len(X), self.feature.shape
        if n == 0 or T == 0:
            return np.full(n, 1.0 / (1.0 + np.exp(-self.init)))
        base = (np.arange(T) * m)[None, :]
        feat, thr = self.feature.ravel(), self.threshold.ravel()
        left, right = self.left.ravel(), self.right.ravel()
        Xf = X.ravel()
        row = (np.arange(n) * X.shape[1])[:, None]
        node = np.broadcast_to(base, (n, T)).copy()                     # flat node index
        for _ in range(self.depth):
            go = Xf[row + feat[node]] <= thr[node]
            nxt = np.where(go, left[node], right[node])
            active = nxt >= 0
            if not active.any():
                break
            node = np.where(active, base + nxt, node)
        raw = self.init + self.rate * self.value.ravel()[node].sum(axis=1)
        return 1.0 / (1.0 + np.exp(-raw))

    def arrays(self, prefix: str) -> dict:
        return {f"{prefix}_{k}": getattr(self, k) for k in ("feature", "threshold", "left", "right", "value")} | {
            f"{prefix}_meta": np.array([self.init, self.rate, self.depth], np.float64)}

    @classmethod
    def from_arrays(cls, z, prefix: str) -> "TreeEnsemble":
        init, rate, depth = z[f"{prefix}_meta"]
        return cls(*(np.asarray(z[f"{prefix}_{k}"]) for k in ("feature", "threshold", "left", "right", "value")),
                   float(init), float(rate), int(depth))


@dataclass
class PairScorer:
    """The two trained stages and their settings (:func:`fit_scorer`, :func:`load_scorer`)."""

    unary: TreeEnsemble
    pair: TreeEnsemble
    params: ScorerParams

    def score(self, frames: np.ndarray, depth_m: np.ndarray, K: np.ndarray, hem: HemParams):
        """(element scores (N,), pairs (P, 2), pair scores (P,)) for one image's hem elements;
        an element's score is the best pair score it takes part in (unary score / 2 if none)."""
        cm = cloth_map(depth_m, K, hem)
        feats = element_features(frames, depth_m, K, self.params, cm)
        unary = self.unary.predict(feats)
        i, j = shortlist_pairs(unary, self.params.shortlist)
        ps = self.pair.predict(pair_features(frames, feats, unary, i, j, hem.alpha_per_m, cm))
        el = unary / 2
        np.maximum.at(el, i, ps)
        np.maximum.at(el, j, ps)
        return el, np.stack([i, j], axis=1), ps


def rank_from_pairs(frames: np.ndarray, pairs: np.ndarray, pair_scores: np.ndarray, n: int,
                    separation_m: float, fallback: np.ndarray | None = None) -> np.ndarray:
    """Candidates best first: the elements of the pairs in descending score, each kept unless
    within ``separation_m`` of one already chosen; then ``fallback`` scores fill up to ``n``."""
    pos = frames[:, :3, 3]
    chosen: list[int] = []

    def take(e):
        if e not in chosen and all(np.linalg.norm(pos[e] - pos[c]) >= separation_m for c in chosen):
            chosen.append(int(e))
    for k in np.argsort(-pair_scores, kind="stable"):
        take(pairs[k, 0])
        if len(chosen) < n:
            take(pairs[k, 1])
        if len(chosen) >= n:
            break
    if len(chosen) < n and fallback is not None:
        for e in np.argsort(-fallback, kind="stable"):
            take(e)
            if len(chosen) >= n:
                break
    return np.array(chosen[:n], int)


# ----------------------------------------------------------------------------- training

def _fit(X, y, sp: ScorerParams):
    from sklearn.ensemble import HistGradientBoostingClassifier
    if y.min() == y.max():
        raise ValueError("learned scorer: training labels are all one class")
    m = HistGradientBoostingClassifier(max_iter=sp.n_trees, max_leaf_nodes=sp.max_leaf_nodes,
                                       learning_rate=sp.learning_rate, l2_regularization=sp.l2_regularization,
                                       early_stopping=False, random_state=sp.seed)
    m.fit(X, y)
    return TreeEnsemble.from_sklearn(m)


def _balanced(y: np.ndarray, cap: int, rng) -> np.ndarray:
    """Row indices: every positive, then a seeded sample of negatives up to ``cap`` rows."""
    pos, neg = np.nonzero(y)[0], np.nonzero(~y)[0]
    room = max(cap - len(pos), 0)
    if len(neg) > room:
        neg = rng.choice(neg, room, replace=False)
    return np.sort(np.concatenate([pos, neg])).astype(int)


def fit_scorer(images, hem: HemParams, sp: ScorerParams = ScorerParams()) -> PairScorer:
    """Train both stages.  ``images``: a list of ``(frames (N,4,4), depth_m, K, good (N,N) bool)``,
    ``good[i, j]`` = the pair spreads the towel (training labels, e.g. ``database.edge_spans >=
    min_span_fraction``).  Stage 1 learns "element of a good pair" on a balanced sample of each
    image's elements; stage 2 the pairs among each training image's stage-1 shortlist (all the
    good ones plus a seeded sample of the rest).  Seeded: the same images give the same model."""
    rng = np.random.default_rng(sp.seed)
    cms = [cloth_map(d, K, hem) for _, d, K, _ in images]
    feats = [element_features(f, d, K, sp, cm) for (f, d, K, _), cm in zip(images, cms)]
    yu = [g.any(axis=1) for *_, g in images]
    rows = [_balanced(y, sp.max_elements_per_image, rng) for y in yu]
    unary = _fit(np.concatenate([x[r] for x, r in zip(feats, rows)]),
                 np.concatenate([y[r] for y, r in zip(yu, rows)]).astype(int), sp)
    Xp, yp = [], []
    for k, (frames, _, _, good) in enumerate(images):
        us = unary.predict(feats[k])
        i, j = shortlist_pairs(us, sp.shortlist)
        y = good[i, j]
        sel = _balanced(y, sp.max_pairs_per_image, rng)
        Xp.append(pair_features(frames, feats[k], us, i[sel], j[sel], hem.alpha_per_m, cms[k]))
        yp.append(y[sel])
    pair = _fit(np.concatenate(Xp), np.concatenate(yp).astype(int), sp)
    return PairScorer(unary, pair, sp)


def save_scorer(scorer: PairScorer, path) -> None:
    """One ``.npz``: ``format``, ``params_json`` (ScorerParams), ``unary_*`` and ``pair_*`` node arrays."""
    np.savez_compressed(path, format=np.array(FORMAT), params_json=np.array(json.dumps(asdict(scorer.params))),
                        **scorer.unary.arrays("unary"), **scorer.pair.arrays("pair"))


def load_scorer(path) -> PairScorer:
    with np.load(path, allow_pickle=False) as z:
        if "format" not in z.files or str(z["format"]) != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file")
        raw = json.loads(str(z["params_json"]))
        sp = ScorerParams(**{k: v for k, v in raw.items() if k in ScorerParams.__dataclass_fields__})
        return PairScorer(TreeEnsemble.from_arrays(z, "unary"), TreeEnsemble.from_arrays(z, "pair"), sp)


# ----------------------------------------------------------------------------- training from scene files

def training_images(paths, hem: HemParams, label=None, edge=None):
    """``(frames, depth_m, K, good)`` for each scene file (labelled or not: every image gives free
    labels), ``good`` = ``database.edge_spans >= edge.min_span_fraction``; images with fewer than
    ``hem.min_elements`` hem elements are skipped."""
    from .database import EdgeProxyParams, LabelParams, edge_spans, load_scene
    from .elements import extract_hem_elements
    lp, ep = label or LabelParams(), edge or EdgeProxyParams()
    out = []
    for path in paths:
        scene = load_scene(path)
        el = extract_hem_elements(scene["depth_m"], scene["K"], hem)
        if len(el) < hem.min_elements:
            continue
        out.append((el.frames, np.asarray(scene["depth_m"], np.float32), np.asarray(scene["K"], float),
                    edge_spans(scene, el.pixels, lp, ep) >= ep.min_span_fraction))
    return out


def main(argv=None):
    """``python -m operators.hems.scorer DATA_DIR [DATA_DIR ...] OUT.npz``: train the pair scorer on
    every scene file of the folders."""
    import argparse

    from .database import scene_paths

    ap = argparse.ArgumentParser(description="Train the hem-element pair scorer (method learned) from scene files.")
    ap.add_argument("data_dir", nargs="+", help="folders of scene files (`laundry sim generate --scene table`)")
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    paths = [p for d in a.data_dir for p in scene_paths(d)]
    images = training_images(paths, HemParams())
    if not images:
        raise SystemExit(f"{', '.join(a.data_dir)}: no scene files with hem elements")
    scorer = fit_scorer(images, HemParams(), ScorerParams(seed=a.seed))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    save_scorer(scorer, a.out)
    print(f"pair scorer from {len(images)} of {len(paths)} scenes -> {a.out}")


if __name__ == "__main__":
    main()
