"""Leave-one-out evaluation of the hem-element grasp detector (paper 000, sec. VI, Table I).

Every labelled image is once the query, the labelled images of the *other* towels the learning
data: images made by ``evaluation.hems.views`` (several camera poses of one settled towel, sidecar
``source_scene``) leave the learning set together with the query (leave-one-scene-out,
:func:`scene_group`), so no view of the test towel is ever in the database.  A query
succeeds at "best of N" when two of its best N candidates spread the towel.  "Spreads" is judged
by a cheap proxy of the paper's criterion, :func:`edge_proxy_spreads`: the two candidates'
material points (``uv`` at their pixels) lie on one outer edge of the flat towel, at least
``EdgeProxyParams.min_span_fraction`` of its length apart (validated against the physics judge
``evaluation.hems.judge``, docs/experiments/hems.md); rows also report the stricter older proxy
(:func:`proxy_spreads`: within ``corner_radius_m`` of two visible corners sharing an edge) as
``corner5_pct`` / ``corner3_pct``.
``spread_check(scene, poses_world (2,4,4)) -> bool`` replaces the proxy when given (e.g.
``judge.judge_spread_check()``); poses are passed in
the world frame (``T_world_camera @ pose``).

Rows (Table I): ``original`` (all ordered pairs, no clustering; exact max-cosine through a
KD-tree on unit vectors, on ``original_queries`` queries against at most
``original_max_learning`` samples because it costs tens of seconds per image), ``k=<k>``
(sec. V-B), ``fpfh`` (mean Open3D FPFH histogram of the cloth cloud, cosine similarity) and
``spin`` (mean spin image of the hem elements, cosine similarity), ``random`` (a random
learning sample: what voting alone achieves without shape retrieval) and ``chance`` (five random
hem elements of the query: the judge's chance level; ``ceiling_pct`` = queries with any passing
pair of elements), ``oracle`` (voting with the query's own label: the ceiling of voting) and
``learned`` (the second method, ``operators.hems.scorer``: a pair scorer over the same hem
elements, trained on the other folds' images, :func:`learned_row`); diagnostics ``nearest`` (vote
with the placement nearest in true shape) and ``nearest_transfer`` (its label mapped onto the query
by material correspondence, no voting; ``evaluation.hems.nearest``); ``k=<k> local`` (eq. 9 retrieval
at the largest k, the grasp points carried by local alignment, ``HemParams.transfer = "local"``,
``operators.hems.transfer``) and ``nearest_local`` (the same transfer from the placements nearest in
true shape).  ``query_half`` (``--query-half first|second``) takes the queries from one half of the
scene files sorted by name (a dev / held-out split by placement).  Baselines only change the
retrieval of the most similar learning sample; voting is the same for all rows.  The cloth mask
is used to pick the baselines' cloth points (evaluation only).  The learning-set sweep repeats
``k=max(k_values)`` with random learning subsets of the given sizes.  Every row has two judge
columns: ``best5_pct`` / ``best3_pct`` (span >= 0.9, the validated proxy) and ``loose5_pct`` /
``loose3_pct`` (span >= :data:`LOOSE_SPAN` = 0.6, closer to the paper's "two points far apart on
one hem"), plus ``n_queries``.

Run: ``laundry eval hems --data DIR [--k 10 100 ...] [--max-queries N]``: a table, then one JSON line
with one object per row (:data:`ROW_KEYS`: ``method``, ``best5_pct``, ``best3_pct``, ``loose5_pct``,
``loose3_pct``, ``s_per_image``, ``cpu_s_per_image``, ``n_queries``); ``--details PATH`` keeps the rest.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from geometry.camera import back_project

from operators.hems.core import (HemParams, coarse_descriptor, describe_shape, match_sample, posture_vectors,
                                 rank_samples, select_candidates, shape_similarity, transfer_likelihood, unit_rows)
from operators.hems.database import (EdgeProxyParams, LabelParams, cloth_size_m, edge_spans, element_corner_distance_m,
                                     load_scene, prepare_samples, scene_paths, visible_corner_ids)

from .outline import chance_share, element_outline_share


def scene_group(scene: dict) -> str:
    """The settled towel an image shows: the sidecar's ``source_scene`` (views) or the file stem."""
    meta = scene.get("meta") or {}
    return str(meta.get("source_scene") or Path(scene.get("path", "")).stem)


