"""Recovery grasp poses from the segmented difference map (paper 001 sec. IV-C and VI).

"The segmented P_D is employed directly from step 2" of the wrinkle algorithm (sec. III), and the pose
most distant from the drum centre is preferred "since this would allow the insertion of a greater
portion of the cloth inside the drum" (sec. VI). ``recovery_poses`` is that boundary: when the wrinkle
operator (``operators.wrinkles``) is importable its ``grasps_from_cloud`` does steps 2-4 with the
washer's front plane as the reference plane; until then (and when it finds no wrinkle) a stand-in
places one pose per ``cell_m`` cell of P_D:

- origin: the centroid of the cell's points;
- z (approach): into the machine front, -n of the reference plane;
- x (gripper sliding axis): the principal direction, within the plane, of the P_D points within
  ``neighbourhood_m``, the direction along which the cloth hangs (for a sheet hanging from the door: the
  direction of its folds);
- ranked farthest from the drum centre first (sec. VI).

Whichever made them, each pose origin is then moved to the nearest of ``snap_points`` (default P_D;
the core passes the P_D points at least 2 pixels inside the segmented region, whose depth is the
cloth's and not the machine's behind a border pixel), orientation kept:
the wrinkle splines are smoothed through supervoxel centroids and their outermost pose, the one the
ranking picks, may lie off the cloth (1 of 3 simulator recoveries failed "off_cloth", more than 1.5 cm
from the cloth surface, before this).

Selection (``RecoveryParams.selection``). ``"distance"`` is the paper's plain rule: farthest from the
drum centre first. Measured with main's physics pinch rule (``sim.grasp``: a fold >= 1 cm above the
fingertips or a free edge between the pads) that pose often lands on the flat sheet hanging down the
front, where the fingers close on nothing (``no_fold_between_fingers``; bath towel 8/14 on a subset).
Choice, beyond the paper (default ``"fold"``): keep the paper's intent (push back the part farthest from
the drum) with a pose the gripper can close on, in two steps.

1. The free hem at the hanging tip. ``hem_poses`` (the core passes them from the difference mask and the
   depth image) finds the region's boundary pixels where the cloth ends in front of the machine or the
   floor (every outside pixel within 3 px valid and >= ``hem_background_m`` behind; not within
   ``hem_border_px`` of the image border, where the cloth leaves the view) and puts a pose across the
   edge there (z = -n, y outward across the edge, x along it: the pads straddle the free edge, the
   physics rule's edge pinch). When the farthest of them is within ``hem_reach_m`` (2 cm) of the
   farthest P_D point, i.e. the tip the paper would push back ends in a visible free edge, it is the
   first pose. Hand towels: the whole towel is in view and its lower hem is the tip; bath towels run
   out of the view at the bottom (on the floor), there the tip is the image border and step 2 decides.
2. The farthest robust fold. Candidates: every wrinkle frame and every ``cell_m`` stand-in cell (the
   frames alone were 3-6 in some scenes and all flat), snapped as above, scored with the wrinkle
   operator's gripper-aware fold estimate (``operators.wrinkles.poses.fold_heights`` on the wrinkle
   step's projected height map of P_D above the front plane, imported) at 9 variants (0, +-10 deg about
   z x 0, +-5 mm along y, as ``refine_fold``); the pose becomes its best variant. Robust score = the
   smallest fold over the 9 variants. Poses with a robust score >= ``min_fold_m`` (2 cm) come first,
   farthest from the drum centre first; then the others by the fold at the candidate itself (unshifted).
3. The pinch replayed on the seen surface decides (session 6; when the core passes ``surface_points``, every
   valid pixel of the frame): ``pinch_replay`` re-runs the physics rule's approach and close (``sim.grasp``
   rules 2-3, the same gripper) on the depth points themselves, cloth and machine alike: the tips stop 4 mm
   beyond the nearest point under either pad (at most 2 cm beyond the origin), the fold is the height of the
   nearest point between the pads above them. A pad whose footprint (widened by ``pinch_margin_m``, 4 mm, for
   the pose's error) holds no seen point in one of its 5 mm strips along x scores -1: the camera saw nothing
   there, and cloth it did not see (below an overhang, at grazing incidence: no ToF return) is what stopped
   the fingers early in the failures. The fold candidates are re-sorted by that estimate, step 2's order
   breaking ties (many reach the 3 cm pad length); the free hem of step 1 stays first.
   Why: the height map is the wrong model even on noise-free depth. Over the 25 tuning scenes' candidates
   (2073 fold poses) the map's robust score predicts the mesh's pinch with an AUC of 0.78 on the stored
   frames and 0.75 on the noise-free ones; the replay on the same points: 0.85 noisy, 0.91 noise-free
   (without the coverage rule; with it the AUC is lower, the top pick better). The map fills unseen cells
   by smoothing, so a pad over a hole reads the sheet's height. Top-1 (offline, the 42 washer5 scenes x 4
   noise realisations, 166 frames; this was chosen on them): previous rule 137 / 166 (0.83); this one
   149 / 166 (0.90): shirts tuning 48 / 52, held out 32 / 40 (previously 43, 24); hand towels 44 / 48 and
   25 / 26 (46, 24). Also measured there, not taken: margin 0 or 8 mm 132, 138 / 166; the best replay over
   all candidates with the hem not first 140; the sum of replay and map score 150; the smallest replay over
   the 9 variants (stored frames only: 28 / 42 against 39 / 42; a shifted pad leaves the seen surface); the replay on the per-pixel median of 4
   or 8 frames (a static camera's stream) 146 and 150 / 166 (not needed: a single frame does as well).

Measured on the 62 cloth scenes of the previous shift's table (``sim.grasp.pinch_analysis`` at the top
pose; these scenes chose the rule, so they are not held out; the new shirt scenes are):
previous "fold" (wrinkle frames only, mean fold over the variants >= 2 cm) bath towel 21 / 27, hand
towel 18 / 22, shirt 9 / 13; frames + cells with the robust score (step 2 alone) 25 / 27, 17 / 22,
11 / 13; with step 1: 25 / 27, 19 / 22, 11 / 13. The fold estimate's calibration over all 3414
candidates (share pinchable): mean fold over the variants 1-2 cm 0.73, 2-3 cm 0.90, >= 3 cm 0.95; robust
score 1-2 cm 0.85, >= 2 cm 1.0 (11 candidates). Measured and rejected (same scenes, top pose):
- the pinch rule replayed on the P_D points (pads' columns, the model P_O as the static world) instead
  of the height map: 5-11 / 16 bath towels, with the approach along the front normal, the local
  surface normal or straight down (the map: 14 / 16);
- approach along the camera's optical axis (height map on the image plane): 13-14 vs 14 / 16;
- a local search per candidate (yaw 0-165 deg x shift +-1 cm, best robust score): 14 / 20 bath
  towels against 17 / 20 (previous) and 20 / 20 (step 2): the maximum over 60 noisy estimates picks noise;
- a logistic model of pinchability on the fold statistics (5-fold cross-validated): 42-46 / 62;
- free-edge poses as the only rule: hand towel 19 / 22 but bath towel 4 / 23, shirt 4 / 13 (side
  silhouettes of bath towels and shirts are rolled edges, not free hems); the pose turned to the
  local surface normal 13 / 27, 12 / 22, 6 / 13; approaching in the sheet's plane (jaws either side of
  the sheet): 6 / 22 hand towels, the back finger hits the machine front (``fingers_blocked``).
The earlier rejected hem pose (P_D's farthest point, 0 / 5) was the image border of bath towels.
- the wrinkle operator's later pad read (the higher of the smoothed map and the 3x3 median of the raw
  cell heights, ``height_raw_m``, tuned on bin scenes): 22 / 27, 20 / 22, 10 / 13 against 25, 19, 11.
Several frames (``history``; measured in washer5, an option, not the default: node param
``fold_frames`` (1), ``laundry eval washer --frames N``). The node gets a stream; while the camera and the
cloth stay put, each frame's ToF noise is new. Each candidate of the current frame (refined on it as above) is scored on the height maps of the
earlier frames whose registered machine pose agrees within 5 mm / 1 deg (``core``) too: its robust score
becomes the mean of the per-frame robust scores (the same 9 variants on each map); robust >= ``min_fold_m``
farthest first as above, the others by that mean (one frame: by the unshifted fold, as before). Why: the
single-frame score is one noisy draw, and the top pose was often the candidate whose draw was high.
Measured (offline first, on the 13 shirt + 12 hand towel tuning scenes, 4 triples of frames each, the
other frames' nearest candidate within 1.5 cm / 20 deg standing in for re-scoring): mean 46 / 52 shirts,
46 / 48 towels against 43 / 52, 44 / 48 with one frame (the smallest of the 3 instead of the mean:
43 / 52, 44 / 48). Then ``laundry eval washer --physics --frames 3`` against ``--frames 1`` (main's rule) on
the same scenes (README): tuning shirts 11 / 13 both, hand towels 12 / 12 both; held out shirts 14 / 18
against 12 / 18 (8 fresh scenes of seed 920: 6 / 8 both, one won one lost; 10 of seed 900: 8 / 10 against
6 / 10, but these 10 had been looked at, candidate by candidate, before it was implemented), hand towels
9 / 10 against 8 / 10. Then on scenes generated after it was implemented (strictly held out: shirts seed
940, hand towels seed 970): shirts 8 / 10 against 9 / 10, hand towels 6 / 8 against 7 / 8. Over the
scenes never looked at (seeds 920, 940, 970) it won 1 and lost 3 (README), so the default stays one frame. CPU: +0.07 s per frame in the poses
stage (2 earlier maps, tracked frames, load ~10); the first frame of a view has no history.

Measured and rejected in washer5 (scenes regenerated: 13 shirts seed 600, 12 hand towels seed 100, the
same seeds as the tuning sets above; the pinch rule at the top pose, ``sim.grasp.pinch_analysis``; "frames":
the stored frame plus 3 more noise realisations of the same scene, ``sim.dataset.render_frame``, as the
stream of a static camera gives them; this rule: shirts 43 / 52 frames, hand towels 46 / 48):
- several frames fused before the difference map (per-pixel median of 8 frames) and, as the limit, the
  noise-free depth: shirts 6 / 11 and 6 / 11 against 9 / 11 for the single frame (mean of 8: 2 / 4). With
  less noise the fold estimate ranks no better and the free-edge test accepts more shirt silhouettes;
- the pose origin moved onto the smoothed height map (the snapped P_D point carries the frame's ~1 cm range
  noise; 1 top pose of 11 was ``off_cloth`` at 16 mm): off-cloth candidates 29 -> 67 of 1250, top 9 / 11 both;
- the variants' best pose replaced by the candidate itself: 10 / 13 shirts against 11 / 13 (stored frames);
  the fallback by the robust score instead of the unshifted fold: 41 / 52 shirts; ``min_fold_m`` 1.5 / 1 cm: 40, 36 / 52 (hand towels 46, 48 / 48); no
  free-hem step: shirts 44 / 52 but hand towels 39 / 48;
- fold candidates near a free-edge pose (within 3 cm; robust score >= 0.5 cm) pinch more often than the
  others (shirts 195 / 234 against 329 / 625, hand towels 203 / 227 against 21 / 42), but preferring them
  (first, after the >= 2 cm ones, or by score; within 2 or 3 cm): shirts 33-44 / 52, hand towels 47-48 / 48
  against 43, 46: the pooled rate comes from the scenes with many such candidates.
Why shirts stay under 0.9: the free edge seen in the image is mostly not the cloth's edge. Of 561 free-edge
poses on the shirt scenes, 233 had a mesh boundary within 2 cm (101 pinched), the other 328 are silhouettes
where the sheet folds back (9 pinched); hand towels: 98 of 135 (75 pinched). The fold failures are the
scenes without any candidate scoring >= 2 cm, and 4 of the 9 failing frames missed the 1 cm fold by <= 2 mm.
Figures: operators/washer/README.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RecoveryParams:
    cell_m: float = 0.04
    neighbourhood_m: float = 0.05
    min_cell_points: int = 10
    max_poses: int = 20
    selection: str = "fold"      # "fold" (free hem at the tip, else farthest robust fold; default) or "distance" (the paper)
    min_fold_m: float = 0.02     # "fold": the smallest estimated fold over a pose's 9 variants it needs
    hem_reach_m: float = 0.02    # "fold": a free-edge pose this close to P_D's farthest distance comes first
    hem_border_px: int = 4       # free edges: ignore the region's boundary this close to the image border
    hem_background_m: float = 0.01   # free edges: every outside pixel within 3 px this far behind the cloth
    hem_cell_m: float = 0.02     # free edges: one pose per cell of this size
    pinch_margin_m: float = 0.004    # "fold": pad footprints widened by this for the pinch replay (pose error)
    pinch_cell_m: float = 0.005      # "fold": each pad needs a seen point in every strip this wide along x
    pinch_radius_m: float = 0.06     # "fold": the replay reads the seen points within this of the pose
    max_insertion_m: float = 0.02    # the fingertips go at most this far beyond the pose origin
    pad_length_m: float = 0.03       # fabric this far above the tips can be between the pads


def hem_poses(mask: np.ndarray, depth_m: np.ndarray, K: np.ndarray, plane: np.ndarray, drum_centre: np.ndarray,
              p: RecoveryParams = RecoveryParams()) -> np.ndarray:
    """Poses across the cloth's free edges in the image, (N, 4, 4) camera frame, farthest from
    ``drum_centre`` first (module docstring, "fold"). ``mask``: the segmented difference region (H, W);
    ``depth_m``: the depth image it came from; ``plane``: the reference plane (n toward the camera).

    A boundary pixel of the region (valid depth, 3x3 erosion) is a free-edge pixel when it is at least
    ``hem_border_px`` from the image border and every pixel outside the region within 3 px has depth and lies
    at least ``hem_background_m`` behind the cloth (the machine or the floor seen past the cloth's edge, not
    the image border, a hole or something in front). Its point: the pixel's ray at the median depth of the
    region's interior pixels (5x5 erosion) within 4 px (ToF edge pixels mix cloth and background). Pose:
    origin there, z = -n (into the front, as the wrinkle frames), y = outward across the edge (from the mean
    of the region's points within 3 cm, in the plane), x = y cross z, along the edge; one per
    ``hem_cell_m`` cell."""
    from scipy import ndimage
    from scipy.spatial import cKDTree

    depth = np.asarray(depth_m, np.float64)
    K = np.asarray(K, np.float64)
    H, W = depth.shape
    valid = np.isfinite(depth) & (depth > 0)
    M = np.asarray(mask, bool) & valid
    if M.sum() < 10:
        return np.zeros((0, 4, 4))
    B = M & ~ndimage.binary_erosion(M, np.ones((3, 3)))
    b = p.hem_border_px
    B[:b], B[H - b:], B[:, :b], B[:, W - b:] = False, False, False, False
    deep = ndimage.binary_erosion(M, np.ones((5, 5)))
    # the cloth's depth at each pixel: median of the interior pixels within 4 px
    z_in = np.where(deep, depth, np.nan)
    rows, cols = np.nonzero(B & ndimage.maximum_filter(deep, 9))
    if not len(rows):
        return np.zeros((0, 4, 4))
    win = np.lib.stride_tricks.sliding_window_view(np.pad(z_in, 4, constant_values=np.nan), (9, 9))[rows, cols]
    zc = np.nanmedian(win.reshape(len(rows), -1), axis=1)
    # outside the region within 3 px: every pixel valid and hem_background_m behind the cloth
    behind = np.where(M, np.inf, np.where(valid, depth, -np.inf))
    nearest_behind = ndimage.minimum_filter(behind, 7, mode="constant", cval=np.inf)[rows, cols]
    has_outside = ndimage.maximum_filter(~M, 7, mode="constant", cval=False)[rows, cols]
    keep = has_outside & (nearest_behind >= zc + p.hem_background_m)
    rows, cols, zc = rows[keep], cols[keep], zc[keep]
    if not len(rows):
        return np.zeros((0, 4, 4))
    v, u = np.nonzero(M)
    pts = np.column_stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(len(u))]) * depth[v, u, None]
    O = np.column_stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], np.ones(len(cols))]) * zc[:, None]
    nbs = cKDTree(pts).query_ball_point(O, 0.03)
    count = np.array([len(i) for i in nbs])
    mean = np.array([pts[i].mean(axis=0) if len(i) else np.zeros(3) for i in nbs])
    n = np.asarray(plane[:3], np.float64) / np.linalg.norm(plane[:3])
    y = O - mean
    y -= np.outer(y @ n, n)
    norm = np.linalg.norm(y, axis=1)
    ok = (count >= 10) & (norm >= 1e-4)
    if not ok.any():
        return np.zeros((0, 4, 4))
    O, y = O[ok], y[ok] / norm[ok, None]
    P = np.tile(np.eye(4), (len(O), 1, 1))
    P[:, :3, 0], P[:, :3, 1], P[:, :3, 2], P[:, :3, 3] = np.cross(y, -n), y, -n, O
    P = P[np.argsort(-np.linalg.norm(O - np.asarray(drum_centre, np.float64), axis=1), kind="stable")]
    _, first = np.unique(np.floor(P[:, :3, 3] / p.hem_cell_m).astype(np.int64), axis=0, return_index=True)
    return P[np.sort(first)]


def _fold_ranked(poses: np.ndarray, pts: np.ndarray, plane: np.ndarray, centre: np.ndarray, projected,
                 p: RecoveryParams, history=()) -> tuple[np.ndarray, np.ndarray]:
    """``poses`` refined and ranked by the ``"fold"`` selection's fold part (module docstring), with their
    robust scores (m, the smallest fold over the variants). ``projected``: the wrinkle step's
    ``ProjectedMap`` of ``pts`` (computed here when None). ``history``: the ``ProjectedMap`` of earlier
    frames of the same static view; given, the robust score is the mean of the per-frame robust scores
    (current frame included) and the poses without a robust score >= ``min_fold_m`` follow by that mean
    (module docstring, "Several frames"); the refinement stays the current frame's."""
    from operators.wrinkles.core import WrinkleParams
    from operators.wrinkles.entropy import projected_entropy_map
    from operators.wrinkles.poses import fold_heights, pose_variants

    # The fold estimate as the recovery figures were measured with (README): pads read the height map
    # cell by cell (the wrinkle operator's pad window, tuned on bin scenes, is off).
    wp = WrinkleParams(pad_height_window_m=0.0)
    pm = projected if projected is not None else projected_entropy_map(pts, plane, wp, None)
    if len(poses) == 0:
        return poses, np.zeros(0)
    V = pose_variants(poses, wp)                             # (9, N, 4, 4), the unchanged pose first
    F = fold_heights(V.reshape(-1, 4, 4), pm.height_m, pm.origin, pm.axes, pm.lower_uv_m, pm.resolution_m, wp)
    F = np.where(np.isfinite(F), F, -1.0).reshape(len(V), len(poses))
    k = np.arange(len(poses))
    refined = V[np.argmax(F, axis=0), k]                     # first maximum: the unchanged pose wins ties
    robust, own = F.min(axis=0), F[0]
    if len(history):
        H = V.reshape(-1, 4, 4)
        per_frame = [robust]
        for m in history:
            G = fold_heights(H, m.height_m, m.origin, m.axes, m.lower_uv_m, m.resolution_m, wp)
            per_frame.append(np.where(np.isfinite(G), G, -1.0).reshape(len(V), len(poses)).min(axis=0))
        robust = np.mean(per_frame, axis=0)
        own = robust
    dist = np.linalg.norm(refined[:, :3, 3] - centre, axis=1)
    folded = robust >= p.min_fold_m
    order = np.lexsort((np.where(folded, -dist, -own), ~folded))
    return refined[order], robust[order]


def pinch_replay(poses: np.ndarray, surface_points: np.ndarray, p: RecoveryParams = RecoveryParams()) -> np.ndarray:
    """The fold (m) between the pads at each pose (N, 4, 4) as the physics pinch rule (``sim.grasp``, rules
    2-3) would find it on the surface the camera saw, ``surface_points`` (every valid depth pixel, cloth and
    machine alike, same frame as the poses): the pads (``operators.wrinkles`` gripper: 2 cm wide, 8 mm thick,
    4 cm apart) come along z; the tips stop ``finger_compression_m`` beyond the nearest seen point under
    either pad, at most ``max_insertion_m`` beyond the pose origin; the fold is how far the nearest point
    between the pads lies above the tips (within ``pad_length_m``), 0 when none does. -1 where a pad's
    footprint (widened by ``pinch_margin_m``) has no seen point in one of its ``pinch_cell_m`` strips along
    x: the camera saw nothing there, and cloth it did not see can stop the pad (module docstring)."""
    from scipy.spatial import cKDTree
    from operators.wrinkles.poses import PoseParams

    g = PoseParams()
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    pts = np.asarray(surface_points, np.float64).reshape(-1, 3)
    out = np.full(len(poses), -1.0)
    if not len(poses) or len(pts) < 3:
        return out
    half_w, half_gap, m = g.finger_width_m / 2, g.gripper_opening_m / 2, p.pinch_margin_m
    strips = max(1, int(round(g.finger_width_m / p.pinch_cell_m)))
    tree = cKDTree(pts)
    for i, (T, idx) in enumerate(zip(poses, tree.query_ball_point(poses[:, :3, 3], p.pinch_radius_m))):
        o = (pts[idx] - T[:3, 3]) @ T[:3, :3]
        ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
        across = np.abs(ox) <= half_w + m
        strip = np.clip(((ox + half_w) / p.pinch_cell_m).astype(int), 0, strips - 1)
        tip, seen = p.max_insertion_m, True
        for side in (-1.0, 1.0):
            pad = across & (side * oy >= half_gap - m) & (side * oy <= half_gap + g.finger_thickness_m + m)
            if len(np.unique(strip[pad])) < strips:
                seen = False
                break
            tip = min(tip, float(oz[pad].min()) + g.finger_compression_m)
        if not seen:
            continue
        between = oz[across & (np.abs(oy) < half_gap)]
        between = between[(between <= tip) & (between >= tip - p.pad_length_m)]
        out[i] = tip - float(between.min()) if len(between) else 0.0
    return out


def _stand_in_poses(points: np.ndarray, plane: np.ndarray, drum_centre: np.ndarray, p: RecoveryParams,
                    max_poses: int | None = None) -> np.ndarray:
    from scipy.spatial import cKDTree

    n = plane[:3] / np.linalg.norm(plane[:3])
    keys = np.floor(points / p.cell_m).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    cells = np.flatnonzero(counts >= p.min_cell_points)
    if not len(cells):
        return np.zeros((0, 4, 4))
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inv, points)
    O = sums[cells] / counts[cells, None]                 # cell centroids
    # in-plane principal direction of the points within neighbourhood_m of each centroid (the first
    # right singular vector of the centred, projected neighbours: the top eigenvector of their scatter)
    nbs = cKDTree(points).query_ball_point(O, p.neighbourhood_m)
    owner = np.repeat(np.arange(len(O)), [len(i) for i in nbs])
    idx = np.concatenate([np.asarray(i, np.int64) for i in nbs]) if len(owner) else np.zeros(0, np.int64)
    k = np.bincount(owner, minlength=len(O)).astype(float)
    Q = points[idx] - np.outer(points[idx] @ n, n)
    s1, s2 = np.zeros((len(O), 3)), np.zeros((len(O), 9))
    if len(owner):                                       # owner is sorted: segment sums
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        s1[owner[starts]] = np.add.reduceat(Q, starts, axis=0)
        s2[owner[starts]] = np.add.reduceat((Q[:, :, None] * Q[:, None, :]).reshape(-1, 9), starts, axis=0)
    s2 = s2.reshape(-1, 3, 3)
    kk = np.maximum(k, 1.0)
    scatter = s2 - s1[:, :, None] * s1[:, None, :] / kk[:, None, None]
    x = np.linalg.eigh(scatter)[1][:, :, -1]
    x[k < 3] = np.cross(n, [1.0, 0, 0])
    x -= np.outer(x @ n, n)
    norm = np.linalg.norm(x, axis=1)
    ok = norm >= 1e-9
    if not ok.any():
        return np.zeros((0, 4, 4))
    x, O = x[ok] / norm[ok, None], O[ok]
    z = np.broadcast_to(-n, x.shape)
    P = np.tile(np.eye(4), (len(O), 1, 1))
    P[:, :3, 0], P[:, :3, 1], P[:, :3, 2], P[:, :3, 3] = x, np.cross(z, x), z, O
    order = np.argsort(-np.linalg.norm(P[:, :3, 3] - drum_centre, axis=1), kind="stable")
    return P[order][: p.max_poses if max_poses is None else max_poses]


