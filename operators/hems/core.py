"""The hem-element grasp detector for towels (paper 000): the stages composed into one call.

Pure numpy / scipy / scikit-learn; no messages, no files.  Everything is in the camera optical
frame (x right, y down, z forward); the relative descriptions are invariant to that choice.

Pipeline for one range image (sections III-V of the paper), one module per stage:

1. :mod:`.elements` -- :func:`extract_hem_elements`: pixels far in depth from several neighbours,
   one 4x4 frame per element from a PCA ellipsoid of the upper-side points in a small sphere
   (sec. III-A, Fig. 4).
2. :mod:`.description` -- :func:`posture_vectors`: relative transforms of hem-element pairs (eq. 2)
   as 6-D posture vectors (alpha x, alpha y, alpha z, phi, theta, psi) (sec. V-A);
   :func:`cluster_postures`: k-means to k vectors per image (sec. V-B).
3. :mod:`.matching` -- :func:`shape_similarity`: eqs. 7, 9, 10 against every learning sample at
   once; :func:`match_sample` with a coarse shortlist.
4. :mod:`.voting` -- :func:`vote_grasp_likelihood`: the matched learning sample's relative grasp
   transforms proposed from every input element (eq. 8) vote for nearby input elements (sec. IV-C);
   or, with ``HemParams.transfer = "local"`` (beyond the paper), :mod:`.transfer` --
   :func:`local_transfer_likelihood`: each grasp point of the few most similar samples mapped by a
   rigid fit of the hem elements around it.

:class:`HemGraspDetector` chains them against a :class:`~.database.Database` and returns a
:class:`HemGraspResult`; it never raises on bad input.  Parameters of every stage:
:class:`~.params.HemParams`; frame maths: :mod:`.frames`.  The stages' public names are
re-exported here (``core.extract_hem_elements`` ...).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .database import Database
from .description import cluster_postures, describe_shape, posture_vectors
from .elements import HemElements, extract_hem_elements, fit_support_plane, hem_pixels, prepare_depth
from .frames import euler_xyz, invert_frames, rotation_angle
from .matching import coarse_descriptor, match_sample, rank_samples, shape_similarity, unit_rows
from .params import HemParams
from .transfer import TRANSFERS, align_grasp_points, local_transfer_likelihood, transfer_likelihood
from .voting import likelihood_image, relative_grasp_transforms, select_candidates, vote_grasp_likelihood

__all__ = ["Database", "HemElements", "HemGraspDetector", "HemGraspResult", "HemParams", "cluster_postures", "input_problem",
           "coarse_descriptor", "describe_shape", "euler_xyz", "extract_hem_elements", "fit_support_plane",
           "hem_pixels", "invert_frames", "likelihood_image", "match_sample", "rank_samples", "align_grasp_points",
           "local_transfer_likelihood", "transfer_likelihood", "posture_vectors", "prepare_depth",
           "relative_grasp_transforms", "rotation_angle", "select_candidates", "shape_similarity", "unit_rows",
           "vote_grasp_likelihood"]


@dataclass
class HemGraspResult:
    """Output of :meth:`HemGraspDetector.detect`.

    ``status``: ``ok``; ``bad_input`` (depth not 2-D, unusable K), ``no_valid_depth`` (no depth
    pixel), ``no_cloth`` (a support plane with nothing on it: an empty table), ``no_hem_elements``,
    ``too_few_hem_elements``, ``empty_database`` (method vote without learning samples), ``no_model``
    (method learned without a scorer); ``message`` says more.  Only ``ok`` has grasp candidates.
    ``likelihood`` is the normalised vote map in [0, 1] (see :func:`vote_grasp_likelihood`).
    ``grasp_poses`` (M<=5,4,4) ranked best first, ``grasp_scores`` their likelihoods,
    ``grasp_element_index`` their rows in ``elements``.
    """

    status: str
    elements: np.ndarray
    element_pixels: np.ndarray
    likelihood: np.ndarray
    element_likelihood: np.ndarray
    grasp_poses: np.ndarray
    grasp_scores: np.ndarray
    grasp_element_index: np.ndarray
    matched_sample_id: str = ""
    similarity: float = 0.0
    timings_s: dict = field(default_factory=dict)
    message: str = ""


def _empty_result(status, shape, elements=None, message="", timings=None):
    frames = np.zeros((0, 4, 4)) if elements is None else elements.frames
    pixels = np.zeros((0, 2), int) if elements is None else elements.pixels
    return HemGraspResult(status=status, elements=frames, element_pixels=pixels,
                          likelihood=np.zeros(shape, np.float32), element_likelihood=np.zeros(len(frames)),
                          grasp_poses=np.zeros((0, 4, 4)), grasp_scores=np.zeros(0),
                          grasp_element_index=np.zeros(0, int), timings_s=timings or {}, message=message)


def input_problem(depth: np.ndarray, K: np.ndarray) -> tuple[str, str] | None:
    """``(status, message)`` when the depth image or the intrinsics cannot be used, else None:
    ``bad_input`` (depth not 2-D, K not a 3x3 pinhole matrix with positive focal lengths) or
    ``no_valid_depth`` (no finite depth > 0)."""
    if depth.ndim != 2 or depth.size == 0:
        return "bad_input", f"depth must be a (H, W) image, got shape {depth.shape}"
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        return "bad_input", f"K must be 3x3 with fx, fy > 0 (camera_info.k), got {K.ravel().round(3).tolist()}"
    with np.errstate(invalid="ignore"):
        if not (depth > 0).any():
            return "no_valid_depth", f"no valid depth pixel in the {depth.shape[1]}x{depth.shape[0]} image (all NaN / 0)"
    return None


class HemGraspDetector:
    """Grasp points of a towel from one range image, against a learning database."""

    def __init__(self, database: Database | None, params: HemParams | None = None, scorer=None):
        """``scorer``: a :class:`~.scorer.PairScorer` (``load_scorer``), used when
        ``params.method == "learned"`` (the database is then not needed)."""
        self.params = params or (database.params if database is not None else HemParams())
        self.database = database
        self.scorer = scorer
        self._relative_cache: dict[int, np.ndarray] = {}

    def relative_for(self, n: int) -> np.ndarray:
        if n not in self._relative_cache:
            db, p = self.database, self.params
            self._relative_cache[n] = relative_grasp_transforms(
                db.sample_elements(n), db.grasp_index[n], p.vote_exclude_radius_m, p.max_voters)
        return self._relative_cache[n]

    def detect(self, depth_m, K, descriptor: np.ndarray | None = None,
               elements: HemElements | None = None, exclude_sample: int | None = None) -> HemGraspResult:
        """Run the whole chain.  ``descriptor``/``elements`` may be passed precomputed (evaluation),
        ``exclude_sample`` leaves one database row out (leave-one-out)."""
        p = self.params
        t0 = time.perf_counter()
        try:
            depth = np.asarray(depth_m, dtype=np.float32)
            K = np.asarray(K, dtype=np.float64)
            shape = depth.shape if depth.ndim == 2 else (0, 0)
            problem = input_problem(depth, K)
            if problem:
                return _empty_result(problem[0], shape, message=problem[1])
            if elements is None:
                elements = extract_hem_elements(depth, K, p)
        except Exception as exc:  # never raise on bad input
            return _empty_result("bad_input", (0, 0), message=f"extraction failed: {exc}")
        t1 = time.perf_counter()
        timings = {"extract_s": t1 - t0}
        if elements.cloth_px == 0:
            return _empty_result("no_cloth", shape, elements, "nothing on the support plane (an empty table?)",
                                 timings)
        if len(elements) == 0:
            return _empty_result("no_hem_elements", shape, elements, "no hem pixels", timings)
        if len(elements) < p.min_elements:
            return _empty_result("too_few_hem_elements", shape, elements, f"{len(elements)} hem elements", timings)
        if p.method == "learned":
            return self._detect_learned(depth, K, elements, shape, timings, t0)
        db = self.database
        if db is None or len(db) == 0 or (exclude_sample is not None and len(db) == 1):
            return _empty_result("empty_database", shape, elements, "no learning data", timings)
        if descriptor is None:
            descriptor = unit_rows(describe_shape(elements.frames, p))
        t2 = time.perf_counter()
        timings["describe_s"] = t2 - t1
        order, sims = rank_samples(descriptor, db.descriptors, db.coarse_descriptors, p.match_shortlist,
                                   exclude_sample)
        best, similarity = int(order[0]), float(sims[0])
        t3 = time.perf_counter()
        timings["match_s"] = t3 - t2
        if p.transfer not in TRANSFERS:
            return _empty_result("bad_input", shape, elements, f"HemParams.transfer must be one of {TRANSFERS}, "
                                 f"got {p.transfer!r}", timings)
        top = order[:max(1, p.local_samples)] if p.transfer == "local" else order[:1]
        L = transfer_likelihood(elements.frames, [(db.sample_elements(n), db.grasp_index[n]) for n in top], p,
                                relative=self.relative_for(best) if p.transfer == "vote" else None)
        cand = select_candidates(elements.frames, L, p.n_candidates, p.candidate_separation_m)
        t4 = time.perf_counter()
        timings["vote_s"] = t4 - t3
        return self._result(elements, K, shape, L, cand, timings, t0, str(db.sample_ids[best]), similarity)

    def _result(self, elements, K, shape, L, cand, timings, t0, match="", similarity=0.0, message=""):
        p = self.params
        zmed = float(np.median(elements.frames[:, 2, 3]))
        radius_px = max(1, int(round(p.element_spacing_m / 2 * K[0, 0] / max(zmed, 1e-3))))
        img = likelihood_image(shape, elements.pixels, L, radius_px)
        timings["total_s"] = time.perf_counter() - t0
        return HemGraspResult(status="ok", elements=elements.frames, element_pixels=elements.pixels,
                              likelihood=img, element_likelihood=L,
                              grasp_poses=elements.frames[cand], grasp_scores=L[cand],
                              grasp_element_index=cand, matched_sample_id=match,
                              similarity=similarity, timings_s=timings, message=message)

    def _detect_learned(self, depth, K, elements, shape, timings, t0) -> HemGraspResult:
        """``method = learned``: the pair scorer ranks the input's own elements (:mod:`.scorer`);
        the element likelihood is the best pair score an element takes part in."""
        if self.scorer is None:
            return _empty_result("no_model", shape, elements, "method learned needs a scorer model", timings)
        from .scorer import rank_from_pairs
        t1 = time.perf_counter()
        try:
            L, pairs, ps = self.scorer.score(elements.frames, depth, K, self.params)
        except Exception as exc:  # never raise on bad input
            return _empty_result("no_hem_elements", shape, elements, f"scoring failed: {exc}", timings)
        cand = rank_from_pairs(elements.frames, pairs, ps, self.params.n_candidates,
                               self.params.candidate_separation_m, L)
        timings["score_s"] = time.perf_counter() - t1
        best = float(ps.max()) if len(ps) else 0.0
        return self._result(elements, K, shape, L, cand, timings, t0, message=f"best pair {best:.2f}")