def leave_one_scene_out(groups: np.ndarray, q: int) -> np.ndarray:
    """Learning indices for query ``q``: every image of another towel."""
    return np.nonzero(groups != groups[q])[0]


def proxy_spreads(scene: dict, pixels: np.ndarray, label: LabelParams) -> bool:
    """True when two of the given element pixels are at two visible, adjacent corners."""
    if len(pixels) < 2:
        return False
    d = element_corner_distance_m(scene, np.asarray(pixels, int), label)
    at = d <= label.corner_radius_m                       # (n, 4)
    visible = visible_corner_ids(scene)
    for c in range(4):
        c2 = (c + 1) % 4
        if c in visible and c2 in visible:
            a, b = np.nonzero(at[:, c])[0], np.nonzero(at[:, c2])[0]
            if any(i != j for i in a for j in b):
                return True
    return False


def edge_pairs(scene: dict, pixels: np.ndarray, label: LabelParams,
               edge: EdgeProxyParams = EdgeProxyParams()) -> np.ndarray:
    """(n, n) bool: element pairs on one outer edge at least ``min_span_fraction`` of its length
    apart (:func:`edge_spans`)."""
    return edge_spans(scene, pixels, label, edge) >= edge.min_span_fraction


def best_edge_span(scene: dict, pixels: np.ndarray, label: LabelParams,
                   edge: EdgeProxyParams = EdgeProxyParams()) -> float:
    """Largest :func:`edge_spans` over the pairs of the given pixels (0 with fewer than two)."""
    return float(edge_spans(scene, pixels, label, edge).max()) if len(pixels) >= 2 else 0.0


def edge_proxy_spreads(scene: dict, pixels: np.ndarray, label: LabelParams,
                       edge: EdgeProxyParams = EdgeProxyParams()) -> bool:
    """True when two of the given element pixels lie on one outer edge, far apart along it."""
    return len(pixels) >= 2 and bool(edge_pairs(scene, pixels, label, edge).any())


def spreads(scene, frames, pixels, ranked, n_best, label, spread_check=None, memo=None) -> bool:
    """Do two of the best ``n_best`` candidates spread the towel?  ``memo`` caches the
    ``spread_check`` answer per candidate pair across calls (best of 3 reuses best of 5)."""
    top = ranked[:n_best]
    if spread_check is None:
        return edge_proxy_spreads(scene, pixels[top], label)
    memo = {} if memo is None else memo
    T_wc = np.asarray(scene["T_world_camera"], float)
    for a in range(len(top)):
        for b in range(a + 1, len(top)):
            key = (int(top[a]), int(top[b]))
            if key not in memo:
                memo[key] = bool(spread_check(scene, T_wc[None] @ frames[[top[a], top[b]]]))
            if memo[key]:
                return True
    return False


# ----------------------------------------------------------------------------- baselines

def fpfh_descriptor(scene: dict, voxel_m: float = 0.006) -> np.ndarray:
    """Mean FPFH histogram (Open3D) of the cloth points: the SPRH-like global baseline (c)."""
    import open3d as o3d

    P = back_project(np.asarray(scene["depth_m"], np.float32), scene["K"], organized=True)[0]
    mask = np.asarray(scene.get("cloth_mask", np.isfinite(scene["depth_m"])), bool) & np.isfinite(P[..., 2])
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P[mask].astype(np.float64)))
    pcd = pcd.voxel_down_sample(voxel_m)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel_m, max_nn=30))
    pcd.orient_normals_towards_camera_location(np.zeros(3))
    f = o3d.pipelines.registration.compute_fpfh_feature(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=6 * voxel_m, max_nn=100))
    h = np.asarray(f.data).mean(axis=1)
    return h / max(np.linalg.norm(h), 1e-12)


