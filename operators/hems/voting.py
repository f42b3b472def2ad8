"""Voting for grasp points (paper 000, sec. IV-C, eq. 8), the likelihood image and the candidates.

The matched learning sample's grasp transforms, relative to each of its hem elements
(:func:`relative_grasp_transforms`), are proposed from every input hem element; proposals that land
on input elements vote for them (:func:`vote_grasp_likelihood`).  :func:`likelihood_image` splats the
per-element likelihood into the image, :func:`select_candidates` ranks separated grasp elements.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .frames import invert_frames, quaternion_product, quaternions
from .params import HemParams


def relative_grasp_transforms(frames: np.ndarray, grasp_index, exclude_radius_m: float,
                              max_voters: int) -> np.ndarray:
    """For every learning element C_k not within ``exclude_radius_m`` of a grasp point:
    (kT_i, kT_j) = ((oT_k)^-1 oT_i, (oT_k)^-1 oT_j) (Fig. 6, eq. 2).  Returns (M,2,4,4)."""
    gi = np.asarray(grasp_index, int)
    pos = frames[:, :3, 3]
    d = np.linalg.norm(pos[:, None, :] - pos[gi][None], axis=2).min(axis=1)
    keep = np.nonzero(d > exclude_radius_m)[0]
    if len(keep) > max_voters:
        keep = keep[np.linspace(0, len(keep) - 1, max_voters).astype(int)]
    inv = invert_frames(frames[keep])
    return inv[:, None] @ frames[gi][None]


def vote_grasp_likelihood(frames: np.ndarray, relative: np.ndarray, params: HemParams):
    """Voting of sec. IV-C (eq. 8) with a normalisation that makes the value a fraction.

    Every input element C_l, taken as each learning element C_k, proposes the tentative grasp
    frames oT^_i = oT_l kT_i and oT^_j = oT_l kT_j.  A tentative frame matches the input element m
    nearest to it (within 3 sigma_p) with w = exp(-d^2 / 2 sigma_p^2 - angle^2 / 2 sigma_a^2)
    (position distance d, geodesic angle between the frames).

    Choices (the paper gives none), measured in tests and evaluate.py:

    * a proposal counts only as much as *both* of its tentative frames match: its weight is
      sqrt(w_i w_j), credited to both matched elements.  A true correspondence predicts both grasp
      points; a chance alignment rarely hits twice, so clutter drops from p to about p^2;
    * each C_l supports an element m at most once (the max over its proposals k), and the
      support is averaged over the other input elements:

          L(m) = 1/(N-1) sum_{l != m} max_{k, g} sqrt(w_i w_j) [m is matched by oT^_g]   in [0, 1]

      i.e. the fraction of the input's hem elements that agree m is a grasp point of the matched
      learning shape.  A crumpled towel without visible corners stays low everywhere.

    ``params.vote_pair_consistency = False`` uses w_g alone (the plain vote).  Returns (N,).
    """
    n = len(frames)
    if n < 2 or len(relative) == 0:
        return np.zeros(n)
    M = len(relative)
    # positions of the tentative frames only (N*M*2 x 3); rotations below only for the hits
    Rl, tl = frames[:, :3, :3], frames[:, :3, 3]
    Rk, tk = relative[..., :3, :3], relative[..., :3, 3]               # (M, 2, 3, 3), (M, 2, 3)
    pos = (np.swapaxes(Rl @ tk.reshape(-1, 3).T, 1, 2) + tl[:, None]).reshape(-1, 3)
    tree = cKDTree(tl)
    r = 3.0 * params.vote_position_sigma_m
    knn = min(4, n)
    dist, idx = tree.query(pos, k=knn, distance_upper_bound=r)
    dist = dist.reshape(len(pos), knn)
    idx = idx.reshape(len(pos), knn)
    w = np.zeros((len(pos), knn))
    hit = np.isfinite(dist)
    hp, hc = np.nonzero(hit)
    # geodesic angle between the tentative frame R_l kR_g and R_m, with unit quaternions:
    # 2 acos |q_m . (q_l q_g)| (4 products per hit instead of a 3x3 matrix product)
    # (only for the hits: proposal p is input element p // 2M taken as learning frame p % 2M)
    q_el = quaternions(Rl)
    q_prop = quaternion_product(q_el[hp // (2 * M)], quaternions(Rk.reshape(-1, 3, 3))[hp % (2 * M)])
    dot = np.abs(np.einsum("hi,hi->h", q_prop, q_el[idx[hp, hc]]))
    ang = 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    w[hp, hc] = np.exp(-dist[hp, hc] ** 2 / (2 * params.vote_position_sigma_m ** 2)
                       - ang ** 2 / (2 * params.vote_angle_sigma_rad ** 2))
    best = np.argmax(w, axis=1)
    bw = w[np.arange(len(pos)), best].reshape(n, M, 2)
    bm = np.where(hit[np.arange(len(pos)), best], idx[np.arange(len(pos)), best], 0).reshape(n, M, 2)
    if params.vote_pair_consistency:
        pw = np.sqrt(bw[..., 0] * bw[..., 1])
        bw = np.stack([pw, pw], axis=-1)
    l = np.broadcast_to(np.arange(n)[:, None, None], bm.shape).ravel()
    m = bm.ravel()
    wv = bw.ravel()
    keep = (wv > 0) & (l != m)
    support = np.zeros((n, n))
    np.maximum.at(support, (l[keep], m[keep]), wv[keep])
    return support.sum(axis=0) / (n - 1)


def likelihood_image(shape, pixels: np.ndarray, values: np.ndarray, radius_px: int) -> np.ndarray:
    """Splat element likelihoods into an image (max over discs of ``radius_px``): each element
    writes its disc directly (a few hundred discs of ~30 px instead of dilating the whole image)."""
    img = np.zeros(shape, np.float32)
    if len(pixels):
        yy, xx = np.mgrid[-radius_px:radius_px + 1, -radius_px:radius_px + 1]
        disc = (xx ** 2 + yy ** 2) <= radius_px ** 2
        du, dv = xx[disc], yy[disc]
        u = (pixels[:, 0, None] + du[None]).ravel()
        v = (pixels[:, 1, None] + dv[None]).ravel()
        val = np.repeat(values.astype(np.float32), len(du))
        ok = (u >= 0) & (u < shape[1]) & (v >= 0) & (v < shape[0])
        np.maximum.at(img, (v[ok], u[ok]), val[ok])
    return img


def select_candidates(frames: np.ndarray, scores: np.ndarray, n: int, separation_m: float) -> np.ndarray:
    """Indices of the n best elements, greedily suppressing any closer than ``separation_m`` to
    an already chosen one (ranked best first)."""
    order = np.argsort(-scores, kind="stable")
    chosen = []
    pos = frames[:, :3, 3]
    for i in order:
        if scores[i] <= 0:
            break
        if all(np.linalg.norm(pos[i] - pos[j]) >= separation_m for j in chosen):
            chosen.append(i)
            if len(chosen) == n:
                break
    return np.array(chosen, int)
