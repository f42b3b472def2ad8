"""Ground-truth-nearest placements: does a labelled pair carry over between similar towels?

Diagnostic rows of ``laundry eval hems`` (evaluation only: they read the simulator's cloth mesh).
The shape distance of two placements of one towel is the RMS distance of their cloth meshes
(``mesh_vertices``, the same material grid) after the best proper rigid motion
(``geometry.rotations.fit_rigid``), the smallest over the rectangle's four material symmetries
(u -> 1 - u, v -> 1 - v: a towel turned over or end for end is the same towel).

* ``nearest``: the paper's voting (sec. IV-C, eq. 8) with the label of the placement nearest in
  shape instead of the one eq. 9 retrieves: the ceiling of retrieval for the transfer by voting.
* ``nearest_transfer``: no voting; the nearest placement's two labelled corners, mapped through the
  symmetry, are taken on the query as the query's elements nearest those material corners: what
  the label would be worth if it carried over exactly.
"""

from __future__ import annotations

import numpy as np

from geometry.rotations import fit_rigid

CORNER_UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
"""Material coordinates of corner ids 0..3 (``sim.cloth.corner_vertex_ids`` order)."""
SYMMETRIES = ((False, False), (True, False), (False, True), (True, True))
"""(flip u, flip v) of the rectangle's material symmetries."""


def _flip(uv: np.ndarray, sym) -> np.ndarray:
    out = np.array(uv, float)
    if sym[0]:
        out[..., 0] = 1.0 - out[..., 0]
    if sym[1]:
        out[..., 1] = 1.0 - out[..., 1]
    return out


def symmetry_permutations(mesh_uv: np.ndarray) -> list[np.ndarray]:
    """For each of :data:`SYMMETRIES`, the vertex permutation p with uv[p] = flip(uv)."""
    key = {tuple(k): i for i, k in enumerate(np.round(np.asarray(mesh_uv, float) * 1e4).astype(int))}
    return [np.array([key[tuple(k)] for k in np.round(_flip(mesh_uv, s) * 1e4).astype(int)]) for s in SYMMETRIES]


def corner_permutation(sym_index: int) -> np.ndarray:
    """Corner ids: corner c of the learning towel is corner out[c] of the query under the symmetry."""
    f = _flip(CORNER_UV, SYMMETRIES[sym_index])
    return np.array([int(np.nonzero((CORNER_UV == x).all(axis=1))[0][0]) for x in f])


def shape_distances(meshes: np.ndarray, mesh_uv: np.ndarray):
    """(n, n) shape distance (metres, inf on the diagonal) and (n, n) symmetry index of the best fit,
    for ``meshes`` (n, V, 3) of one cloth grid (world frame)."""
    meshes = np.asarray(meshes, float)
    n = len(meshes)
    perms = symmetry_permutations(mesh_uv)
    dist = np.full((n, n), np.inf)
    sym = np.zeros((n, n), int)
    for q in range(n):
        for si, p in enumerate(perms):
            _, _, rmsd = fit_rigid(meshes[:, p], meshes[q])
            better = rmsd < dist[q]
            dist[q, better], sym[q, better] = rmsd[better], si
    np.fill_diagonal(dist, np.inf)
    return dist, sym


def transferred_pair(query_uv_el: np.ndarray, size_m, corner_ids, sym_index: int) -> np.ndarray:
    """Indices of the query's two elements nearest (on the flat cloth) to the learning label's
    corners ``corner_ids`` mapped by symmetry ``sym_index``; ``query_uv_el`` (N, 2) the material
    coordinates at the query's element pixels (NaN off the cloth)."""
    size = np.asarray(size_m, float)[:2]
    m = np.asarray(query_uv_el, float) * size
    perm = corner_permutation(sym_index)
    out = []
    for c in corner_ids:
        d = np.linalg.norm(m - CORNER_UV[perm[int(c)]] * size, axis=1)
        out.append(int(np.argmin(np.where(np.isfinite(d), d, np.inf))))
    return np.array(out, int)
