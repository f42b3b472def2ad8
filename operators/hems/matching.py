"""Similarity of shape descriptions and the most similar learning sample (paper 000, eqs. 7, 9, 10).

Descriptions are unit-normalised posture vectors (:func:`unit_rows`); the similarity of an image to
a learning sample is the mean over its vectors of the best cosine against the sample's vectors
(:func:`shape_similarity`).  :func:`match_sample` finds the best sample, with a coarse shortlist
pass (:func:`coarse_descriptor`) before the exact one.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .description import cluster_postures, one_thread


def unit_rows(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return (x / np.maximum(n, 1e-12)).astype(np.float32)


def shape_similarity(query: np.ndarray, samples, workers: int = 1) -> np.ndarray:
    """Similarity of one image to every learning sample, eqs. 7, 9, 10:

        S_n = (1/A) sum_a max_b  x_a . nx_b / (|x_a| |nx_b|)

    ``query`` (A,6); ``samples`` (S,B,6) (the clustered database) or a list of (B_n,6) arrays.
    Dividing by A (not in the paper) keeps S in [-1, 1] and leaves the argmax unchanged.
    Vectors must be pre-normalised with :func:`unit_rows`.  An (S,B,6) array is scored a block of
    samples per (block*B,6)x(6,A) product (the same dot products as one product per sample, without
    a Python step per sample); a list one product per sample, over ``workers`` Python threads.
    BLAS limited to one thread.
    """
    if len(query) == 0 or len(samples) == 0:
        return np.zeros(len(samples), np.float32)
    qt = np.ascontiguousarray(np.asarray(query, dtype=np.float32).T)

    def run(n):
        b = samples[n]
        return float((b @ qt).max(axis=0).mean()) if len(b) else -1.0
    with one_thread("blas"):
        if isinstance(samples, np.ndarray) and samples.ndim == 3 and samples.shape[1] > 0:
            S, B, _ = samples.shape
            block = max(1, _BLOCK_PRODUCTS // (B * qt.shape[1]))
            out = np.empty(S, np.float32)
            for s0 in range(0, S, block):
                blk = np.ascontiguousarray(samples[s0:s0 + block], dtype=np.float32)
                prod = (blk.reshape(-1, blk.shape[2]) @ qt).reshape(len(blk), B, -1)
                out[s0:s0 + len(blk)] = prod.max(axis=1).mean(axis=1)
            return out
        if workers > 1 and len(samples) >= 64:
            with ThreadPoolExecutor(workers) as ex:
                res = list(ex.map(run, range(len(samples))))
        else:
            res = [run(n) for n in range(len(samples))]
    return np.array(res, np.float32)


_BLOCK_PRODUCTS = 250_000
"""Dot products per block of :func:`shape_similarity` (1 MB of float32, in cache: 400 x 50 coarse
vectors against 1000 took 15 ms per query at this size, 45 ms at 2,000,000, one core)."""


def coarse_descriptor(descriptor: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """The k-means centres of a sample's descriptor clustered again to ``k`` (for the shortlist)."""
    return unit_rows(cluster_postures(descriptor, k, seed))


def rank_samples(query: np.ndarray, descriptors: np.ndarray, coarse: np.ndarray | None,
                 shortlist: int, exclude: int | None = None, learning=None):
    """Learning samples by eq. 9 similarity, most similar first: ``(indices, similarities)`` of the
    exactly scored ones (the coarse shortlist, or all without one; see :func:`match_sample`);
    ``learning`` optionally restricts the candidates to these indices."""
    S = len(descriptors)
    valid = np.zeros(S, bool) if learning is not None else np.ones(S, bool)
    if learning is not None:
        valid[np.asarray(learning, int)] = True
    if exclude is not None and 0 <= exclude < S:
        valid[exclude] = False
    cand = np.nonzero(valid)[0]
    if len(cand) == 0:
        return np.zeros(0, int), np.zeros(0, np.float32)
    if coarse is not None and 0 < shortlist < len(cand):
        cs = shape_similarity(query, coarse[cand])
        cand = cand[np.argsort(-cs, kind="stable")[:shortlist]]
    sims = shape_similarity(query, descriptors[cand])
    order = np.argsort(-sims, kind="stable")
    return cand[order], sims[order]


def match_sample(query: np.ndarray, descriptors: np.ndarray, coarse: np.ndarray | None,
                 shortlist: int, exclude: int | None = None):
    """Most similar learning sample by eq. 9: ``(index, similarity)``; (-1, nan) if none.

    Choice (measured in evaluate.py as ``shortlist_recall``): with ``coarse`` descriptors and
    ``shortlist > 0``, eq. 9 is first evaluated against every sample's coarse descriptor
    (~50 vectors), then exactly against the ``shortlist`` best; this is ~10x cheaper at
    k = 1000 and returns the exact argmax whenever it is in the shortlist."""
    idx, sims = rank_samples(query, descriptors, coarse, shortlist, exclude)
    if len(idx) == 0:
        return -1, float("nan")
    return int(idx[0]), float(sims[0])
