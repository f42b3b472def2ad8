"""Core of the wrinkle-based grasp poses (paper 001 sec. III) on synthetic data."""

import numpy as np
import pytest

from operators.wrinkles.core import WrinkleParams, detect_grasps, grasps_from_cloud
from operators.wrinkles.entropy import EntropyParams, projected_entropy_map
from operators.wrinkles.graph import GraphParams, SupervoxelGraph, build_paths, von_mises
from operators.wrinkles.poses import PoseParams, fit_spline, frames_on_spline, rank_by_distance, rank_by_height
from operators.wrinkles.segmentation import SegmentationParams, segment_bin
from evaluation.wrinkles.scenes import Ridge, SceneParams, render_scene

# reference plane z = 1 m in front of a camera looking down: n = (0, 0, -1), d = 1
PLANE = np.array([0.0, 0.0, -1.0, 1.0])


def height_field_cloud(amplitude_m, seed=0, noise_m=0.0005, size_m=0.3, step_m=0.004):
    """Camera-frame cloud of a height field above PLANE with one straight ridge along camera x."""
    rng = np.random.default_rng(seed)
    g = np.arange(-size_m / 2, size_m / 2, step_m)
    x, y = np.meshgrid(g, g)
    h = amplitude_m * np.exp(-0.5 * (y / 0.02) ** 2) + rng.normal(0, noise_m, x.shape)
    return np.stack([x.ravel(), y.ravel(), 1.0 - h.ravel()], 1), np.abs(y.ravel()) < 0.015


@pytest.fixture(scope="module")
def scene():
    return render_scene(SceneParams(seed=1))


def test_wrinkledness_ridge_above_flat_and_monotone():
    p = EntropyParams()
    means = []
    for amp in (0.0, 0.01, 0.02, 0.04):
        pts, on_ridge = height_field_cloud(amp)
        pm = projected_entropy_map(pts, PLANE, p)
        e = pm.entropy.ravel()[pm.point_cell]
        w = pm.wrinkledness.ravel()[pm.point_cell]
        means.append((e[on_ridge].mean(), w[on_ridge].mean(), w[~on_ridge & (np.abs(pts[:, 1]) > 0.08)].mean()))
    e_ridge, w_ridge, w_flat = np.array(means).T
    assert e_ridge[0] < 0.01 and w_ridge[0] < 0.02            # flat patch: no wrinkledness
    assert np.all(np.diff(e_ridge) > 0) and np.all(np.diff(w_ridge) > 0)
    assert w_ridge[-1] > 10 * max(w_flat[-1], 0.01)


def test_von_mises_eq1():
    assert von_mises(np.pi) == pytest.approx(np.exp(1) / (2 * np.pi * 1.2660658777520082))
    phi = np.linspace(0, np.pi, 7)
    assert np.all(np.diff(von_mises(phi)) > 0)                # straight on (phi = pi) scores highest


def toy_graph(xyz, intensity, edges):
    n = len(xyz)
    nb = [[] for _ in range(n)]
    for a, b in edges:
        nb[a].append(b)
        nb[b].append(a)
    return SupervoxelGraph(np.zeros((1, 1), np.int32), np.asarray(xyz, float), np.asarray(intensity, float),
                           np.asarray(edges), np.zeros(n, int), [np.array(x, int) for x in nb])


def test_path_building_goes_straight_and_merges_halves():
    # a line 0..6 along x with a side branch 7 off node 4 (same intensity as its straight rival 5)
    xyz = [[i * 0.02, 0, 0] for i in range(7)] + [[0.08, 0.02, 0]]
    inten = [0.3, 0.4, 0.6, 0.9, 0.7, 0.5, 0.5, 0.5]
    edges = [(i, i + 1) for i in range(6)] + [(4, 7)]
    g = toy_graph(xyz, inten, edges)
    (path,) = build_paths(g, g.centroids_uvh, GraphParams())
    assert list(path) == [0, 1, 2, 3, 4, 5, 6]                 # starts at max node 3, strongest nbrs 4, 2


def test_path_stops_on_zero_scores():
    xyz = [[i * 0.02, 0, 0] for i in range(5)]
    g = toy_graph(xyz, [0.5, 0.8, 1.0, 0.0, 0.0], [(i, i + 1) for i in range(4)])
    (path,) = build_paths(g, g.centroids_uvh, GraphParams())
    assert list(path) == [3, 2, 1, 0]       # half 1 via the strongest neighbour 1; node 4 scores zero


def test_spline_frames_along_straight_ridge():
    nodes = np.array([[0.0, 0, 0.9], [0.03, 0.001, 0.9], [0.06, 0, 0.9], [0.09, -0.001, 0.9]])
    spl, tan = fit_spline(nodes, 0.0025)
    T = frames_on_spline(spl, tan, nodes, PLANE, np.array([1.0, 0, 0]), PoseParams())
    assert T.shape == (4, 4, 4)
    for M in T:
        R = M[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(M[:3, 2], [0, 0, 1])                # approach: from the camera into the plane
        assert abs(M[:3, 0] @ [1, 0, 0]) > np.cos(np.deg2rad(5))
    heights = 1.0 - T[:, 2, 3]
    assert np.allclose(heights, 0.1, atol=1e-3)


def test_ranking_hooks():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, 2, 3] = [0.95, 0.80, 0.90]
    assert list(rank_by_height(T, PLANE)) == [1, 2, 0]
    T[:, 0, 3] = [0.0, 0.1, -0.3]
    assert list(rank_by_distance(T, np.array([0.0, 0.0, 0.9]))) == [2, 1, 0]


