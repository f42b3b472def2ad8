"""Relational shape description of one image's hem elements (paper 000, sec. V-A, V-B).

The shape is the set of relative transforms between hem-element pairs, iT_j = (oT_i)^-1 oT_j
(eq. 2), each written as a 6-D posture vector x' = (alpha x, alpha y, alpha z, phi, theta, psi)
(sec. V-A), and clustered by k-means to k representative vectors per image (sec. V-B).
"""

from __future__ import annotations

import numpy as np

from .frames import euler_xyz
from .params import HemParams


def posture_vectors(frames: np.ndarray, alpha_per_m: float, max_pairs: int | None = None,
                    seed: int = 0) -> np.ndarray:
    """6-D posture vectors x' = (alpha x, alpha y, alpha z, phi, theta, psi) of iT_j = (oT_i)^-1 oT_j
    (eq. 2) for all ordered pairs i != j (sec. V-A).  Ordered pairs are used so the description
    does not depend on element order.  If ``max_pairs`` is given and smaller than N(N-1), a seeded
    random subset of pairs is used.  Returns (P,6) float32."""
    n = len(frames)
    if n < 2:
        return np.zeros((0, 6), np.float32)
    total = n * (n - 1)
    if max_pairs is not None and total > max_pairs:
        rng = np.random.default_rng(seed)
        flat = rng.choice(total, size=max_pairs, replace=False)
        i = flat // (n - 1)
        j = flat % (n - 1)
        j = j + (j >= i)
    else:
        i, j = np.nonzero(~np.eye(n, dtype=bool))
    Ri, ti = frames[i, :3, :3], frames[i, :3, 3]
    Rj, tj = frames[j, :3, :3], frames[j, :3, 3]
    Rit = np.swapaxes(Ri, -1, -2)
    t = np.einsum("pij,pj->pi", Rit, tj - ti)
    R = Rit @ Rj
    return np.concatenate([alpha_per_m * t, euler_xyz(R)], axis=1).astype(np.float32)


def cluster_postures(vectors: np.ndarray, k: int, seed: int = 0, max_iter: int = 30) -> np.ndarray:
    """k-means (scikit-learn Lloyd, seeded, initialised with k random vectors -- k-means++ init
    costs 10x more at k = 1000 -- at most ``max_iter`` iterations) of posture vectors to k
    centres (sec. V-B).  Fewer vectors than k: the vectors themselves, repeated cyclically to k rows
    (repeats do not change eq. 9).  k = 0 returns the vectors unchanged."""
    if k <= 0 or len(vectors) == 0:
        return vectors.astype(np.float32)
    if len(vectors) <= k:
        reps = np.resize(np.arange(len(vectors)), k)
        return vectors[reps].astype(np.float32)
    from sklearn.cluster import KMeans

    km = KMeans(n_clusters=k, init="random", n_init=1, max_iter=max_iter, random_state=seed, algorithm="lloyd")
    with one_thread():   # OpenMP spin-waiting makes small fits 10x slower on a busy machine
        km.fit(vectors)
    return km.cluster_centers_.astype(np.float32)


_CONTROLLER = None


def one_thread(user_api: str | None = None):
    """Context manager: BLAS and OpenMP (or only ``user_api``) limited to one thread.  One
    ``threadpoolctl.ThreadpoolController`` made at first use and kept: making one scans the loaded
    libraries (~9 ms), which ``threadpool_limits`` does on every call."""
    global _CONTROLLER
    if _CONTROLLER is None:
        import sklearn.cluster  # noqa: F401  (its OpenMP runtime loaded before the scan)
        from threadpoolctl import ThreadpoolController
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api=user_api)


def describe_shape(frames: np.ndarray, params: HemParams) -> np.ndarray:
    """Global shape information of one image: posture vectors, clustered to ``n_clusters``."""
    vecs = posture_vectors(frames, params.alpha_per_m, params.max_pairs_for_clustering if params.n_clusters > 0 else None,
                           seed=params.kmeans_seed)
    return cluster_postures(vecs, params.n_clusters, params.kmeans_seed, params.kmeans_max_iter)