def spin_descriptor(scene: dict, frames: np.ndarray, bins: int = 8, radius_m: float = 0.2,
                    height_m: float = 0.1, max_points: int = 3000, seed: int = 0) -> np.ndarray:
    """Mean spin image (alpha = distance from the element's normal axis, beta = height along
    it) of the cloth points around every hem element: the spin-image global baseline (d)."""
    P = back_project(np.asarray(scene["depth_m"], np.float32), scene["K"], organized=True)[0]
    mask = np.asarray(scene.get("cloth_mask", np.isfinite(scene["depth_m"])), bool) & np.isfinite(P[..., 2])
    pts = P[mask].astype(np.float64)
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(seed).choice(len(pts), max_points, replace=False)]
    hist = np.zeros((bins, bins))
    for T in frames:
        d = pts - T[:3, 3]
        beta = d @ T[:3, 2]
        alpha = np.sqrt(np.maximum(np.sum(d * d, axis=1) - beta ** 2, 0))
        h, _, _ = np.histogram2d(alpha, beta, bins=bins, range=[[0, radius_m], [-height_m, height_m]])
        hist += h
    h = hist.ravel()
    return h / max(np.linalg.norm(h), 1e-12)


# ----------------------------------------------------------------------------- LOO core

_EVAL_KEYS = ("depth_m", "K", "uv", "cloth_mask", "corner_visible", "corner_ids", "T_world_camera", "size_m",
              "cloth_size_m", "path", "meta", "mesh_vertices", "mesh_uv")


def _evaluation_view(scene: dict) -> dict:
    """The arrays the judges and baselines read (~4 MB per xtion image instead of ~9)."""
    return {k: v for k, v in scene.items() if k in _EVAL_KEYS}


LOOSE_SPAN = 0.6
"""The paper-like judge column: two candidates on one outer edge at least this fraction of it apart."""


def _summary(ok5, ok3, corner5, corner3, spans, times, cpu, n_queries) -> dict:
    """A Table I row from per-query outcomes; ``loose5_pct`` / ``loose3_pct``: the span >= 0.6 judge."""
    n = max(n_queries, 1)
    sp = np.asarray(spans, float).reshape(-1, 2) if spans else np.zeros((0, 2))
    return {"best5_pct": 100.0 * ok5 / n, "best3_pct": 100.0 * ok3 / n,
            "loose5_pct": 100.0 * float((sp[:, 0] >= LOOSE_SPAN).sum()) / n,
            "loose3_pct": 100.0 * float((sp[:, 1] >= LOOSE_SPAN).sum()) / n,
            "corner5_pct": 100.0 * corner5 / n, "corner3_pct": 100.0 * corner3 / n,
            "edge_spans": [[round(a, 3), round(b, 3)] for a, b in sp],
            "s_per_image": float(np.median(times)) if len(times) else 0.0,
            "cpu_s_per_image": float(np.median(cpu)) if len(cpu) else 0.0, "queries": n_queries,
            "n_queries": n_queries}


def _judge_ranked(scene, frames, pix, ranked, label, spread_check):
    """(ok5, ok3, corner5, corner3, (span5, span3)) of one query's ranked candidates."""
    memo: dict = {}
    ok3 = spreads(scene, frames, pix, ranked, 3, label, spread_check, memo)
    ok5 = spreads(scene, frames, pix, ranked, 5, label, spread_check, memo)
    return (ok5, ok3, proxy_spreads(scene, pix[ranked[:5]], label), proxy_spreads(scene, pix[ranked[:3]], label),
            (best_edge_span(scene, pix[ranked[:5]], label), best_edge_span(scene, pix[ranked[:3]], label)))


def _run_queries(samples, scenes, retrieve, params, label, queries, learning_of, spread_check,
                 query_time_s):
    """Leave-one-out over ``queries``; ``retrieve(q, learning) -> best learning index`` or learning
    indices most similar first; the grasp points reach the query by ``params.transfer``
    (``operators.hems.transfer.transfer_likelihood``: eq. 8 voting with the first, or the local
    alignment of the first ``local_samples``)."""
    tally = np.zeros(4)
    times, cpu, spans = [], [], []
    for q in queries:
        t0, c0 = time.perf_counter(), time.process_time()
        learning = learning_of(q)
        order = np.atleast_1d(retrieve(q, learning))
        frames = samples[q].elements.frames
        L = transfer_likelihood(frames, [(samples[i].elements.frames, samples[i].grasp_index) for i in order],
                                params)
        ranked = select_candidates(frames, L, params.n_candidates, params.candidate_separation_m)
        times.append(time.perf_counter() - t0 + query_time_s[q][0])
        cpu.append(time.process_time() - c0 + query_time_s[q][1])
        *flags, span = _judge_ranked(scenes[q], frames, samples[q].elements.pixels, ranked, label, spread_check)
        tally += flags
        spans.append(span)
    return _summary(*tally, spans, times, cpu, len(queries))


