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
the drum) among the poses the gripper can close on. Every candidate (every wrinkle frame, or with the
stand-in every ``cell_m`` cell, not only the ``max_poses`` farthest: those all lie on the flat far end of
the sheet) is snapped and scored with the wrinkle operator's gripper-aware fold estimate
(``operators.wrinkles.poses.refine_fold`` over ``fold_heights`` on the wrinkle step's projected height
map of P_D above the front plane; imported, not copied): the pose becomes its best of 9 variants (+-10
deg, +-5 mm) and its score is the mean fold over the variants. Poses scoring at least ``min_fold_m``
come first, farthest from the drum centre first; then the others, largest fold first (with no fold
anywhere the best-folded pose is the best guess); ``max_poses`` are kept.
``min_fold_m`` = 2 cm, twice the physics rule's 1 cm: the estimate is made on the noisy ToF height map
and a pose scoring 1.1-1.8 cm often has no fold on the mesh. Measured (``sim.grasp.pinch_analysis`` on
every candidate of bath-towel scenes 0 and 3, the scenes that chose the value, so not held out): score
>= 1 cm 10 / 17 candidates pinchable, >= 2 cm 5 / 5; first runs with 1 cm and the 20 farthest cells
only: bath towel 7 / 11, shirt 6 / 11 (paper rule 5 / 11, 2 / 11).
Measured and rejected: a hem pose at the far end (the P_D point farthest from the drum, x along the
far boundary, y radial, centred 0 / 5 / 10 mm inside the edge, on P_D or its interior points): 0 / 5
scenes pinchable (``off_cloth`` or ``no_fold_between_fingers``): the edge the camera sees there is not
a free hem the fingers can reach.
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
    selection: str = "fold"      # "fold" (farthest among poses with a fold, default) or "distance" (the paper)
    min_fold_m: float = 0.02     # "fold": estimated fold (mean over the refine variants) a pose needs


def _fold_ranked(poses: np.ndarray, pts: np.ndarray, plane: np.ndarray, centre: np.ndarray, projected,
                 p: RecoveryParams) -> tuple[np.ndarray, np.ndarray]:
    """``poses`` refined and ranked by the ``"fold"`` selection (module docstring), with their scores (m).
    ``projected``: the wrinkle step's ``ProjectedMap`` of ``pts`` (computed here when None)."""
    from operators.wrinkles.core import WrinkleParams
    from operators.wrinkles.entropy import projected_entropy_map
    from operators.wrinkles.poses import fold_heights, refine_fold

    # The fold estimate as the recovery figures were measured with (README): pads read the height map
    # cell by cell. The wrinkle operator's later pad window (max over 1.5 cm, tuned on bin scenes)
    # lowers the estimate, so ``min_fold_m`` would need recalibrating on washer scenes first.
    wp = WrinkleParams(pad_height_window_m=0.0)
    pm = projected if projected is not None else projected_entropy_map(pts, plane, wp, None)

    def fold_of(T):
        return fold_heights(T, pm.height_m, pm.origin, pm.axes, pm.lower_uv_m, pm.resolution_m, wp)

    refined, folds = refine_fold(poses, fold_of, wp)
    dist = np.linalg.norm(refined[:, :3, 3] - centre, axis=1)
    folded = folds >= p.min_fold_m
    order = np.lexsort((np.where(folded, -dist, -folds), ~folded))
    return refined[order], folds[order]


def _stand_in_poses(points: np.ndarray, plane: np.ndarray, drum_centre: np.ndarray, p: RecoveryParams,
                    max_poses: int | None = None) -> np.ndarray:
    from scipy.spatial import cKDTree

    n = plane[:3] / np.linalg.norm(plane[:3])
    keys = np.floor(points / p.cell_m).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    tree = cKDTree(points)
    poses = []
    for c in np.flatnonzero(counts >= p.min_cell_points):
        o = points[inv == c].mean(axis=0)
        nb = points[tree.query_ball_point(o, p.neighbourhood_m)]
        q = nb - nb.mean(axis=0)
        q = q - np.outer(q @ n, n)
        x = np.linalg.svd(q, full_matrices=False)[2][0] if len(q) >= 3 else np.cross(n, [1.0, 0, 0])
        x = x - (x @ n) * n
        if np.linalg.norm(x) < 1e-9:
            continue
        x /= np.linalg.norm(x)
        z = -n
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[:3, 3] = o
        poses.append(T)
    if not poses:
        return np.zeros((0, 4, 4))
    P = np.array(poses)
    order = np.argsort(-np.linalg.norm(P[:, :3, 3] - drum_centre, axis=1), kind="stable")
    return P[order][: p.max_poses if max_poses is None else max_poses]


def recovery_poses(P_D: np.ndarray, plane: np.ndarray, drum_centre: np.ndarray,
                   params: RecoveryParams = RecoveryParams(),
                   snap_points: np.ndarray | None = None) -> tuple[np.ndarray, str]:
    """Grasp poses (N, 4, 4) in the frame of ``P_D`` (camera), ranked by ``params.selection`` (module
    docstring; ``"distance"``: farthest from ``drum_centre`` first), and the name of the method that made
    them (``wrinkles`` or ``stand_in``). ``plane``: (4,) reference plane n.x + d = 0 with n toward the
    camera (the machine front)."""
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
    if grasps_from_cloud is not None:
        res = grasps_from_cloud(pts, np.asarray(plane, np.float64), drum_centre=centre)
        projected = res.projected
        if len(res.poses):
            poses, how = res.poses.copy(), "wrinkles"
    if not len(poses):
        # "fold" scores every cell: the max_poses farthest cells are all on the flat far end of a sheet
        poses = _stand_in_poses(pts, np.asarray(plane, np.float64), centre, params,
                                None if params.selection == "distance" else len(pts))
    if len(poses):
        from scipy.spatial import cKDTree

        snap = pts if snap_points is None or len(snap_points) == 0 else np.asarray(snap_points, np.float64)
        poses[:, :3, 3] = snap[cKDTree(snap).query(poses[:, :3, 3])[1]]
        order = np.argsort(-np.linalg.norm(poses[:, :3, 3] - centre, axis=1), kind="stable")
        poses = poses[order]
        if params.selection == "fold" and grasps_from_cloud is not None:
            poses = _fold_ranked(poses, pts, np.asarray(plane, np.float64), centre, projected, params)[0]
        poses = poses[: params.max_poses]
    return poses, how
