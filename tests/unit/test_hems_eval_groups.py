"""Leave-one-scene-out: views of one towel never serve as learning data for each other."""

import json
import shutil

import numpy as np

from operators.hems import core
from evaluation.hems.evaluate import evaluate, leave_one_scene_out, scene_group
from evaluation.hems.scenes import save_scenes

FAST = core.HemParams(n_clusters=20, coarse_clusters=5, match_shortlist=4, max_pairs_for_clustering=2000,
                      element_spacing_m=0.02)


def test_scene_group_and_learning_indices():
    assert scene_group({"path": "/x/scene_00007.npz", "meta": {}}) == "scene_00007"
    assert scene_group({"path": "/x/scene_00007_v03.npz", "meta": {"source_scene": "scene_00007"}}) == "scene_00007"
    groups = np.array(["a", "a", "b", "c", "b"])
    assert leave_one_scene_out(groups, 0).tolist() == [2, 3, 4]
    assert leave_one_scene_out(groups, 4).tolist() == [0, 1, 3]


def test_views_leave_together(tmp_path, monkeypatch):
    src = save_scenes(tmp_path / "src", range(4))
    out = tmp_path / "views"
    out.mkdir()
    for p in src:            # two identical "views" per towel: a leaked twin would always be retrieved
        for v in range(2):
            shutil.copyfile(p, out / f"{p.stem}_v{v:02d}.npz")
            (out / f"{p.stem}_v{v:02d}.json").write_text(json.dumps({"source_scene": p.stem, "view": v}))
    from evaluation.hems import evaluate as ev
    sizes = []
    real = ev.match_sample

    def recording(query, descriptors, *a, **kw):
        sizes.append(len(descriptors))
        return real(query, descriptors, *a, **kw)
    monkeypatch.setattr(ev, "match_sample", recording)
    seen = []

    def judge(scene, poses_world):
        seen.append(scene_group(scene))
        return False
    res = evaluate(out, k_values=(10,), learning_sizes=(), params=FAST, original_queries=0, baselines=(),
                   verbose=False, spread_check=judge)
    assert res["n_scenes"] == 8 and res["n_towels"] == res["n_labelled"] // 2
    assert res["rows"][0]["cpu_s_per_image"] > 0
    assert sizes and set(sizes) == {res["n_labelled"] - 2}      # both views of the query's towel left out