def placement_folds(groups: np.ndarray, folds: int, seed: int) -> np.ndarray:
    """Fold of every image, by placement (all images of one settled towel in one fold), seeded."""
    names = np.unique(groups)
    order = np.random.default_rng(seed).permutation(len(names))
    fold_of = {names[k]: int(r % folds) for r, k in enumerate(order)}
    return np.array([fold_of[g] for g in groups])


def learned_row(samples, scenes, params, label, queries, groups, spread_check=None, folds: int = 5,
                seed: int = 0, scorer_params=None, extract_s=None, edge=EdgeProxyParams(),
                unlabelled=()) -> dict:
    """The learned pair scorer (``operators.hems.scorer``) under ``folds``-fold cross-validation by
    placement: each query is ranked by a model trained on the images of the other folds (training
    labels: :func:`edge_spans` >= ``edge.min_span_fraction``).  ``unlabelled``: ``(group, (frames,
    depth_m, K, good))`` of the images without a label pair (no queries, but free training data)."""
    from operators.hems.scorer import ScorerParams, fit_scorer, rank_from_pairs
    sp = scorer_params or ScorerParams(seed=seed)
    extra_groups = np.array([g for g, _ in unlabelled], dtype=groups.dtype if len(groups) else str)
    fold_all = placement_folds(np.concatenate([groups, extra_groups]), folds, seed)
    fold, extra_fold = fold_all[:len(groups)], fold_all[len(groups):]
    good = [edge_spans(scenes[i], s.elements.pixels, label, edge) >= edge.min_span_fraction
            for i, s in enumerate(samples)]
    qset = set(int(q) for q in queries)
    tally = np.zeros(4)
    times, cpu, spans, train_s = [], [], [], []
    for f in range(folds):
        test = [q for q in np.nonzero(fold == f)[0] if int(q) in qset]
        if not test:
            continue
        train = np.nonzero(fold != f)[0]
        t0 = time.perf_counter()
        images = [(samples[i].elements.frames, scenes[i]["depth_m"], scenes[i]["K"], good[i]) for i in train]
        images += [im for (_, im), fx in zip(unlabelled, extra_fold) if fx != f]
        model = fit_scorer(images, params, sp)
        train_s.append(time.perf_counter() - t0)
        for q in test:
            frames = samples[q].elements.frames
            t0, c0 = time.perf_counter(), time.process_time()
            el, pairs, ps = model.score(frames, np.asarray(scenes[q]["depth_m"], np.float32), scenes[q]["K"], params)
            ranked = rank_from_pairs(frames, pairs, ps, params.n_candidates, params.candidate_separation_m, el)
            ex = extract_s[q] if extract_s is not None else (0.0, 0.0)
            times.append(time.perf_counter() - t0 + ex[0])
            cpu.append(time.process_time() - c0 + ex[1])
            *flags, span = _judge_ranked(scenes[q], frames, samples[q].elements.pixels, ranked, label, spread_check)
            tally += flags
            spans.append(span)
    row = _summary(*tally, spans, times, cpu, len(queries))
    row["train_s_per_fold"] = float(np.median(train_s)) if train_s else 0.0
    row["folds"] = folds
    return row


def _chance_row(samples, scenes, label, queries, params, seed):
    """Five distinct random hem elements of the query as the candidates (no retrieval, no voting):
    the chance level of the judge; ``ceiling_pct``: queries where any pair of elements passes."""
    tally = np.zeros(4)
    ceiling = 0
    spans, ceil_spans = [], []
    for q in queries:
        pix = samples[q].elements.pixels
        ranked = np.random.default_rng(seed + 3000 + q).permutation(len(pix))[:params.n_candidates]
        *flags, span = _judge_ranked(scenes[q], samples[q].elements.frames, pix, ranked, label, None)
        tally += flags
        spans.append(span)
        ceiling += edge_proxy_spreads(scenes[q], pix, label)
        ceil_spans.append(best_edge_span(scenes[q], pix, label))
    row = _summary(*tally, spans, [], [], len(queries))
    n = max(len(queries), 1)
    row["ceiling_pct"] = 100.0 * ceiling / n
    row["loose_ceiling_pct"] = 100.0 * float(np.sum(np.asarray(ceil_spans) >= LOOSE_SPAN)) / n
    return row


