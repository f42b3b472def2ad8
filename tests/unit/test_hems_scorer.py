"""The learned pair scorer (method learned): tree export, training, file round trip, the detector."""

from dataclasses import replace

import numpy as np
import pytest

from operators.hems import core
from operators.hems.database import EdgeProxyParams, LabelParams, edge_spans
from operators.hems.scorer import (ScorerParams, TreeEnsemble, fit_scorer, load_scorer, rank_from_pairs,
                                   save_scorer)
from evaluation.hems.scenes import make_towel_scene

HEM = core.HemParams(element_spacing_m=0.015)
SP = ScorerParams(n_trees=40, shortlist=24)


def _image(seed):
    scene = make_towel_scene(seed)
    el = core.extract_hem_elements(scene["depth_m"], scene["K"], HEM)
    good = edge_spans(scene, el.pixels, LabelParams(), EdgeProxyParams()) >= 0.9
    return scene, el, (el.frames, np.asarray(scene["depth_m"], np.float32), scene["K"], good)


@pytest.fixture(scope="module")
def trained():
    data = [_image(s) for s in range(16)]
    return fit_scorer([d[2] for d in data], HEM, SP)


def test_exported_trees_predict_as_scikit_learn():
    from sklearn.ensemble import HistGradientBoostingClassifier
    rng = np.random.default_rng(0)
    X = rng.normal(size=(1500, 12))
    y = (X[:, 0] + X[:, 1] * X[:, 2] + 0.3 * rng.normal(size=1500) > 0.4).astype(int)
    m = HistGradientBoostingClassifier(max_iter=30, max_leaf_nodes=15, early_stopping=False).fit(X[:1000], y[:1000])
    t = TreeEnsemble.from_sklearn(m)
    assert np.allclose(t.predict(X[1000:]), m.predict_proba(X[1000:])[:, 1], atol=1e-9)


def test_training_is_seeded_and_the_file_round_trips(trained, tmp_path):
    again = fit_scorer([_image(s)[2] for s in range(16)], HEM, SP)
    assert np.array_equal(again.pair.threshold, trained.pair.threshold)
    path = tmp_path / "scorer.npz"
    save_scorer(trained, path)
    assert path.stat().st_size < 3_000_000
    loaded = load_scorer(path)
    _, el, (frames, depth, K, _) = _image(100)
    a, b = trained.score(frames, depth, K, HEM), loaded.score(frames, depth, K, HEM)
    assert np.allclose(a[0], b[0]) and np.array_equal(a[1], b[1]) and np.allclose(a[2], b[2])
    bad = tmp_path / "bad.npz"
    np.savez(bad, format=np.array("something else"))
    with pytest.raises(ValueError, match="bad.npz"):
        load_scorer(bad)


def test_held_out_towels_rank_a_spreading_pair_first_more_often_than_chance(trained):
    hits = chance = 0
    for seed in range(200, 212):
        _, el, (frames, depth, K, good) = _image(seed)
        L, pairs, ps = trained.score(frames, depth, K, HEM)
        r = rank_from_pairs(frames, pairs, ps, 5, 0.03, L)
        assert len(r) == 5 and len(set(r.tolist())) == 5
        hits += bool(good[np.ix_(r, r)].any())
        rc = np.random.default_rng(seed).permutation(len(frames))[:5]
        chance += bool(good[np.ix_(rc, rc)].any())
    assert hits >= 6 and hits > chance + 3


def test_the_detector_runs_method_learned(trained):
    scene = make_towel_scene(300)
    det = core.HemGraspDetector(None, replace(HEM, method="learned"), trained)
    res = det.detect(scene["depth_m"], scene["K"])
    assert res.status == "ok" and res.grasp_poses.shape == (5, 4, 4)
    assert res.likelihood.shape == scene["depth_m"].shape and 0 <= res.likelihood.max() <= 1
    assert "score_s" in res.timings_s and res.matched_sample_id == ""
    none = core.HemGraspDetector(None, replace(HEM, method="learned")).detect(scene["depth_m"], scene["K"])
    assert none.status == "no_model" and len(none.grasp_poses) == 0


def test_the_packaged_model_loads_and_ranks():
    from operators.hems.scorer import DEFAULT_MODEL
    scene = make_towel_scene(301)
    det = core.HemGraspDetector(None, replace(core.HemParams(), method="learned"), load_scorer(DEFAULT_MODEL))
    res = det.detect(scene["depth_m"], scene["K"])
    assert res.status == "ok" and 2 <= len(res.grasp_poses) <= 5
