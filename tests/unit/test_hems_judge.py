"""The paper's spread criterion as an edge proxy, the judge's pinch pose search, the fast voting."""

import numpy as np

from operators.hems import core
from operators.hems.database import LabelParams
from evaluation.hems.evaluate import EdgeProxyParams, edge_pairs, edge_proxy_spreads, proxy_spreads


def _uv_scene(points_m, size=(0.3, 0.5)):
    """A 1-row 'image' whose pixel k shows the flat-cloth point points_m[k]."""
    size = np.asarray(size, float)
    uv = (np.asarray(points_m, float) / size)[None]
    return {"uv": uv, "size_m": size, "corner_ids": np.arange(4), "corner_visible": np.ones(4, bool)}


def test_edge_proxy_needs_one_edge_and_a_long_span():
    pts = [[0.0, 0.0], [0.3, 0.0],        # corners 0, 1: the whole v=0 edge
           [0.01, 0.05], [0.02, 0.40],    # on the u=0 edge, 0.35 of 0.5 apart (70 %)
           [0.15, 0.25],                  # the middle of the towel
           [0.29, 0.49], [0.29, 0.30]]    # u=1 edge, 0.19 of 0.5 apart (38 %)
    scene = _uv_scene(pts)
    px = np.stack([np.arange(len(pts)), np.zeros(len(pts), int)], axis=1)
    loose = EdgeProxyParams(min_span_fraction=0.6)
    E = edge_pairs(scene, px, LabelParams(), loose)
    assert E[0, 1] and E[1, 0] and E[2, 3] and E[0, 3]       # 0 and 3 both on u=0, 0.40 apart
    assert not E[5, 6] and not E[4].any() and not E[0, 0]
    assert not E[1, 2]                                        # different edges
    assert edge_proxy_spreads(scene, px[[4, 2, 3]], LabelParams(), loose)
    assert not edge_proxy_spreads(scene, px[[4, 2, 3]], LabelParams())          # 70 % < the default 90 %
    assert edge_proxy_spreads(scene, px[[4, 0, 1]], LabelParams())
    assert not edge_proxy_spreads(scene, px[[4, 5, 6]], LabelParams(), loose)
    assert not edge_proxy_spreads(scene, px[[5, 6]], LabelParams(), EdgeProxyParams(min_span_fraction=0.5))
    assert edge_proxy_spreads(scene, px[[5, 6]], LabelParams(), EdgeProxyParams(min_span_fraction=0.3))
    # the corner proxy is the strict special case
    assert proxy_spreads(scene, px[[0, 1]], LabelParams()) and not proxy_spreads(scene, px[[2, 3]], LabelParams())
    # pixels without cloth never pass
    scene["uv"][0, 1] = np.nan
    assert not edge_pairs(scene, px, LabelParams(), loose)[0, 1]


def _random_frames(n, rng):
    from scipy.spatial.transform import Rotation
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = (Rotation.from_rotvec(rng.normal(0, 0.3, (n, 3)))).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.15, 0.15, (n, 3)) * [1, 1, 0.1]
    return T


def test_fast_voting_matches_the_matrix_form():
    rng = np.random.default_rng(3)
    F = _random_frames(60, rng)
    rel = core.relative_grasp_transforms(F, (2, 30), 0.05, 300)
    p = core.HemParams()
    L = core.vote_grasp_likelihood(F, rel, p)
    # reference: every tentative frame as a 4x4 product, angles from the matrices
    n, M = len(F), len(rel)
    prop = F[:, None, None] @ rel[None]
    w_ref = np.zeros((n, n))
    from scipy.spatial import cKDTree
    tree = cKDTree(F[:, :3, 3])
    for l in range(n):
        for m in range(M):
            ws, ms = [], []
            for g in range(2):
                d, idx = tree.query(prop[l, m, g, :3, 3], k=min(4, n), distance_upper_bound=3 * p.vote_position_sigma_m)
                best_w, best_i = 0.0, 0
                for dd, ii in zip(np.atleast_1d(d), np.atleast_1d(idx)):
                    if np.isfinite(dd):
                        ang = core.rotation_angle(prop[l, m, g, :3, :3], F[ii, :3, :3])
                        w = np.exp(-dd ** 2 / (2 * p.vote_position_sigma_m ** 2) - ang ** 2 / (2 * p.vote_angle_sigma_rad ** 2))
                        if w > best_w:
                            best_w, best_i = w, ii
                ws.append(best_w)
                ms.append(best_i)
            pw = np.sqrt(ws[0] * ws[1])
            for mm in ms:
                if pw > 0 and mm != l:
                    w_ref[l, mm] = max(w_ref[l, mm], pw)
    np.testing.assert_allclose(L, w_ref.sum(axis=0) / (n - 1), atol=1e-9)
    assert L.max() > 0.5          # the labelled points of the shape itself get most votes
    assert set(np.argsort(-L)[:2]) == {2, 30}


def test_likelihood_image_discs():
    img = core.likelihood_image((20, 30), np.array([[5, 5], [0, 19], [6, 5]]), np.array([0.5, 0.9, 0.7]), 2)
    assert img[5, 5] == np.float32(0.7) and img[5, 3] == np.float32(0.5) and img[19, 0] == np.float32(0.9)
    assert img[5, 8] == np.float32(0.7) and img[5, 9] == 0 and img[2, 5] == 0 and img[3, 5] == np.float32(0.5)


def test_pinch_pose_turns_a_tilted_approach_vertical():
    """A flat cloth on a table, a hem element on its edge with a tilted approach axis: the judge
    approaches from above and finds a pose that pinches the edge (sim.grasp's rule)."""
    from sim.grasp import GraspCheckParams
    from evaluation.hems.judge import SpreadJudgeParams, pinch_pose
    nx, ny = 16, 11
    xs, ys = np.meshgrid(np.linspace(0, 0.3, nx), np.linspace(0, 0.2, ny), indexing="ij")
    verts = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.003)], axis=1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    table = (np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0.0]]), np.array([[0, 1, 2], [0, 2, 3]]))
    # element at the middle of the y = 0 edge: x along the edge, y off the cloth (-y), z tilted 40 deg
    tilt = np.deg2rad(40)
    z = np.array([0.0, np.sin(tilt), -np.cos(tilt)])
    x = np.array([1.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = [0.15, 0.0, 0.003]
    pose, analysis, reason = pinch_pose(T, verts, faces, table, SpreadJudgeParams(), GraspCheckParams(), verts[:, :2])
    assert reason == "ok" and analysis.edge_caught
    np.testing.assert_allclose(pose[:3, 2], [0, 0, -1], atol=1e-9)
    assert np.linalg.norm(pose[:2, 3] - T[:2, 3]) <= 0.03
