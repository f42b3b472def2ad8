"""Local-alignment transfer of grasp points (operators.hems.transfer) on synthetic hem-element sets."""

from dataclasses import replace

import numpy as np

from geometry.rotations import rot_axis
from operators.hems.params import HemParams
from operators.hems.transfer import align_grasp_points, local_transfer_likelihood

POLYGON = np.array([[0.0, 0.0], [0.4, 0.0], [0.25, 0.3], [0.0, 0.3]])
"""A towel-sized outline whose corner (0.4, 0) is the only one of 63 deg (the others 90 / 117 deg)."""


def outline_frames(spacing_m=0.01):
    """Hem-element frames along the polygon: x along the edge, z the plane normal, y = z x x."""
    frames = []
    for a, b in zip(POLYGON, np.roll(POLYGON, -1, axis=0)):
        n = int(np.ceil(np.linalg.norm(b - a) / spacing_m))
        x = np.r_[(b - a) / np.linalg.norm(b - a), 0.0]
        for s in np.arange(n) / n:
            T = np.eye(4)
            T[:3, 0], T[:3, 2] = x, (0.0, 0.0, 1.0)
            T[:3, 1] = np.cross(T[:3, 2], x)
            T[:3, 3] = np.r_[a + s * (b - a), 0.9]
            frames.append(T)
    return np.array(frames)


def moved(frames, seed=0, frame_noise_rad=0.5, position_noise_m=0.002):
    """A known rigid motion of the set, then per-element noise: positions, and each frame turned
    about its own z by up to ``frame_noise_rad`` (single frames do not repeat across images)."""
    rng = np.random.default_rng(seed)
    M = np.eye(4)
    M[:3, :3] = rot_axis(np.array([0.1, -0.2, 1.0]), 0.9)
    M[:3, 3] = (0.05, -0.12, 0.03)
    out = M[None] @ frames
    for T in out:
        T[:3, :3] = T[:3, :3] @ rot_axis(np.array([0.0, 0.0, 1.0]), rng.uniform(-frame_noise_rad, frame_noise_rad))
        T[:3, 3] += rng.normal(0.0, position_noise_m, 3)
    return M, out[rng.permutation(len(out))]


def test_a_known_rigid_motion_maps_the_grasp_point_back():
    sample = outline_frames()
    M, query = moved(sample)
    g = int(np.argmin(np.linalg.norm(sample[:, :2, 3] - POLYGON[1], axis=1)))   # the 63 deg corner
    truth = M[:3, :3] @ sample[g, :3, 3] + M[:3, 3]
    p = replace(HemParams(), local_radius_m=0.1)      # at 6 cm a 63 deg L fits a 90 deg one within 1.2 cm
    tr = align_grasp_points(query, sample, [g], p)
    assert tr.status.tolist() == ["ok"]
    assert np.linalg.norm(tr.points[0] - truth) < 0.01
    assert tr.best_scores[0] > 0.6
    L, transfers = local_transfer_likelihood(query, [(sample, [g])], p)
    best = int(np.argmax(L))
    assert np.linalg.norm(query[best, :3, 3] - truth) < 0.015 and 0 < L.max() <= 1.0


def test_bad_input_gives_a_status_not_an_exception():
    sample = outline_frames()
    lone = np.eye(4)
    lone[:3, 3] = (2.0, 2.0, 0.9)                       # far from every other element
    with_lone = np.concatenate([sample, lone[None]])
    _, query = moved(sample)
    p = HemParams()
    tr = align_grasp_points(query, with_lone, [len(sample), 10_000], p)
    assert tr.status.tolist() == ["few_sample_elements", "few_sample_elements"]
    assert np.isnan(tr.points).all() and tr.n_local[0] == 1
    tr = align_grasp_points(np.zeros((0, 4, 4)), sample, [0, 5], p)
    assert tr.status.tolist() == ["few_input_elements"] * 2
    far = query.copy()
    far[:, :3, 3] += 5.0                                # three input elements: too few to hold a neighbourhood
    tr = align_grasp_points(far[:3], sample, [0], replace(p, local_min_elements=3, local_min_inlier_fraction=0.5))
    assert tr.status.tolist() == ["no_match"]
    L, transfers = local_transfer_likelihood(query, [(with_lone, [len(sample)])], p)
    assert L.shape == (len(query),) and not L.any() and transfers[0].status[0] == "few_sample_elements"
    L, transfers = local_transfer_likelihood(np.zeros((0, 4, 4)), [(sample, [0])], p)
    assert L.shape == (0,) and transfers == []


def test_the_detector_with_transfer_local_finds_a_scenes_own_corners():
    """Self-match (one-sample database) with ``transfer="local"``: the labelled grasp elements come out
    on top; an unknown transfer is ``bad_input`` naming the field."""
    from evaluation.hems.scenes import make_towel_scene
    from operators.hems import core
    from operators.hems.database import LabelParams, Sample, build_database, label_scene

    p = core.HemParams(n_clusters=50, transfer="local")
    scene = make_towel_scene(2)
    el = core.extract_hem_elements(scene["depth_m"], scene["K"], p)
    (i, j), corners = label_scene(scene, el, LabelParams())
    db = build_database([Sample("self", el, (i, j), corners)], p)
    res = core.HemGraspDetector(db, p).detect(scene["depth_m"], scene["K"])
    assert res.status == "ok" and res.matched_sample_id == "self"
    assert {i, j} <= set(res.grasp_element_index[:2].tolist())
    assert 0 < res.grasp_scores[0] <= 1.0
    res = core.HemGraspDetector(db, replace(p, transfer="rigid")).detect(scene["depth_m"], scene["K"])
    assert res.status == "bad_input" and "transfer" in res.message and len(res.grasp_poses) == 0
