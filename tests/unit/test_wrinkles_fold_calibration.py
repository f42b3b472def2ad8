"""evaluate.fold_calibration: the selection's fold estimate against the physics pinch rule's fold
measure, on a synthetic scene whose 'cloth mesh' is the noise-free observed surface itself."""

import numpy as np

from operators.wrinkles.core import WrinkleParams
from evaluation.wrinkles.evaluate import calibration_summary, fold_calibration
from evaluation.wrinkles.scenes import SceneParams, render_scene
from geometry.camera import back_project


def _surface_mesh(scene):
    """The cloth pixels' surface as a triangle mesh in the world frame (2 triangles per pixel quad)."""
    xyz, valid = back_project(scene["depth_m"], scene["K"], organized=True, dtype=np.float32)
    T = scene["T_world_camera"]
    pts = xyz.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
    H, W = valid.shape
    idx = np.arange(H * W).reshape(H, W)
    ok = (valid & scene["cloth_mask"])
    q = ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]
    a, b, c, d = idx[:-1, :-1][q], idx[1:, :-1][q], idx[:-1, 1:][q], idx[1:, 1:][q]
    return pts, np.concatenate([np.c_[a, b, c], np.c_[b, d, c]]).astype(np.int32)


def test_fold_estimate_against_the_pinch_rule_on_the_observed_surface():
    scene = render_scene(SceneParams(depth_noise_m=0.0, dropout_fraction=0.0, seed=3))
    scene["mesh_vertices"], scene["mesh_faces"] = _surface_mesh(scene)
    rows = fold_calibration(scene, WrinkleParams(), static=None, max_poses=6)
    assert 1 <= len(rows) <= 6 and [r["rank"] for r in rows] == list(range(len(rows)))
    for r in rows:
        assert set(r) == {"rank", "estimate_m", "score_m", "physics_m", "physics_ok", "stopped_by"}
        assert r["physics_m"] >= 0.0 and r["stopped_by"] in ("cloth", "insertion")
    s = calibration_summary(rows)
    assert s["n"] == len(rows) and s["top1_n"] == 1
    # pessimistic (measured -0.9 cm here, -0.7 cm on the sim scenes): the smoothed map is lower than a
    # crest and the pads read the map's maximum over a window wider than the pads
    assert -0.015 < s["median_bias_m"] < 0.002
    assert sum(v[1] for v in s["pinch_ok_by_score"].values()) == len(rows)
    assert calibration_summary([]) == {"n": 0}
