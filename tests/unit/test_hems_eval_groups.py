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


def test_eval_hems_prints_a_table_and_a_compact_json_line_last(tmp_path):
    """``laundry eval hems --data DIR``: the last line is JSON with one small object per row."""
    import os
    import subprocess
    import sys

    from evaluation.hems.evaluate import ROW_KEYS

    save_scenes(tmp_path / "scenes", range(6))
    details = tmp_path / "details.json"
    out = subprocess.run([sys.executable, "-m", "pipeline", "eval", "hems", "--data", str(tmp_path / "scenes"),
                          "--k", "10", "--learning", "3", "--original-queries", "0", "--baselines", "chance", "random",
                          "--details", str(details)], capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    line = json.loads(lines[-1])
    assert line["eval"] == "hems" and line["n_scenes"] == 6
    assert [r["method"] for r in line["rows"]] == ["k=10", "chance", "random", "k=10 n=3"]
    for r in line["rows"]:
        assert set(r) <= set(ROW_KEYS) and {"method", "best5_pct", "best3_pct", "s_per_image", "n_queries"} <= set(r)
        assert 0 <= r["best5_pct"] <= 100 and r["n_queries"] == line["n_labelled"]
    assert len(lines[-1]) < 200 * len(line["rows"]) + 300                # no per-query lists
    assert any(ln.startswith("method") for ln in lines[:-1])             # the table before it
    assert "edge_spans" in json.loads(details.read_text())["rows"][0]    # the whole result kept aside


def test_query_halves_split_placements_by_sorted_name():
    from evaluation.hems.evaluate import half_queries
    names = ["c", "a", "f", "d"]                       # labelled images; "b" and "e" have no label
    every = ["f", "e", "d", "c", "b", "a"]
    assert half_queries(names, every, "first").tolist() == [0, 1]
    assert half_queries(names, every, "second").tolist() == [2, 3]
    import pytest
    with pytest.raises(ValueError, match="half"):
        half_queries(names, every, "dev")