def _nearest_row(name, samples, scenes, params, label, queries, learning_of, spread_check, extract_s):
    """The ground-truth-nearest diagnostic rows (``evaluation.hems.nearest``); None without meshes
    of one cloth grid."""
    from .nearest import shape_distances, transferred_pair
    meshes = [sc.get("mesh_vertices") for sc in scenes]
    if any(m is None or len(m) == 0 for m in meshes) or len({np.shape(m) for m in meshes}) != 1:
        return None
    dist, sym = shape_distances(np.stack(meshes), scenes[0]["mesh_uv"])

    def nearest(q, learning):
        return learning[np.argsort(dist[q, learning], kind="stable")]
    if name in ("nearest", "nearest_local"):
        pr = replace(params, transfer="local") if name == "nearest_local" else params
        row = _run_queries(samples, scenes, nearest, pr, label, queries, learning_of, spread_check, extract_s)
    else:
        tally, spans = np.zeros(4), []
        for q in queries:
            s = int(nearest(q, learning_of(q))[0])
            pix = samples[q].elements.pixels
            uv = np.asarray(scenes[q]["uv"], float)[pix[:, 1], pix[:, 0]]
            ranked = transferred_pair(uv, cloth_size_m(scenes[q], label), samples[s].grasp_corner_ids, sym[q, s])
            *flags, span = _judge_ranked(scenes[q], samples[q].elements.frames, pix, ranked, label, spread_check)
            tally += flags
            spans.append(span)
        row = _summary(*tally, spans, [], [], len(queries))
    near = dist[np.asarray(queries)][:, :].min(axis=1)
    row["nearest_shape_m"] = float(np.median(near[np.isfinite(near)])) if np.isfinite(near).any() else float("nan")
    return row


def _descriptors(samples, params, extract_s):
    """((D, C), query_time): every sample's clustered descriptor (sec. V-B) and coarse descriptor, and the
    (wall, CPU) seconds of extraction + description per image."""
    descs, coarse, qt = [], [], extract_s.copy()
    for i, s in enumerate(samples):
        t0, c0 = time.perf_counter(), time.process_time()
        descs.append(unit_rows(describe_shape(s.elements.frames, params)))
        qt[i] += (time.perf_counter() - t0, time.process_time() - c0)
        coarse.append(coarse_descriptor(descs[-1], params.coarse_clusters, params.kmeans_seed))
    return (np.stack(descs), np.stack(coarse)), qt