def recovery_poses(P_D: np.ndarray, plane: np.ndarray, drum_centre: np.ndarray,
                   params: RecoveryParams = RecoveryParams(),
                   snap_points: np.ndarray | None = None,
                   hem: np.ndarray | None = None, history=(), maps: list | None = None,
                   surface_points: np.ndarray | None = None) -> tuple[np.ndarray, str]:
    """Grasp poses (N, 4, 4) in the frame of ``P_D`` (camera), ranked by ``params.selection`` (module
    docstring; ``"distance"``: farthest from ``drum_centre`` first), and the name of the method that made
    them (``wrinkles``, ``stand_in``, ``wrinkles+stand_in`` or, with the free hem first, ``hem+...``).
    ``plane``: (4,) reference plane n.x + d = 0 with n toward the camera (the machine front). ``hem``:
    ``hem_poses`` of the same frame ("fold" only; None = no free edge known). ``history``: the height maps
    (``ProjectedMap``) of earlier frames of the same static view ("fold" only, module docstring "Several
    frames"); ``maps``: a list the current frame's height map is appended to (for the next frames)."""
    if params.selection not in ("fold", "distance"):
        raise ValueError(f"selection {params.selection!r}: expected 'fold' or 'distance'")
    pts = np.asarray(P_D, np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    centre = np.asarray(drum_centre, np.float64)
    if len(pts) < 3:
        return np.zeros((0, 4, 4)), "none"
    try:
        from operators.wrinkles.core import grasps_from_cloud
    except ImportError:
        grasps_from_cloud = None
    poses, how, projected = np.zeros((0, 4, 4)), "stand_in", None
    fold = params.selection == "fold" and grasps_from_cloud is not None
    if grasps_from_cloud is not None:
        res = grasps_from_cloud(pts, np.asarray(plane, np.float64), drum_centre=centre)
        projected = res.projected
        if maps is not None and projected is not None:
            maps.append(projected)
        if len(res.poses):
            poses, how = res.poses.copy(), "wrinkles"
    if fold:
        # every cell too: the wrinkle frames can be few and flat, the cells find the folds between them
        cells = _stand_in_poses(pts, np.asarray(plane, np.float64), centre, params, len(pts))
        if len(cells):
            how = "wrinkles+stand_in" if len(poses) else "stand_in"
            poses = np.concatenate([poses, cells])
    elif not len(poses):
        poses = _stand_in_poses(pts, np.asarray(plane, np.float64), centre, params)
    if len(poses):
        from scipy.spatial import cKDTree

        snap = pts if snap_points is None or len(snap_points) == 0 else np.asarray(snap_points, np.float64)
        poses[:, :3, 3] = snap[cKDTree(snap).query(poses[:, :3, 3])[1]]
        order = np.argsort(-np.linalg.norm(poses[:, :3, 3] - centre, axis=1), kind="stable")
        poses = poses[order]
        if fold:
            poses = _fold_ranked(poses, pts, np.asarray(plane, np.float64), centre, projected, params, history)[0]
            if surface_points is not None:     # the pinch replayed on the seen surface decides, ties keep that order
                poses = poses[np.argsort(-pinch_replay(poses, surface_points, params), kind="stable")]
    if fold and hem is not None and len(hem):
        tip_m = float(np.linalg.norm(pts - centre, axis=1).max())
        if np.linalg.norm(hem[0, :3, 3] - centre) >= tip_m - params.hem_reach_m:
            poses, how = np.concatenate([hem[:1], poses]), "hem+" + how
    return poses[: params.max_poses], how
