"""The learned grasp-pair scorer: the hem operator's second method (``HemParams.method = "learned"``).

Beyond paper 000: instead of retrieving one similar learning image and voting with its labelled
grasp transforms (sec. IV-C), two boosted-tree classifiers score the input's own hem elements
(sec. III-A), trained on the simulator's free labels:

1. **unary** -- for every element, "is one end of a grasp pair that spreads the towel": features
   :func:`element_features` (the element's place in the layout of all elements, its neighbours in
   its own frame, a height patch around it, its frame's tilt);
2. **pair** -- for the ``shortlist`` best elements of stage 1, every pair (i, j): the eq. 2
   relative posture of j seen from i and of i seen from j, their distance (absolute and over the
   layout's size) and both elements' features and unary scores (:func:`pair_features`).

Candidates: pairs in descending pair score give their two elements in turn (3 cm suppression),
until ``n_candidates``: the best pair is candidates 1 and 2.  Training labels
(:func:`training_rows`): a pair is positive when its two material points lie on one outer edge of
the flat towel at least ``EdgeProxyParams.min_span_fraction`` of its length apart (the judge of
``laundry eval hems``), an element when it belongs to such a pair.

The model file is one ``.npz`` of plain arrays (no pickle; format in :func:`save_scorer`): each
classifier is scikit-learn's ``HistGradientBoostingClassifier``, its trees exported as node
arrays and evaluated here with numpy (:class:`TreeEnsemble`), so loading needs no
scikit-learn and runs no code from the file.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from .frames import euler_xyz, invert_frames
from .params import HemParams

FORMAT = "laundry.hems.scorer/1"
_DIRECTIONS = np.deg2rad(np.arange(0.0, 180.0, 22.5))
_PATCH = np.array([-0.03, -0.015, 0.0, 0.015, 0.03])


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
    n_trees: int = 200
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
                     sp: ScorerParams = ScorerParams()) -> np.ndarray:
    """(N, F) float32 features of every hem element (see the module docstring)."""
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
                           *feats_nb, patch, R[:, :, 2], R[:, 2, :2], glob], axis=1).astype(np.float32)


def pair_features(frames: np.ndarray, feats: np.ndarray, unary: np.ndarray, i: np.ndarray, j: np.ndarray,
                  alpha_per_m: float) -> np.ndarray:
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
                           unary[i, None], unary[j, None], feats[i], feats[j]], axis=1).astype(np.float32)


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
        feats = element_features(frames, depth_m, K, self.params)
        unary = self.unary.predict(feats)
        i, j = shortlist_pairs(unary, self.params.shortlist)
        ps = self.pair.predict(pair_features(frames, feats, unary, i, j, hem.alpha_per_m))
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
    feats = [element_features(f, d, K, sp) for f, d, K, _ in images]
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
        Xp.append(pair_features(frames, feats[k], us, i[sel], j[sel], hem.alpha_per_m))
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
    """``python -m operators.hems.scorer DATA_DIR OUT.npz``: train the pair scorer on every scene file."""
    import argparse

    from .database import scene_paths

    ap = argparse.ArgumentParser(description="Train the hem-element pair scorer (method learned) from scene files.")
    ap.add_argument("data_dir")
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    paths = scene_paths(a.data_dir)
    images = training_images(paths, HemParams())
    if not images:
        raise SystemExit(f"{a.data_dir}: no scene files with hem elements")
    scorer = fit_scorer(images, HemParams(), ScorerParams(seed=a.seed))
    save_scorer(scorer, a.out)
    print(f"pair scorer from {len(images)} of {len(paths)} scenes -> {a.out}")


if __name__ == "__main__":
    main()
