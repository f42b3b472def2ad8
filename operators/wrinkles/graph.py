"""Step 3 of paper 001 sec. III-A: supervoxel graph G = (V, E), clusters C_i and wrinkle paths P_i.

Supervoxels: the paper uses VCCS [16] (PCL), which Open3D lacks. Ours is a simple seeded voxel-grid
supervoxel on the *projected* segmented entropy map (as in the paper, the clustering runs in the
projected space): voxels are the non-zero cells of the ``voxel_resolution_m`` grid; seeds are picked
greedily in decreasing entropy, each suppressing the voxels within ``seed_resolution_m`` (so seeds sit on
the wrinkle crests, about ``seed_resolution_m`` apart, like VCCS's seed grid); every voxel joins a seed by
breadth-first growth over 8-connected occupied voxels (a geodesic, flow-constrained assignment like
VCCS's; ties go to the larger label); voxels no seed reaches become their own supervoxels. Two
supervoxels are adjacent when any of their voxels are 8-neighbours. Node centroid = mean of its voxel
centres (u, v, smoothed height), moved back to 3D camera coordinates; node intensity = mean segmented
entropy of its voxels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.special import i0


@dataclass
class GraphParams:
    seed_resolution_m: float = 0.02
    von_mises_mu_rad: float = np.pi        # eq. (1): mu = pi favours going straight on
    von_mises_kappa: float = 1.0           # eq. (1): kappa = 1
    min_path_nodes: int = 3                # a degree-2 spline needs 3 control points


@dataclass
class SupervoxelGraph:
    labels: np.ndarray         # (Gu,Gv) int32, 0 = no supervoxel, k+1 = node k
    centroids_uvh: np.ndarray  # (V,3) plane coordinates
    intensity: np.ndarray      # (V,)
    edges: np.ndarray          # (E,2) int, i < j
    cluster: np.ndarray        # (V,) connected-component id
    neighbours: list           # list of int arrays


def supervoxels(segmented: np.ndarray, height_m: np.ndarray, lower_uv_m: np.ndarray, resolution_m: float,
                p: GraphParams) -> SupervoxelGraph:
    """Seeded voxel-grid supervoxels of the segmented projected entropy map and their adjacency graph."""
    occ = segmented > 0
    L = np.zeros(occ.shape, np.int32)
    iu, iv = np.nonzero(occ)
    if len(iu) == 0:
        return SupervoxelGraph(L, np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2), int), np.zeros(0, int), [])
    # seeds: greedy non-maximum suppression in decreasing entropy, one seed per seed_resolution_m disc
    order = np.argsort(-segmented[iu, iv], kind="stable")
    cells = np.stack([iu, iv], 1)[order].astype(np.float64)
    tree = cKDTree(cells)
    radius = p.seed_resolution_m / resolution_m
    suppressed = np.zeros(len(cells), bool)
    seeds = []
    for k in range(len(cells)):
        if not suppressed[k]:
            seeds.append(k)
            suppressed[tree.query_ball_point(cells[k], radius * 0.999)] = True
    seeds = order[np.array(seeds)]
    L[iu[seeds], iv[seeds]] = np.arange(1, len(seeds) + 1)
    foot = np.ones((3, 3), bool)
    while True:
        grow = ndimage.grey_dilation(L, footprint=foot)
        new = occ & (L == 0) & (grow > 0)
        if not new.any():
            break
        L[new] = grow[new]
    rest, n_rest = ndimage.label(occ & (L == 0), structure=foot)
    L[rest > 0] = rest[rest > 0] + L.max()
    n = int(L.max())
    lab = L[iu, iv] - 1
    cnt = np.bincount(lab, minlength=n)
    u = lower_uv_m[0] + (iu + 0.5) * resolution_m
    v = lower_uv_m[1] + (iv + 0.5) * resolution_m
    cen = np.stack([np.bincount(lab, weights=x, minlength=n) for x in (u, v, height_m[iu, iv])], 1) / cnt[:, None]
    inten = np.bincount(lab, weights=segmented[iu, iv], minlength=n) / cnt
    pairs = []
    for a, b in ((L[:, :-1], L[:, 1:]), (L[:-1, :], L[1:, :]), (L[:-1, :-1], L[1:, 1:]), (L[:-1, 1:], L[1:, :-1])):
        m = (a > 0) & (b > 0) & (a != b)
        pairs.append(np.stack([np.minimum(a[m], b[m]), np.maximum(a[m], b[m])], 1) - 1)
    edges = np.unique(np.concatenate(pairs), axis=0) if pairs else np.zeros((0, 2), int)
    A = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    A = A + A.T
    _, comp = connected_components(A, directed=False)
    nbrs = [A.indices[A.indptr[k]:A.indptr[k + 1]] for k in range(n)]
    return SupervoxelGraph(L, cen, inten, edges.astype(int), comp, nbrs)


def von_mises(phi: np.ndarray, mu: float = np.pi, kappa: float = 1.0) -> np.ndarray:
    """Eq. (1): f(phi | mu, kappa) = exp(kappa cos(phi - mu)) / (2 pi I0(kappa))."""
    return np.exp(kappa * np.cos(np.asarray(phi) - mu)) / (2.0 * np.pi * i0(kappa))


def _grow(path: list, visited: set, g: SupervoxelGraph, xyz: np.ndarray, p: GraphParams) -> list:
    """Propagate a temporary path: add the candidate with the greatest wrinkledness x curvature score."""
    while True:
        last, prev = path[-1], path[-2]
        cand = np.array([c for c in g.neighbours[last] if c not in visited], dtype=int)
        if len(cand) == 0:
            break
        d_l = xyz[prev] - xyz[last]
        d_c = xyz[cand] - xyz[last]
        cosang = d_c @ d_l / np.maximum(np.linalg.norm(d_c, axis=1) * np.linalg.norm(d_l), 1e-12)
        phi = np.arccos(np.clip(cosang, -1.0, 1.0))
        score = g.intensity[cand] * von_mises(phi, p.von_mises_mu_rad, p.von_mises_kappa)
        k = int(np.argmax(score))
        if score[k] <= 0.0:
            break
        path.append(int(cand[k]))
        visited.add(int(cand[k]))
    return path


def build_paths(g: SupervoxelGraph, xyz: np.ndarray, p: GraphParams) -> list[np.ndarray]:
    """Sec. III-A path building, one path per cluster C_i, longest-intensity clusters first.

    1) n_max = maximum-intensity node of the cluster; 2-3) its two neighbours of largest intensity
    n_n1, n_n2; 4) P_tmp1 = [n_max, n_n1, ...] and P_tmp2 = [n_max, n_n2, ...] grown by the largest
    product intensity x curvature score (eq. (1) of the angle between d_l = n_{l-1} - n_l and
    d_c = n_c - n_l), stopping when no candidate is left or all score zero; 5) P_i = reverse(P_tmp2) + P_tmp1
    joined at n_max. Choice: P_tmp2 may not reuse nodes of P_tmp1 (a path has distinct nodes); if
    n_n2 was taken by P_tmp1, the strongest free neighbour of n_max starts P_tmp2 instead.
    ``xyz`` are the node centroids the angles are measured on (3D, as in the paper).
    """
    paths = []
    for c in np.unique(g.cluster):
        members = np.flatnonzero(g.cluster == c)
        n_max = int(members[np.argmax(g.intensity[members])])
        nb = g.neighbours[n_max]
        if len(nb) == 0:
            continue
        nb = nb[np.argsort(-g.intensity[nb], kind="stable")]
        half1 = _grow([n_max, int(nb[0])], {n_max, int(nb[0])}, g, xyz, p)
        used = set(half1)
        free = [int(x) for x in nb[1:] if int(x) not in used]
        half2 = _grow([n_max, free[0]], used | {free[0]}, g, xyz, p) if free else [n_max]
        path = np.array(half2[::-1][:-1] + half1, dtype=int)
        if len(path) >= p.min_path_nodes:
            paths.append(path)
    paths.sort(key=lambda q: -float(g.intensity[q].sum()))
    return paths
