"""The hem detector's faster formulations give the same outputs as the plain ones they replace
(``laundry bench hems`` times them): hole filling, per-column NaN medians, the jump test, blocked
shape similarity; and the whole detection on a towel scene is unchanged by the blocked matching."""

import warnings

import numpy as np
from scipy import ndimage

from evaluation.hems.scenes import make_towel_scene
from operators.hems import core, elements, matching
from operators.hems.params import HemParams

_DIRS = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]])


def _shift(img, du, dv, fill):
    H, W = img.shape
    out = np.full_like(img, fill)
    out[max(0, -dv):min(H, H - dv), max(0, -du):min(W, W - du)] = \
        img[max(0, dv):min(H, H + dv), max(0, du):min(W, W + du)]
    return out


def plain_hem_pixels(d, params, above=None):
    """The jump test written out one shifted copy per direction (the reference)."""
    d = d.astype(np.float32)
    valid = np.isfinite(d)
    if above is not None:
        valid &= above
        below = (~above).astype(np.float32)
    s = params.neighbour_offset_px
    count = np.zeros(d.shape, np.int16)
    out = np.zeros(d.shape + (2,), np.float32)
    with np.errstate(invalid="ignore"):
        for du, dv in _DIRS:
            nb = _shift(d, du * s, dv * s, np.inf)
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


def test_fill_holes_is_scipys():
    rng = np.random.default_rng(0)
    for density in (0.2, 0.5, 0.7, 0.9):
        m = ndimage.binary_opening(rng.random((60, 80)) < density)
        assert np.array_equal(elements.fill_holes(m), ndimage.binary_fill_holes(m))
    for m in (np.zeros((5, 7), bool), np.ones((5, 7), bool)):
        assert np.array_equal(elements.fill_holes(m), ndimage.binary_fill_holes(m))


def test_column_nanmedian_is_numpys():
    rng = np.random.default_rng(1)
    r = rng.normal(size=(41, 30)).astype(np.float32)
    r[rng.random(r.shape) < 0.4] = np.nan
    r[:, 3] = np.nan                                  # a column without data
    r[:-1, 4] = np.nan                                # one value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # all-NaN column
        ref = np.nanmedian(r, axis=0)
    got = elements.column_nanmedian(r)
    assert got.dtype == ref.dtype and np.array_equal(got, ref, equal_nan=True)


def test_jump_test_is_the_shifted_copies_one():
    p = HemParams()
    scene = make_towel_scene(5)
    d = elements.prepare_depth(scene["depth_m"], p)
    d[10:20, 30:45] = np.nan                          # missing data counts as far
    above = np.isfinite(d) & (np.random.default_rng(2).random(d.shape) < 0.9)
    for a in (None, above):
        for got, ref in zip(elements.hem_pixels(d, p, a), plain_hem_pixels(d, p, a)):
            assert got.dtype == ref.dtype and np.array_equal(got, ref)


def test_blocked_similarity_is_one_product_per_sample():
    rng = np.random.default_rng(3)
    q = matching.unit_rows(rng.normal(size=(200, 6)))
    db = matching.unit_rows(rng.normal(size=(37, 50, 6)))
    per_sample = np.array([float((b @ q.T).max(axis=0).mean()) for b in db], np.float32)
    assert np.array_equal(matching.shape_similarity(q, db), per_sample)
    assert np.array_equal(matching.shape_similarity(q, list(db)), per_sample)


def test_detection_is_unchanged_by_the_block_size(monkeypatch):
    from operators.hems.database import Sample, build_database

    p = HemParams(n_clusters=60, coarse_clusters=10, max_pairs_for_clustering=2000, match_shortlist=3)
    samples = []
    for seed in range(6):
        sc = make_towel_scene(seed)
        el = core.extract_hem_elements(sc["depth_m"], sc["K"], p)
        samples.append(Sample(f"s{seed}", el, (0, len(el) - 1), (0, 1)))
    db = build_database(samples, p)
    q = make_towel_scene(11)
    a = core.HemGraspDetector(db, p).detect(q["depth_m"], q["K"])
    monkeypatch.setattr(matching, "_BLOCK_PRODUCTS", 1)              # one sample per product
    b = core.HemGraspDetector(db, p).detect(q["depth_m"], q["K"])
    assert a.status == b.status == "ok"
    assert a.matched_sample_id == b.matched_sample_id and a.similarity == b.similarity
    assert np.array_equal(a.grasp_poses, b.grasp_poses) and np.array_equal(a.likelihood, b.likelihood)
