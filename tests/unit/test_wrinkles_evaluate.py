"""evaluate.py and bench.py on a few synthetic scenes."""

import numpy as np

from evaluation.wrinkles import bench
from evaluation.wrinkles.evaluate import METHODS, check_grasp, evaluate, GraspCheckParams
from evaluation.wrinkles.scenes import SceneParams, render_scene, write_dataset


def test_evaluate_reports_every_method_and_calls_physics_hook(tmp_path):
    write_dataset(tmp_path, 3, seed=7)
    calls = []

    def physics(scene_path, T_world_grasp):
        assert str(scene_path).endswith(".npz")
        calls.append(T_world_grasp)
        return bool(T_world_grasp[2, 3] > 0.0)

    r = evaluate(tmp_path, physics_check=physics)
    assert r["frames"] == 3 and set(r["methods"]) == set(METHODS)
    for m in r["methods"].values():
        assert 0.0 <= m["success"] <= 1.0 and m["physics_success"] == 1.0
    # one call per distinct pose: ours and the paper's rule often pick the same one
    assert 3 * (len(METHODS) - 1) <= len(calls) <= 3 * len(METHODS)


def test_main_prints_table_and_json_per_folder_group(tmp_path, capsys):
    import json

    from pipeline.cli import main

    for name, seed in (("towel_a", 3), ("towel_b", 5)):
        write_dataset(tmp_path / "parent" / name, 2, seed=seed)
    cache = tmp_path / "cache.jsonl"
    assert main(["eval", "wrinkles", "--data", str(tmp_path / "parent"), "--cache", str(cache)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["cloth", "method", "physics", "geometric", "n"]
    rows = [l.split() for l in out[1:-1] if not l.strip().startswith("statuses")]
    assert {(r[0], r[1]) for r in rows} >= {(g, m) for g in ("towel_a", "towel_b", "all") for m in METHODS}
    j = json.loads(out[-1])
    assert j["eval"] == "wrinkles" and j["groups"]["all"]["frames"] == 4
    assert j["groups"]["towel_a"]["methods"]["wrinkles"]["n"] == 2
    assert len(cache.read_text().splitlines()) == 4
    # several folders; the cache answers without recomputing
    assert main(["eval", "wrinkles", "--data", str(tmp_path / "parent" / "towel_a"),
                 str(tmp_path / "parent" / "towel_b"), "--cache", str(cache)]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["groups"]["all"] == j["groups"]["all"]
    assert len(cache.read_text().splitlines()) == 4
    # a row computed by other code (its digest in the key differs) is computed again
    lines = [json.loads(l) for l in cache.read_text().splitlines()]
    assert all(" code=" in c["key"] for c in lines)
    c0 = lines[0]
    c0["key"] = c0["key"].replace(" code=", " code=0", 1)
    cache.write_text("".join(json.dumps(c) + "\n" for c in [c0] + lines[1:]))
    assert main(["eval", "wrinkles", "--data", str(tmp_path / "parent"), "--cache", str(cache)]) == 0
    capsys.readouterr()
    assert len(cache.read_text().splitlines()) == 5


def test_check_grasp_geometry():
    s = render_scene(SceneParams(seed=2))
    T_wc = s["T_world_camera"]
    # a grasp on the crest of ridge 0 (centre (-0.08, 0.04), 20 deg), along it and across it
    top_z = 0.01 + 0.008 + 0.045
    for angle_deg, axis_ok in ((20.0, True), (110.0, False)):
        a = np.deg2rad(angle_deg)
        T_w = np.eye(4)
        T_w[:3, 0] = [np.cos(a), np.sin(a), 0]
        T_w[:3, 2] = [0, 0, -1]
        T_w[:3, 1] = np.cross(T_w[:3, 2], T_w[:3, 0])
        T_w[:3, 3] = [-0.08, 0.04, top_z]
        c = check_grasp(np.linalg.inv(T_wc) @ T_w, s, GraspCheckParams())
        assert c["on_cloth"] and c["on_ridge"] and c["axis_ok"] == axis_ok
        # along the ridge the fingers sit either side of it (tall); across, both sit on the crest
        assert c["tall_ok"] == axis_ok and c["success"] == axis_ok


def test_bench_runs():
    r = bench.measure(repeats=1, warmup=0)
    assert set(r) == {"224x171", "640x480"}
    assert r["224x171"]["status"] == "ok" and r["224x171"]["median_ms"]["total"] > 0