def half_queries(names, all_names, half: str) -> np.ndarray:
    """Indices of ``names`` (the labelled images' file stems) in the ``first`` or ``second`` half of
    ``all_names`` (every scene file's stem) sorted by name: a dev / held-out split by placement."""
    order = sorted(all_names)
    first = set(order[:len(order) // 2])
    if half not in ("first", "second"):
        raise ValueError(f"query half must be 'first' or 'second', got {half!r}")
    return np.array([i for i, nm in enumerate(names) if (nm in first) == (half == "first")], int)


def evaluate(data_dir, k_values=(10, 100, 200, 500, 1000), learning_sizes=(50, 100, 300, 400),
             params: HemParams | None = None, label: LabelParams | None = None,
             max_queries: int | None = None, original_queries: int = 5, original_max_learning: int = 100,
             baselines=("fpfh", "spin", "random", "chance", "oracle", "learned"), spread_check=None, seed: int = 0,
             verbose: bool = True, learned_folds: int = 5, query_half: str | None = None) -> dict:
    """Leave-one-out table (see module docstring).  Returns ``{"rows": [...], "sweep": [...],
    "n_scenes", "n_labelled"}``; each row has method, best5_pct, best3_pct, s_per_image."""
    p = params or HemParams()
    lp = label or LabelParams()
    paths = scene_paths(data_dir)
    samples, rejected = prepare_samples(paths, p, lp)
    by_id = {Path(x).stem: x for x in paths}
    scenes = [_evaluation_view(load_scene(by_id[s.sample_id])) for s in samples]
    n = len(samples)
    groups = np.array([scene_group(sc) for sc in scenes])
    extract_s = np.array([s.extract_s for s in samples]).reshape(-1, 2) if samples else np.zeros((0, 2))
    rng = np.random.default_rng(seed)
    all_q = np.arange(n)
    if query_half:
        all_q = half_queries([s.sample_id for s in samples], [Path(x).stem for x in paths], query_half)
    queries = (all_q if max_queries is None or max_queries >= len(all_q)
               else np.sort(rng.choice(all_q, max_queries, replace=False)))
    out = {"n_scenes": len(paths), "n_labelled": n, "n_towels": int(len(set(groups))), "rows": [], "sweep": []}
    out.update(outline_shares(samples, scenes, lp))
    if n < 2:
        return out

    def log(row):
        out_row = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}
        if verbose:
            print(json.dumps(out_row), flush=True)
        return out_row

    def loo(q):
        return leave_one_scene_out(groups, q)

    # (a) original: all ordered pairs, no clustering
    if original_queries > 0:
        oq = queries[:original_queries]
        cache: dict[int, tuple] = {}

        def vectors(i):
            if i not in cache:
                v = unit_rows(posture_vectors(samples[i].elements.frames, p.alpha_per_m))
                cache[i] = (v, cKDTree(v))
            return cache[i]
        qt = extract_s.copy()

        def retrieve_original(q, learning):
            if len(learning) > original_max_learning:
                learning = np.sort(np.random.default_rng(seed + q).choice(learning, original_max_learning, replace=False))
            vq = unit_rows(posture_vectors(samples[q].elements.frames, p.alpha_per_m))
            sims = []
            for i in learning:
                d, _ = vectors(i)[1].query(vq, k=1, workers=2)
                sims.append(np.mean(1.0 - 0.5 * d ** 2))
            return int(learning[int(np.argmax(sims))])
        row = _run_queries(samples, scenes, retrieve_original, p, lp, oq, loo, spread_check, qt)
        out["rows"].append(log({"method": "original", **row}))
        cache.clear()

    # (b) k-means descriptors (+ the coarse shortlist pass, as the detector does)
    desc_by_k, qtime_by_k = {}, {}
    for k in k_values:
        pk = replace(p, n_clusters=int(k))
        (D, C), qt = _descriptors(samples, pk, extract_s)
        desc_by_k[k], qtime_by_k[k] = (D, C), qt
        agree = []

        def retrieve_k(q, learning, D=D, C=C, pk=pk, agree=agree):
            b, _ = match_sample(D[q], D[learning], C[learning], pk.match_shortlist)
            if pk.match_shortlist > 0 and pk.match_shortlist < len(learning):
                agree.append(b == int(np.argmax(shape_similarity(D[q], D[learning]))))
            return int(learning[b])
        row = _run_queries(samples, scenes, retrieve_k, pk, lp, queries, loo, spread_check, qt)
        row["shortlist_recall"] = float(np.mean(agree)) if agree else 1.0
        out["rows"].append(log({"method": f"k={k}", **row}))

    # (c), (d) baselines
    for name in baselines:
        if name == "chance":
            out["rows"].append(log({"method": "chance", **_chance_row(samples, scenes, lp, queries, p, seed)}))
            continue
        if name == "oracle":
            row = _run_queries(samples, scenes, lambda q, learning: int(q), p, lp, queries, loo, spread_check,
                               extract_s)
            out["rows"].append(log({"method": "oracle", **row}))
            continue
        if name == "learned":
            from operators.hems.scorer import training_images
            used = {s.sample_id for s in samples}
            rest = [x for x in paths if Path(x).stem not in used]
            extra = [(scene_group(load_scene(x)), im) for x in rest for im in training_images([x], p, lp)]
            row = learned_row(samples, scenes, p, lp, queries, groups, spread_check, learned_folds, seed,
                              extract_s=extract_s, unlabelled=extra)
            row["n_unlabelled_train"] = len(extra)
            out["rows"].append(log({"method": "learned", **row}))
            continue
        if name == "local":
            k = max(k_values) if k_values else 1000
            if k not in desc_by_k:
                desc_by_k[k], qtime_by_k[k] = _descriptors(samples, replace(p, n_clusters=int(k)), extract_s)
            (D, C), qt = desc_by_k[k], qtime_by_k[k]
            pl = replace(p, n_clusters=int(k), transfer="local")

            def retrieve_ranked(q, learning, D=D, C=C, pl=pl):
                return rank_samples(D[q], D, C, pl.match_shortlist, learning=learning)[0]
            row = _run_queries(samples, scenes, retrieve_ranked, pl, lp, queries, loo, spread_check, qt)
            out["rows"].append(log({"method": f"k={k} local", **row}))
            continue
        if name in ("nearest", "nearest_transfer", "nearest_local"):
            row = _nearest_row(name, samples, scenes, p, lp, queries, loo, spread_check, extract_s)
            if row is not None:
                out["rows"].append(log({"method": name, **row}))
            continue
        if name == "random":
            def retrieve_random(q, learning):
                return int(np.random.default_rng(seed + 2000 + q).choice(learning))
            row = _run_queries(samples, scenes, retrieve_random, p, lp, queries, loo, spread_check, extract_s)
            out["rows"].append(log({"method": "random", **row}))
            continue
        qt = extract_s.copy()
        G = []
        for i, s in enumerate(samples):
            t0, c0 = time.perf_counter(), time.process_time()
            G.append(fpfh_descriptor(scenes[i]) if name == "fpfh" else spin_descriptor(scenes[i], s.elements.frames))
            qt[i] += (time.perf_counter() - t0, time.process_time() - c0)
        G = np.stack(G)

        def retrieve_g(q, learning, G=G):
            return int(learning[int(np.argmax(G[learning] @ G[q]))])
        row = _run_queries(samples, scenes, retrieve_g, p, lp, queries, loo, spread_check, qt)
        out["rows"].append(log({"method": name, **row}))

    # learning-set sweep at the largest k
    if k_values and learning_sizes:
        k = max(k_values)
        (D, C), qt = desc_by_k[k], qtime_by_k[k]
        pk = replace(p, n_clusters=int(k))
        for size in learning_sizes:
            if size > min(len(loo(q)) for q in queries):
                continue

            def learning_subset(q, size=size):
                return np.sort(np.random.default_rng(seed + 1000 + q).choice(loo(q), size, replace=False))

            def retrieve_k(q, learning, D=D, C=C, pk=pk):
                return int(learning[match_sample(D[q], D[learning], C[learning], pk.match_shortlist)[0]])
            row = _run_queries(samples, scenes, retrieve_k, pk, lp, queries, learning_subset, spread_check, qt)
            out["sweep"].append(log({"method": f"k={k}", "learning": size, **row}))
    out["rejected"] = rejected
    return out


def outline_shares(samples, scenes, label: LabelParams) -> dict:
    """``outline_share_pct``: hem elements of the labelled images within 3 cm of the cloth's outline
    (``evaluation.hems.outline``, pooled); ``outline_chance_pct``: the same for every cloth pixel."""
    on = tot = c_on = c_tot = 0
    for s, sc in zip(samples, scenes):
        if "cloth_mask" not in sc or "uv" not in sc:
            continue
        size = cloth_size_m(sc, label)
        a, b = element_outline_share(sc, s.elements.pixels, size)
        c, d = chance_share(sc, size)
        on, tot, c_on, c_tot = on + a, tot + b, c_on + c, c_tot + d
    return {"outline_share_pct": round(100.0 * on / max(tot, 1), 2),
            "outline_chance_pct": round(100.0 * c_on / max(c_tot, 1), 2)}


ROW_KEYS = ("method", "best5_pct", "best3_pct", "loose5_pct", "loose3_pct", "s_per_image", "cpu_s_per_image",
            "n_queries")
"""What each row of ``laundry eval hems``'s JSON line holds (``evaluate`` returns more: per-query edge
spans, the corner-proxy columns, ``shortlist_recall`` ...; ``--details PATH`` writes all of it)."""


def compact(result: dict) -> dict:
    """The result of :func:`evaluate` as ``laundry eval hems`` prints it: one small object per row
    (:data:`ROW_KEYS`; sweep rows are named ``k=K n=SIZE``), and the data set's figures."""
    rows = []
    for r in result["rows"] + result["sweep"]:
        row = {k: (round(r[k], 3 if k.startswith(("s_", "cpu_")) else 1) if isinstance(r.get(k), float) else r.get(k))
               for k in ROW_KEYS if k in r}
        if "learning" in r:
            row["method"] = f"{r['method']} n={r['learning']}"
        rows.append(row)
    keep = ("n_scenes", "n_labelled", "n_towels", "outline_share_pct", "outline_chance_pct", "rejected")
    return {**{k: result[k] for k in keep if k in result}, "rows": rows}


def format_table(result: dict) -> str:
    """The table of :func:`compact`'s (or :func:`evaluate`'s) result; best 5 / best 3: the validated edge
    proxy (span >= 0.9), span .6: the paper-like judge."""
    lines = [f"images {result['n_scenes']}, labelled {result['n_labelled']}, towels {result.get('n_towels', '?')}, "
             f"hem elements within 3 cm of the outline {result.get('outline_share_pct', float('nan')):.1f} % "
             f"(cloth pixels {result.get('outline_chance_pct', float('nan')):.1f} %)",
             f"{'method':<16}{'best5 %':>9}{'best3 %':>9}{'span.6 5 %':>11}{'span.6 3 %':>11}"
             f"{'s/image':>10}{'cpu s':>8}{'queries':>9}"]
    nan = float("nan")
    for r in result["rows"] + result.get("sweep", []):
        name = r["method"] + (f" n={r['learning']}" if "learning" in r else "")
        lines.append(f"{name:<16}{r['best5_pct']:>9.1f}{r['best3_pct']:>9.1f}{r.get('loose5_pct', nan):>11.1f}"
                     f"{r.get('loose3_pct', nan):>11.1f}{r['s_per_image']:>10.3f}"
                     f"{r.get('cpu_s_per_image', 0.0):>8.3f}{r['n_queries']:>9}")
    return "\n".join(lines)


COMMON = ("data", "seed")


def add_arguments(ap) -> None:
    """``laundry eval hems``'s own options (the common ones: ``pipeline.measure``)."""
    ap.add_argument("--k", type=int, nargs="*", default=[10, 100, 200, 500, 1000])
    ap.add_argument("--learning", type=int, nargs="*", default=[50, 100, 300, 400])
    ap.add_argument("--max-queries", type=int, default=None)
    ap.add_argument("--original-queries", type=int, default=5)
    ap.add_argument("--baselines", nargs="*", default=["fpfh", "spin", "random", "chance", "oracle", "learned"],
                    help="extra rows: fpfh, spin (retrieval baselines), random (a random learning sample), chance "
                         "(five random elements), oracle (the query's own label), learned (the pair scorer, "
                         "cross-validated by placement), nearest / nearest_transfer (diagnostics: the "
                         "placement nearest in true shape, voted / mapped; evaluation.hems.nearest), local "
                         "(k = max --k, or 1000, with transfer local: operators.hems.transfer), nearest_local "
                         "(the placements nearest in true shape with transfer local)")
    ap.add_argument("--query-half", choices=["first", "second"], default=None,
                    help="queries only from the first / second half of the scene files sorted by name "
                         "(a dev / held-out split by placement; the learning data stay all other images)")
    ap.add_argument("--learned-folds", type=int, default=5, help="folds by placement for the learned row")
    ap.add_argument("--sim-check", action="store_true",
                    help="judge spreading with the physics judge (evaluation.hems.judge, ~20-60 s per pair)")
    ap.add_argument("--details", default=None, metavar="PATH",
                    help="also write the whole result (per-query edge spans, corner-proxy columns ...) as JSON")


def run(a) -> dict:
    if not a.data or len(a.data) != 1:
        raise SystemExit("laundry eval hems: --data takes one folder of labelled images "
                         "(`laundry sim generate --scene table`, or views of them: evaluation.hems.views)")
    from .judge import judge_spread_check
    result = evaluate(a.data[0], a.k, a.learning, max_queries=a.max_queries,
                      original_queries=a.original_queries, baselines=a.baselines, verbose=False,
                      spread_check=judge_spread_check() if a.sim_check else None, seed=a.seed,
                      learned_folds=a.learned_folds, query_half=a.query_half)
    if a.details:
        Path(a.details).parent.mkdir(parents=True, exist_ok=True)
        Path(a.details).write_text(json.dumps(result, default=float) + "\n")
    return compact(result)


if __name__ == "__main__":
    import sys

    from pipeline.measure import execute

    raise SystemExit(execute("eval", "hems", sys.modules[__name__], sys.argv[1:]))
