"""Ground-truth-nearest placements (evaluation.hems.nearest) and the rigid fit they use."""

import numpy as np

from evaluation.hems.nearest import corner_permutation, shape_distances, transferred_pair
from geometry.rotations import fit_rigid, rot_axis


def _grid(nx=5, ny=7, size=(0.3, 0.5)):
    u, v = np.meshgrid(np.linspace(0, 1, nx), np.linspace(0, 1, ny), indexing="ij")
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    flat = np.c_[uv * np.array(size), np.zeros(len(uv))]
    return uv, flat


def test_fit_rigid_recovers_a_motion_and_batches():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(30, 3))
    R0 = rot_axis(np.array([0.3, -0.5, 1.0]), 0.7)
    B = A @ R0.T + np.array([0.1, -0.2, 0.3])
    R, t, rmsd = fit_rigid(A, B)
    assert np.allclose(R, R0, atol=1e-9) and np.allclose(t, [0.1, -0.2, 0.3]) and rmsd < 1e-9
    R, t, rmsd = fit_rigid(np.stack([A, -A]), B)          # a point reflection is not a proper motion
    assert R.shape == (2, 3, 3) and rmsd[0] < 1e-9 and rmsd[1] > 0.1


def test_a_towel_turned_over_is_the_same_shape_and_its_corners_map():
    uv, flat = _grid()
    bent = flat.copy()
    bent[:, 2] = 0.05 * np.sin(3 * flat[:, 0])                 # a bent towel
    turned = bent.copy()                                      # the same towel after u -> 1 - u, moved
    key = {tuple(k): i for i, k in enumerate(np.round(uv * 1e4).astype(int))}
    p = np.array([key[tuple(k)] for k in np.round(np.c_[1 - uv[:, 0], uv[:, 1]] * 1e4).astype(int)])
    turned = bent[p] @ rot_axis(np.array([0, 0, 1.0]), 1.0).T + 0.2
    other = flat.copy()
    other[:, 2] = 0.1 * flat[:, 1]
    dist, sym = shape_distances(np.stack([bent, turned, other]), uv)
    assert dist[0, 1] < 1e-9 and dist[0, 2] > 1e-3 and np.isinf(dist[0, 0])
    assert sym[0, 1] == 1                                      # found through the u flip
    assert corner_permutation(sym[0, 1]).tolist() == [1, 0, 3, 2]
    # elements at the corners of the query: the label (0, 1) of the other towel maps to corners 1, 0
    q_uv = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.5], [np.nan, np.nan]])
    assert transferred_pair(q_uv, (0.3, 0.5), (0, 1), 1).tolist() == [1, 0]
