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
    evaluate(data, offsets=1, verbose=False, cache=cache)            # other options: computed again
    assert len(cache.read_text().splitlines()) == 4


def _floor_cloth_with_ridges():
    """A washer scene's static world (seed 3) and a cloth mesh on the floor in front of the machine: flat,
    with a 2.5 cm ridge along world x at y = +0.08 m and a 6 mm one at y = -0.08 m (5 mm grid)."""
    x, y = np.meshgrid(np.arange(0.30, 0.60, 0.005), np.arange(-0.15, 0.15, 0.005), indexing="ij")
    ridge = 0.025 * np.exp(-((y - 0.08) / 0.006) ** 2) + 0.006 * np.exp(-((y + 0.08) / 0.006) ** 2)
    verts = np.column_stack([x.ravel(), y.ravel(), 0.003 + ridge.ravel()])
    nx, ny = x.shape
    i = np.arange(nx - 1)[:, None] * ny + np.arange(ny - 1)[None, :]
    i = i.ravel()
    faces = np.concatenate([np.column_stack([i, i + ny, i + 1]), np.column_stack([i + 1, i + ny, i + ny + 1])])
    return {"mesh_vertices": verts, "mesh_faces": faces}, {"scene": "washer", "seed": 3, "has_cloth": True}


def _down_pose(y, z):
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])   # x along the ridges, z down
    T[:3, 3] = [0.45, y, z]
    return T


def test_loss_breakdown_names_where_a_missed_pinch_was_lost():
    from evaluation.washer.evaluate import LOSSES, loss_breakdown
    from sim.grasp import GraspCheckParams, GraspOutcome, pinch_analysis, static_raycaster
    from sim.scenes import scene_from_meta

    scene = _floor_cloth_with_ridges()
    arrays, meta = scene
    static = static_raycaster(scene_from_meta(meta))

    def outcome(T):         # what check_grasp returns when the pinch rule fails (nothing simulated)
        a = pinch_analysis(T, arrays["mesh_vertices"], arrays["mesh_faces"], GraspCheckParams(), static)
        return GraspOutcome([a.reason == "ok"], [[]], a.reason == "ok", False, 0.0, reason=a.reason, pinch=[a])

    flat, high, low = _down_pose(0.0, 0.003), _down_pose(0.08, 0.028), _down_pose(-0.08, 0.009)
    assert outcome(high).pinch[0].reason == "ok" and outcome(flat).pinch[0].reason == "no_fold_between_fingers"
    r = loss_breakdown(scene, flat[None], np.array([0.02]), outcome(flat))      # the estimate saw a fold
    assert r["loss"] == "estimate" and r["est_pinchable"] and r["truth_pinchable"] == 0 and r["truth_fold_mm"] < 5
    r = loss_breakdown(scene, np.stack([flat, high]), np.array([0.0, 0.0]), outcome(flat))
    assert r["loss"] == "ranking" and r["truth_pinchable"] == 1 and r["truth_first_rank"] == 1
    assert loss_breakdown(scene, flat[None], np.array([0.0]), outcome(flat))["loss"] == "no_candidate"
    r = loss_breakdown(scene, low[None], np.array([0.02]), outcome(low))        # 6 mm: a looser gripper holds it
    assert r["truth_reason"] == "no_fold_between_fingers" and r["truth_loose"] and r["loss"] == "gripper"
    r = loss_breakdown(scene, flat[None], np.array([np.nan]), outcome(flat))     # the free hem counts as called
    assert r["est_mm"] is None and r["loss"] == "estimate"
    assert loss_breakdown(scene, high[None], np.array([0.02]), outcome(high))["loss"] is None
    assert set(LOSSES) >= {"hold", "gripper", "estimate", "ranking", "no_candidate", "off_cloth"}
