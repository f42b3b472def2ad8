"""Local-alignment transfer of grasp points from learning samples to the input (beyond paper 000).

The paper carries a learning sample's grasp points to the input by the relative pose of single
matched hem elements (eq. 8, :mod:`.voting`).  That needs element frames that repeat across images;
under a Kinect-class sensor they do not (docs/experiments/hems.md).  Here each grasp point is
carried by a rigid motion fitted to the *neighbourhood* of hem elements around it instead:

1. the learning sample's hem elements within ``local_radius_m`` of the grasp point (the outline
   around a corner of the towel; at 0.25 m on a hand towel the two edges from it and what folds
   left of the others: a corner's own L of 6 cm fits any bend of a noisy outline);
2. hypotheses of where that neighbourhood lies in the input: each of the ``local_seeds`` learning
   elements nearest the grasp point taken as each input element,
   T = oT_b Rz(spin) (oT_a)^-1 (eq. 2's relative pose read the other way), with ``local_spin_steps``
   spins about the input element's z axis spread over +-``local_spin_rad`` because single frames
   are off by tens of degrees;
3. geometric consistency, as in RANSAC: a moved neighbourhood element is an inlier within
   ``local_inlier_m`` of an input element whose normal (z) is within ``local_normal_max_rad`` of the
   moved one (a towel turned over is not a match); a hypothesis scores its inliers two-sided,
   inliers / (|A| + input elements near the mapped point that no inlier explains) (:func:`_overlap`:
   a one-sided count is fooled by dense clutter);
4. the ``local_refine`` best hypotheses (distinct landing points) are refined by ICP on positions
   (``local_icp_rounds`` rounds of nearest input elements + ``geometry.rotations.fit_rigid``), and the
   grasp point is mapped through the refined motion.

:func:`align_grasp_points` does this for one learning sample; :func:`local_transfer_likelihood`
combines the mapped points of several retrieved samples into a per-element likelihood: each sample
picks the pair of alternatives (one per grasp point) that maximises the product of their inlier
fractions and the agreement of the mapped pair's distance with the sample's, and both points vote
with that weight for the input elements near them (Gaussian of ``local_vote_sigma_m``).  Parameters:
``HemParams.local_*`` (every choice the paper does not make, with the measured reason).  Pure numpy /
scipy; never raises on bad input: a grasp point without a usable neighbourhood or match gets a
status instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from geometry.rotations import fit_rigid

from .frames import invert_frames
from .params import HemParams

STATUSES = ("ok", "few_sample_elements", "few_input_elements", "no_match")
"""Per-grasp-point status of :class:`LocalTransfer`: ``few_sample_elements`` (fewer than
``local_min_elements`` learning elements within ``local_radius_m`` of the grasp point),
``few_input_elements`` (the input has fewer than ``local_min_elements``), ``no_match`` (no hypothesis
puts ``local_min_inlier_fraction`` of the neighbourhood on input elements)."""


@dataclass
class LocalTransfer:
    """Grasp points of one learning sample mapped onto the input by local alignment.

    Per grasp point g (G = 2 for a label pair): ``status`` (G,) one of :data:`STATUSES`;
    ``n_local`` (G,) learning elements within the radius; ``alternatives``: a list of G arrays
    (A_g, 3) of mapped positions (camera frame), best first, with ``scores`` (A_g,) their inlier
    fractions in [0, 1] and ``rmse_m`` (A_g,) the ICP residual of their inliers; ``transforms`` (A_g,
    4, 4) the fitted motions.  ``points`` (G, 3): the best alternative (NaN without one).
    """

    status: np.ndarray
    n_local: np.ndarray
    alternatives: list
    scores: list
    rmse_m: list
    transforms: list

    @property
    def points(self) -> np.ndarray:
        return np.array([a[0] if len(a) else np.full(3, np.nan) for a in self.alternatives]).reshape(-1, 3)

    @property
    def best_scores(self) -> np.ndarray:
        return np.array([s[0] if len(s) else 0.0 for s in self.scores])


def _spins(params: HemParams) -> np.ndarray:
    """(S, 4, 4) rotations about z by ``local_spin_steps`` angles in [-spin, +spin]."""
    n = max(1, int(params.local_spin_steps))
    ang = np.linspace(-params.local_spin_rad, params.local_spin_rad, n) if n > 1 else np.zeros(1)
    out = np.tile(np.eye(4), (len(ang), 1, 1))
    c, s = np.cos(ang), np.sin(ang)
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
    return out


def _inliers(R, t, P, Z, tree, qz, radius, cos_max):
    """For motions (h,3,3),(h,3) of points P (n,3) with normals Z (n,3): (h, n) bool inliers and
    (h, n) index of the nearest input element (len(input) where none within ``radius``)."""
    Rt = np.swapaxes(R, 1, 2)
    moved = P[None] @ Rt + t[:, None]                      # matmul: einsum here cost 4x the KD-tree
    dist, idx = tree.query(moved.reshape(-1, 3), k=1, distance_upper_bound=radius)
    idx = idx.reshape(moved.shape[:2])
    hit = np.isfinite(dist).reshape(idx.shape)
    nz = Z[None] @ Rt
    safe = np.where(hit, idx, 0)
    ok = hit & ((nz * qz[safe]).sum(axis=2) >= cos_max)
    return ok, idx


def _overlap(ok, idx, landing, tree, radius):
    """Two-sided fit score of moved neighbourhoods (h rows): inliers / (|A| + max(|B| - |B hit|, 0)), with A
    the learning neighbourhood, B the input elements within ``radius`` of the mapped grasp point
    (``landing`` (h,3)) and |B hit| the distinct input elements the inliers land on: 1 when the two
    neighbourhoods coincide, low when either has elements the other lacks (a one-sided inlier count
    is fooled by dense clutter and straight edges)."""
    n_in = ok.sum(axis=1)
    nb = np.asarray(tree.query_ball_point(landing, radius, return_length=True)).reshape(-1)
    big = tree.n + 1
    srt = np.sort(np.where(ok, idx, big), axis=1)
    distinct = ((srt[:, 1:] != srt[:, :-1]) & (srt[:, 1:] < big)).sum(axis=1) + (srt[:, 0] < big)
    return n_in / np.maximum(ok.shape[1] + np.maximum(nb - distinct, 0), 1)


def align_grasp_points(query_frames: np.ndarray, sample_frames: np.ndarray, grasp_index,
                       params: HemParams) -> LocalTransfer:
    """Map each grasp point of one learning sample onto the input by a local rigid fit (module doc).

    ``query_frames`` (N,4,4) input hem elements, ``sample_frames`` (M,4,4) the sample's,
    ``grasp_index`` its grasp elements (rows of ``sample_frames``).  Never raises on bad input.
    """
    p = params
    Q = np.asarray(query_frames, float).reshape(-1, 4, 4)
    S = np.asarray(sample_frames, float).reshape(-1, 4, 4)
    gi = np.asarray(grasp_index, int).reshape(-1)
    G = len(gi)
    status = np.array(["ok"] * G, dtype=object)
    n_local = np.zeros(G, int)
    alts, scores, rmses, trans = [], [], [], []

    def none(g, why):
        status[g] = why
        alts.append(np.zeros((0, 3)))
        scores.append(np.zeros(0))
        rmses.append(np.zeros(0))
        trans.append(np.zeros((0, 4, 4)))

    if len(Q) < p.local_min_elements:
        for g in range(G):
            none(g, "few_input_elements")
        return LocalTransfer(status.astype(str), n_local, alts, scores, rmses, trans)
    qpos, qz = Q[:, :3, 3], Q[:, :3, 2]
    tree = cKDTree(qpos)
    spins = _spins(p)
    cos_max = np.cos(p.local_normal_max_rad)
    spos = S[:, :3, 3]
    for g, k in enumerate(gi):
        if not 0 <= k < len(S):
            none(g, "few_sample_elements")
            continue
        d = np.linalg.norm(spos - spos[k], axis=1)
        local = np.nonzero(d <= p.local_radius_m)[0]
        n_local[g] = len(local)
        if len(local) < p.local_min_elements:
            none(g, "few_sample_elements")
            continue
        P, Z = spos[local], S[local, :3, 2]
        seeds = local[np.argsort(d[local], kind="stable")[:max(1, p.local_seeds)]]
        # hypotheses oT_b Rz oT_a^-1 for every seed a, input element b, spin
        hyp = (Q[None, :, None] @ spins[None, None] @ invert_frames(S[seeds])[:, None, None]).reshape(-1, 4, 4)
        sub = np.arange(len(P))
        if 0 < p.local_score_points < len(P):          # hypotheses are scored on a strided subset
            sub = np.linspace(0, len(P) - 1, p.local_score_points).round().astype(int)
        ok, idx = _inliers(hyp[:, :3, :3], hyp[:, :3, 3], P[sub], Z[sub], tree, qz, p.local_inlier_m, cos_max)
        landing = np.einsum("hij,j->hi", hyp[:, :3, :3], spos[k]) + hyp[:, :3, 3]
        frac = _overlap(ok, idx, landing, tree, p.local_radius_m)
        order = np.argsort(-frac, kind="stable")
        # the best hypotheses with distinct landing points of the grasp point
        chosen = []
        for h in order:
            if frac[h] < p.local_min_inlier_fraction or len(chosen) >= p.local_refine:
                break
            if all(np.linalg.norm(landing[h] - landing[c]) > p.local_inlier_m for c in chosen):
                chosen.append(h)
        if not chosen:
            none(g, "no_match")
            continue
        out = []
        for h in chosen:
            R, t = hyp[h, :3, :3], hyp[h, :3, 3]
            for _ in range(p.local_icp_rounds):
                ok_h, idx = _inliers(R[None], t[None], P, Z, tree, qz, 2 * p.local_inlier_m, cos_max)
                ok_h, idx = ok_h[0], idx[0]
                if ok_h.sum() < 3:
                    break
                R, t, _ = fit_rigid(P[ok_h], qpos[idx[ok_h]])
            ok_h, idx = _inliers(R[None], t[None], P, Z, tree, qz, p.local_inlier_m, cos_max)
            ok_h, idx = ok_h[0], idx[0]
            moved = P[ok_h] @ R.T + t
            rmse = float(np.sqrt(np.mean(np.sum((moved - qpos[idx[ok_h]]) ** 2, axis=1)))) if ok_h.any() else np.inf
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            land = R @ spos[k] + t
            out.append((float(_overlap(ok_h[None], idx[None], land[None], tree, p.local_radius_m)[0]), rmse, land, T))
        out.sort(key=lambda x: (-x[0], x[1]))
        keep = [o for o in out if o[0] >= p.local_min_inlier_fraction]
        if not keep:
            none(g, "no_match")
            continue
        alts.append(np.array([o[2] for o in keep]))
        scores.append(np.array([o[0] for o in keep]))
        rmses.append(np.array([o[1] for o in keep]))
        trans.append(np.array([o[3] for o in keep]))
    return LocalTransfer(status.astype(str), n_local, alts, scores, rmses, trans)


def best_pair(transfer: LocalTransfer, sample_frames: np.ndarray, grasp_index, params: HemParams):
    """The pair of alternatives (one per grasp point) of one sample that maximises
    s_1 s_2 exp(-e^2 / 2 sigma_d^2) (sigma_d = ``local_pair_sigma_m``): the mapped label pair must
    agree with the sample.  ``local_pair_mode``: ``"distance"``, e = |p'_1 - p'_2| - |p_1 - p_2| (the
    sample's grasp distance kept); ``"motion"``, e = the mean of |T_1 p_2 - p'_2| and |T_2 p_1 - p'_1|
    (each point's local motion also carries the other point: the towel between them moved almost
    rigidly, which fixes the pair's orientation too).  Returns ``(points (k,3), weight)``; with one
    grasp point mapped, that point alone with its score; ``(zeros, 0)`` with none."""
    ok = [g for g in range(len(transfer.alternatives)) if len(transfer.alternatives[g])]
    if not ok:
        return np.zeros((0, 3)), 0.0
    if len(ok) == 1:
        g = ok[0]
        return transfer.alternatives[g][:1], float(transfer.scores[g][0])
    a, b = ok[0], ok[1]
    gi = np.asarray(grasp_index, int)
    spos = np.asarray(sample_frames, float)[:, :3, 3]
    pa, pb = transfer.alternatives[a], transfer.alternatives[b]
    if params.local_pair_mode == "motion":
        Ta, Tb = transfer.transforms[a], transfer.transforms[b]
        ab = np.einsum("aij,j->ai", Ta[:, :3, :3], spos[gi[b]]) + Ta[:, :3, 3]      # T_1 p_2, (A,3)
        ba = np.einsum("bij,j->bi", Tb[:, :3, :3], spos[gi[a]]) + Tb[:, :3, 3]      # T_2 p_1, (B,3)
        e = 0.5 * (np.linalg.norm(ab[:, None] - pb[None], axis=2) + np.linalg.norm(ba[None] - pa[:, None], axis=2))
    else:
        d0 = np.linalg.norm(spos[gi[a]] - spos[gi[b]])
        e = np.linalg.norm(pa[:, None] - pb[None], axis=2) - d0
    w = transfer.scores[a][:, None] * transfer.scores[b][None] * np.exp(-e ** 2 / (2 * params.local_pair_sigma_m ** 2))
    i, j = np.unravel_index(int(np.argmax(w)), w.shape)
    return np.stack([pa[i], pb[j]]), float(np.sqrt(w[i, j]))


def local_transfer_likelihood(query_frames: np.ndarray, samples, params: HemParams, weights=None):
    """Per-element likelihood (N,) in [0, 1] from several learning samples.

    ``samples``: a list of ``(sample_frames, grasp_index)``, best retrieved first; ``weights`` (len
    samples) optional per-sample weights (default 1).  Every sample's :func:`best_pair` votes its
    mapped points for the input elements with w exp(-d^2 / 2 sigma^2) (sigma =
    ``local_vote_sigma_m``, d the distance to the mapped point); the sum is divided by the summed
    sample weights.  Returns ``(L, transfers)`` with the :class:`LocalTransfer` of every sample."""
    Q = np.asarray(query_frames, float).reshape(-1, 4, 4)
    L = np.zeros(len(Q))
    transfers = []
    wts = np.ones(len(samples)) if weights is None else np.asarray(weights, float)
    if len(Q) == 0 or len(samples) == 0:
        return L, transfers
    qpos = Q[:, :3, 3]
    for (frames, gi), ws in zip(samples, wts):
        tr = align_grasp_points(Q, frames, gi, params)
        transfers.append(tr)
        pts, w = best_pair(tr, frames, gi, params)
        if len(pts) == 0 or w <= 0:
            continue
        d2 = ((qpos[None] - pts[:, None]) ** 2).sum(axis=2)           # (k, N)
        L += ws * w * np.exp(-d2 / (2 * params.local_vote_sigma_m ** 2)).max(axis=0)
    return L / max(float(wts.sum()), 1e-12), transfers


TRANSFERS = ("vote", "local")


def transfer_likelihood(query_frames: np.ndarray, samples, params: HemParams, relative=None) -> np.ndarray:
    """Per-element grasp likelihood (N,) from retrieved learning samples, by ``params.transfer``:
    ``vote`` the paper's eq. 8 voting with the first sample (``relative``: its precomputed
    :func:`.voting.relative_grasp_transforms`, else computed here); ``local`` :func:`local_transfer_likelihood`
    over the first ``params.local_samples``.  ``samples``: ``(sample_frames, grasp_index)`` pairs, most
    similar first.  An unknown ``transfer`` raises ValueError naming the field."""
    from .voting import relative_grasp_transforms, vote_grasp_likelihood
    if params.transfer == "local":
        return local_transfer_likelihood(query_frames, list(samples)[:max(1, params.local_samples)], params)[0]
    if params.transfer != "vote":
        raise ValueError(f"HemParams.transfer must be one of {TRANSFERS}, got {params.transfer!r}")
    if relative is None:
        frames, gi = samples[0]
        relative = relative_grasp_transforms(frames, gi, params.vote_exclude_radius_m, params.max_voters)
    return vote_grasp_likelihood(query_frames, relative, params)
