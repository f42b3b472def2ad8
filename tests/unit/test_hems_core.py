"""Core of the hem-element grasp detector (paper 000): extraction, description, matching, voting."""


import numpy as np
import pytest

from operators.hems import core
from evaluation.hems.scenes import TowelSceneParams, camera_looking_down, make_towel_scene

K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])


def step_depth(height_m=0.01):
    """A table 0.7 m away with a raised rectangle (u 100..219, v 80..159) on it."""
    d = np.full((240, 320), 0.7, np.float32)
    d[80:160, 100:220] = 0.7 - height_m
    return d


def test_hem_elements_on_a_step_have_fig4_frames():
    el = core.extract_hem_elements(step_depth(), K, core.HemParams())
    assert 10 < len(el) < 200
    F = el.frames
    R = F[:, :3, :3]
    assert np.allclose(R.transpose(0, 2, 1) @ R, np.eye(3), atol=1e-6)
    assert np.allclose(np.linalg.det(R), 1.0)
    # every element is on the raised (upper) side of the boundary
    u, v = el.pixels[:, 0], el.pixels[:, 1]
    assert np.all((u >= 100) & (u < 220) & (v >= 80) & (v < 160))
    # z points away from the camera, y across the hem outwards, x along the hem
    assert np.all(F[:, 2, 2] > 0.9)
    left = (u < 105) & (v > 90) & (v < 150)    # left edge, away from the rectangle corners
    assert left.any()
    assert np.all(F[left, 0, 1] < -0.9)          # outward = -x(camera) on the left edge
    assert np.all(np.abs(F[left, 1, 0]) > 0.9)   # hem runs along image v on the left edge
    # spacing: no two elements closer than ~half the voxel edge
    pos = F[:, :3, 3]
    dmin = np.sort(np.linalg.norm(pos[:, None] - pos[None], axis=2), axis=1)[:, 1]
    assert np.median(dmin) > 0.5 * core.HemParams().element_spacing_m


def test_small_steps_and_flat_images_give_no_hem_elements():
    p = core.HemParams()
    assert len(core.extract_hem_elements(step_depth(0.002), K, p)) == 0
    assert len(core.extract_hem_elements(np.full((240, 320), np.nan, np.float32), K, p)) == 0


def test_posture_vectors_are_invariant_to_a_rigid_motion():
    scene = make_towel_scene(3)
    el = core.extract_hem_elements(scene["depth_m"], scene["K"])
    F = el.frames[:40]
    a = core.posture_vectors(F, 10.0)
    G = np.eye(4)
    c, s = np.cos(0.7), np.sin(0.7)
    G[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    G[:3, 3] = [0.1, -0.2, 0.3]
    b = core.posture_vectors(G[None] @ F, 10.0)
    assert a.shape == (40 * 39, 6)
    assert np.allclose(a, b, atol=1e-4)
    # first pair (0, 1) against eq. 2 directly
    T01 = np.linalg.inv(F[0]) @ F[1]
    assert np.allclose(a[0, :3], 10.0 * T01[:3, 3], atol=1e-5)
    phi, theta, psi = a[0, 3:]
    Rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    Ry = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    assert np.allclose(Rz @ Ry @ Rx, T01[:3, :3], atol=1e-5)


def test_clustering_is_seeded_and_pads_short_inputs():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(2000, 6)).astype(np.float32)
    a = core.cluster_postures(v, 50, seed=1)
    b = core.cluster_postures(v, 50, seed=1)
    assert a.shape == (50, 6) and np.array_equal(a, b)
    short = core.cluster_postures(v[:7], 20)
    assert short.shape == (20, 6) and len(np.unique(short, axis=0)) == 7