def test_segmentation_finds_bin(scene):
    seg = segment_bin(scene["depth_m"], scene["K"], SegmentationParams())
    assert seg.status == "ok" and len(seg.wall_planes) == 4
    T = scene["T_world_camera"]
    n_true = T[:3, :3].T @ [0, 0, 1]
    assert np.degrees(np.arccos(seg.bottom_plane[:3] @ n_true)) < 0.5
    cloth = scene["cloth_mask"]
    assert (seg.interior_mask & cloth).sum() > 0.99 * cloth.sum()
    assert abs(seg.rim_height_m - 0.22) < 0.005


def test_detect_grasps_top_pose_on_ridge(scene):
    r = detect_grasps(scene["depth_m"], scene["K"], WrinkleParams())
    assert r.status == "ok", r.detail
    assert r.entropy_image.shape == scene["depth_m"].shape
    assert len(r.poses) >= 4 and len(r.splines) >= 2
    assert np.all(np.diff(r.pose_fold_scores_m) <= 1e-12)      # ranked by the fold between the fingers
    paper = detect_grasps(scene["depth_m"], scene["K"], WrinkleParams(selection="height"))
    assert np.all(np.diff(paper.pose_heights_m) <= 1e-12)      # the paper's rule: height above the bottom
    # the top pose: on the tallest ridge (ridge 0, 20 deg in the world) and aligned with it
    T_wc = scene["T_world_camera"]
    best_w = T_wc @ r.best
    ridge0 = scene["ridge_direction_world"][0]
    assert np.degrees(np.arccos(abs(best_w[:3, 0] @ ridge0))) < 20
    assert np.linalg.norm(best_w[:2, 3] - [-0.08, 0.04]) < 0.04
    assert set(r.timings_s) >= {"denoise", "segmentation", "entropy", "supervoxels", "paths", "splines_poses", "selection",
                                "total"}


@pytest.mark.parametrize("depth,K,status", [
    (np.full((171, 224), np.nan, np.float32), None, "no_valid_depth"),
    (np.full((171, 224), 0.8, np.float32), None, "no_bin"),
    (np.zeros((5,), np.float32), None, "no_valid_depth"),
    (np.full((171, 224), 0.8, np.float32), np.zeros((3, 3)), "no_valid_depth"),
])
def test_bad_input_never_raises(scene, depth, K, status):
    r = detect_grasps(depth, scene["K"] if K is None else K)
    assert r.status == status and len(r.poses) == 0


def test_empty_and_over_wall_statuses():
    empty = render_scene(SceneParams(ridges=[], cloth_extent_m=(0.0, 0.0)))
    assert detect_grasps(empty["depth_m"], empty["K"]).status == "empty_bin"
    flat = render_scene(SceneParams(ridges=[]))
    r = detect_grasps(flat["depth_m"], flat["K"])
    # no wrinkle, but cloth in the bin: fallback frames on the cloth, pointing down into the bin
    assert r.status == "no_wrinkles" and len(r.poses) > 0 and np.all(r.pose_spline == -1)
    up = np.linalg.inv(flat["T_world_camera"])[:3, :3] @ [0.0, 0.0, 1.0]
    assert np.allclose(r.best[:3, 2], -up, atol=0.05)
    u, v = (flat["K"] @ r.best[:3, 3])[:2] / r.best[2, 3]
    assert flat["cloth_mask"][int(round(v)), int(round(u))]
    draped = render_scene(SceneParams(drape_width_m=0.15))
    r = detect_grasps(draped["depth_m"], draped["K"])
    assert r.status == "cloth_over_wall" and len(r.poses) > 0


def test_generic_cloud_entry_with_drum_centre():
    pts, _ = height_field_cloud(0.04)
    centre = np.array([0.2, 0.0, 0.9])
    r = grasps_from_cloud(pts, PLANE, WrinkleParams(), drum_centre=centre)
    assert r.status == "ok" and len(r.poses) >= 3
    d = np.linalg.norm(r.poses[:, :3, 3] - centre, axis=1)
    assert np.all(np.diff(d) <= 1e-12)
    assert abs(r.poses[0, 0, 0]) > np.cos(np.deg2rad(10))      # sliding axis along the ridge (camera x)


def test_bad_plane_or_cloud_never_raises():
    pts, _ = height_field_cloud(0.03)
    assert grasps_from_cloud(pts, np.zeros(4)).status == "no_bin"
    assert grasps_from_cloud(np.zeros((0, 3)), PLANE).status == "empty_bin"
    assert grasps_from_cloud(np.full((50, 3), np.nan), PLANE).status == "empty_bin"
    assert grasps_from_cloud("garbage", PLANE).status == "error"
