"""evaluate.py and bench.py on a few synthetic scenes."""

import numpy as np

from operators.wrinkles import bench
from operators.wrinkles.evaluate import METHODS, check_grasp, evaluate, GraspCheckParams
from operators.wrinkles.synthetic import SceneParams, render_scene, write_dataset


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
    assert len(calls) == 3 * len(METHODS)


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
    r = bench.run(repeats=1, warmup=0)
    assert set(r) == {"224x171", "640x480"}
    assert r["224x171"]["status"] == "ok" and r["224x171"]["median_ms"]["total"] > 0