def test_similarity_matches_eq9_and_the_shortlist_scores_exactly():
    rng = np.random.default_rng(1)
    D = core.unit_rows(rng.normal(size=(300, 1000, 6)))
    q = core.unit_rows(rng.normal(size=(1000, 6)))
    ref = np.array([(q @ D[n].T).max(axis=1).mean() for n in range(5)])
    assert np.allclose(core.shape_similarity(q, D[:5]), ref, atol=1e-5)
    assert core.coarse_descriptor(D[0], 50).shape == (50, 6)
    C = np.ascontiguousarray(D[:, :50])          # any coarse descriptor
    best, sim = core.match_sample(q, D, C, 16)   # speed: laundry bench hems, not a test
    exact = core.shape_similarity(q, D)
    assert sim == pytest.approx(float(exact[best]), abs=1e-5)


def test_self_match_votes_for_the_labelled_corners():
    """A scene matched against itself (one-sample database) puts its labelled grasp elements on top."""
    from operators.hems.database import LabelParams, Sample, build_database, label_scene

    p = core.HemParams(n_clusters=50)
    scene = make_towel_scene(2)
    el = core.extract_hem_elements(scene["depth_m"], scene["K"], p)
    (i, j), corners = label_scene(scene, el, LabelParams())
    db = build_database([Sample("self", el, (i, j), corners)], p)
    res = core.HemGraspDetector(db).detect(scene["depth_m"], scene["K"])
    assert res.status == "ok" and res.matched_sample_id == "self"
    assert res.likelihood.shape == scene["depth_m"].shape and res.likelihood.dtype == np.float32
    assert res.grasp_poses.shape == (5, 4, 4)
    assert np.all(np.diff(res.grasp_scores) <= 0)
    assert {i, j} <= set(res.grasp_element_index[:2].tolist())
    assert res.grasp_scores[0] > 0.5
    assert 0 <= res.likelihood.min() and res.likelihood.max() <= 1


def test_bad_inputs_never_raise():
    det = core.HemGraspDetector(None)
    assert det.detect(np.full((240, 320), np.nan, np.float32), K).status == "no_valid_depth"
    assert det.detect(np.zeros((240, 320), np.float32), K).status == "no_valid_depth"
    assert det.detect(np.zeros((5,)), K).status == "bad_input"
    r = det.detect(np.full((240, 320), 0.7, np.float32), np.eye(2))
    assert r.status == "bad_input" and "K" in r.message
    assert det.detect(np.full((240, 320), 0.7, np.float32), np.zeros((3, 3))).status == "bad_input"
    r = det.detect(np.full((240, 320), 0.7, np.float32), K)       # a bare table
    assert r.status == "no_cloth" and len(r.grasp_poses) == 0 and len(r.elements) == 0
    tiny = np.full((240, 320), 0.7, np.float32)
    tiny[100:106, 100:106] = 0.69
    r = det.detect(tiny, K)                      # 14 mm across: under min_cloth_area_m2, no cloth
    assert r.status == "no_cloth" and len(r.grasp_poses) == 0
    r = core.HemGraspDetector(None, core.HemParams(cloth_mask="plane")).detect(tiny, K)
    assert r.status == "too_few_hem_elements" and len(r.grasp_poses) == 0
    r = det.detect(step_depth(), K)
    assert r.status == "empty_database" and len(r.elements) > 10 and len(r.grasp_poses) == 0


def test_synthetic_scene_layout():
    p = TowelSceneParams()
    s = make_towel_scene(7, p)
    K_, T = camera_looking_down(p)
    assert s["depth_m"].dtype == np.float32 and s["depth_m"].shape == (p.height_px, p.width_px)
    assert np.allclose(s["K"], K_) and np.allclose(s["T_world_camera"], T)
    assert s["cloth_mask"].sum() > 5000 and s["hem_mask"].sum() > 300
    assert s["corner_px"].shape == (4, 2) and s["corner_visible"].dtype == bool
    uv = s["uv"][s["cloth_mask"]]
    assert np.all((uv >= -1e-6) & (uv <= 1 + 1e-6))
    assert not make_towel_scene(8, p, crumpled=True)["corner_visible"].any()
    assert np.array_equal(make_towel_scene(7, p)["depth_m"], s["depth_m"])
