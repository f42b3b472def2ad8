"""evaluate() over scenes in the simulator's file format (written here from synthetic frames)."""

import json
from dataclasses import asdict

import numpy as np

from evaluation.washer.evaluate import evaluate, scene_truth, write_synthetic_scenes
from operators.washer.geometry import synthetic_scene


def write_scene(folder, index, seed, with_cloth):
    s = synthetic_scene(seed, with_cloth=with_cloth)
    yaw, centre = np.pi + 0.1, np.array([0.9, 0.02, 0.0])
    c, sn = np.cos(yaw), np.sin(yaw)
    T_world_washer = np.eye(4)
    T_world_washer[:3, :3] = [[c, -sn, 0], [sn, c, 0], [0, 0, 1]]
    T_world_washer[:3, 3] = centre
    T_world_camera = T_world_washer @ np.linalg.inv(s.T_camera_washer)
    folder.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(folder / f"scene_{index:05d}.npz", depth_m=s.depth_m, K=s.K, T_world_camera=T_world_camera,
                        cloth_mask=s.cloth_mask)
    meta = {"format": "laundry-sim-scene/1", "scene": "washer", "seed": seed, "has_cloth": with_cloth,
            "scene_params": {"washer": asdict(s.geometry), "yaw_rad": yaw, "center_m": centre.tolist()}}
    (folder / f"scene_{index:05d}.json").write_text(json.dumps(meta))
    return s, T_world_camera, meta


def test_scene_truth_inverts_the_file_pose(tmp_path):
    s, T_wc, meta = write_scene(tmp_path, 0, 1, True)
    assert np.allclose(scene_truth(meta, T_wc), s.T_camera_washer, atol=1e-9)


def test_evaluate_reports_goals_on_cloth_and_empty_scenes(tmp_path):
    write_synthetic_scenes(tmp_path, 2, seed=2)
    s = evaluate(tmp_path, offsets=1, verbose=False)
    assert s["scenes"] == 2 and s["registration_trials"] == 2
    assert s["registration_success"] == 1.0
    assert s["iou_mean"] > 0.85
    assert s["no_cloth_recognised"] == 1.0
    assert s["recovery_success"] is None          # physics hook off
    assert set(s["goals_met"]) == {"registration_success", "iou_mean", "no_cloth_recognised", "recovery_success"}
    assert set(s["by_cloth"]) == {"cloth", "none"}          # per cloth type (synthetic scenes name none)
    for b in s["by_cloth"].values():
        assert set(s["goals_met"]) <= set(b)
    assert s["by_cloth"]["none"]["no_cloth_recognised"] == 1.0 and s["by_cloth"]["none"]["iou_mean"] is None



def test_evaluate_cache_keeps_rows_and_skips_scenes_done(tmp_path):
    data = write_synthetic_scenes(tmp_path / "data", 2, seed=2)
    cache = tmp_path / "rows.jsonl"
    s1 = evaluate(data, offsets=0, verbose=False, cache=cache)
    lines = cache.read_text().splitlines()
    assert len(lines) == 2 and all("path" in json.loads(x) for x in lines)
    s2 = evaluate(data, offsets=0, verbose=False, cache=cache)      # every scene from the cache
    assert len(cache.read_text().splitlines()) == 2
    assert s2["iou_mean"] == s1["iou_mean"] and s2["recovery_distance_success"] is None
