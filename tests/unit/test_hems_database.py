"""Learning database (train / save / load), likelihood normalisation and leave-one-out evaluation."""

import numpy as np
import pytest

from operators.hems import core
from operators.hems.database import LabelParams, label_scene, load_database, save_database, train
from evaluation.hems.evaluate import evaluate, format_table, proxy_spreads
from evaluation.hems.scenes import make_towel_scene, save_scenes

PARAMS = core.HemParams(n_clusters=50, coarse_clusters=10, match_shortlist=4, max_pairs_for_clustering=5000)
FAST = core.HemParams(n_clusters=20, coarse_clusters=5, match_shortlist=4, max_pairs_for_clustering=2000,
                      element_spacing_m=0.02)


@pytest.fixture(scope="module")
def learning_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("hems_scenes")
    save_scenes(d, range(24))
    save_scenes(d / "crumpled", range(900, 902), crumpled=True)   # not in d itself
    return d


@pytest.fixture(scope="module")
def database(learning_dir):
    return train(learning_dir, PARAMS)


def test_labels_are_adjacent_visible_corners():
    scene = make_towel_scene(5)
    el = core.extract_hem_elements(scene["depth_m"], scene["K"])
    (i, j), (ci, cj) = label_scene(scene, el, LabelParams())
    assert (cj - ci) % 4 == 1 and scene["corner_visible"][ci] and scene["corner_visible"][cj]
    assert proxy_spreads(scene, el.pixels[[i, j]], LabelParams())
    assert not proxy_spreads(scene, el.pixels[[i, i]], LabelParams())
    crumpled = make_towel_scene(901, crumpled=True)
    assert label_scene(crumpled, core.extract_hem_elements(crumpled["depth_m"], crumpled["K"]), LabelParams()) is None


def test_train_save_load_round_trip(database, tmp_path):
    db = database
    assert 16 <= len(db) <= 24
    assert db.descriptors.shape == (len(db), 50, 6) and db.coarse_descriptors.shape == (len(db), 10, 6)
    assert np.allclose(np.linalg.norm(db.descriptors, axis=2), 1, atol=1e-5)
    path = tmp_path / "hems_db.npz"
    save_database(db, path)
    assert path.stat().st_size < 2_000_000
    db2 = load_database(path)
    assert list(db2.sample_ids) == list(db.sample_ids)
    assert np.array_equal(db2.grasp_index, db.grasp_index) and np.array_equal(db2.element_offsets, db.element_offsets)
    assert np.allclose(db2.elements, db.elements, atol=1e-6) and db2.params == db.params
    scene = make_towel_scene(1234)
    a = core.HemGraspDetector(db).detect(scene["depth_m"], scene["K"])
    b = core.HemGraspDetector(db2).detect(scene["depth_m"], scene["K"])
    assert a.status == b.status == "ok" and a.matched_sample_id == b.matched_sample_id
    assert a.grasp_poses.shape[1:] == (4, 4) and len(a.grasp_poses) == 5
    assert set(a.timings_s) >= {"extract_s", "describe_s", "match_s", "vote_s", "total_s"}


def test_crumpled_towels_get_low_likelihood_everywhere(database):
    """No visible corner -> no confident point: the vote fraction stays below what towels with
    visible corners reach (normalisation of core.vote_grasp_likelihood)."""
    det = core.HemGraspDetector(database)
    good, crumpled = [], []
    for seed in range(100, 106):
        s = make_towel_scene(seed)
        good.append(det.detect(s["depth_m"], s["K"]).likelihood.max())
    for seed in range(200, 206):
        s = make_towel_scene(seed, crumpled=True)
        r = det.detect(s["depth_m"], s["K"])
        assert r.status == "ok"
        crumpled.append(r.likelihood.max())
    print("max likelihood, visible corners:", np.round(good, 3), "crumpled:", np.round(crumpled, 3))
    assert max(crumpled) < 0.2
    assert np.median(good) > 1.5 * np.median(crumpled)


def test_leave_one_out_table(tmp_path):
    save_scenes(tmp_path, range(10))
    res = evaluate(tmp_path, k_values=(10, 20), learning_sizes=(5,), params=FAST, max_queries=4,
                   original_queries=1, original_max_learning=3, baselines=("fpfh", "spin", "random"),
                   verbose=False)
    methods = [r["method"] for r in res["rows"]]
    assert methods == ["original", "k=10", "k=20", "fpfh", "spin", "random"]
    for r in res["rows"] + res["sweep"]:
        assert 0 <= r["best3_pct"] <= r["best5_pct"] <= 100 and r["s_per_image"] > 0
    assert res["sweep"][0]["learning"] == 5
    assert "k=20" in format_table(res)
    # spread_check hook replaces the proxy
    calls = []

    def never(scene, poses_world):
        calls.append(poses_world.shape)
        return False
    res2 = evaluate(tmp_path, k_values=(10,), learning_sizes=(), params=FAST, max_queries=2,
                    original_queries=0, baselines=(), spread_check=never, verbose=False)
    assert res2["rows"][0]["best5_pct"] == 0 and calls and calls[0] == (2, 4, 4)


def test_oracle_chance_and_learned_rows(tmp_path):
    save_scenes(tmp_path, range(12))
    res = evaluate(tmp_path, k_values=(), learning_sizes=(), params=FAST, original_queries=0,
                   baselines=("chance", "oracle", "learned"), verbose=False, learned_folds=3)
    rows = {r["method"]: r for r in res["rows"]}
    assert list(rows) == ["chance", "oracle", "learned"]
    for r in rows.values():
        assert 0 <= r["best3_pct"] <= r["best5_pct"] <= r["loose5_pct"] <= 100
        assert r["best3_pct"] <= r["loose3_pct"] and r["n_queries"] == res["n_labelled"]
    assert rows["oracle"]["best5_pct"] >= rows["chance"]["best5_pct"]
    assert rows["learned"]["folds"] == 3 and rows["learned"]["s_per_image"] > 0
    assert "span.6 5 %" in format_table(res)
