"""Washing-machine recovery (paper 001 sec. IV) as a pure core: depth image -> registration of the model
P_O (sec. IV-A) -> difference map P_D (sec. IV-B) -> recovery grasp poses (sec. IV-C).

``WasherRecovery(model).process(depth_m, K)`` never raises on bad input; the result's ``status`` says
what happened:

- ``ok``: misplaced cloth found and grasp poses computed;
- ``no_valid_depth``: the image holds fewer than ``min_valid_px`` valid pixels;
- ``no_points`` / ``poor_fit`` / ``implausible_pose``: registration failed (no washer in view, or the
  fit is under the thresholds of ``registration.RegistrationParams``): no transform is to be used;
- ``no_overlap``: the aligned model covers no scene pixel;
- the door's angle is estimated in the registered scene and the door added to the model for the
  difference map (``model.estimate_door_angle``);
- ``no_misplaced_cloth``: the difference map has no region above the threshold (sec. IV-B);
- ``no_grasp``: cloth found but no pose could be placed on it.

Everything is in the camera frame of the input except ``registration.T_washer_camera``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from geometry.camera import back_project, transform_points

from ..depth_fusion import fuse_depth
from .difference import DifferenceParams, DifferenceResult, difference_map
from .model import WasherModel, estimate_door_angle
from .recovery import RecoveryParams, hem_poses, pinch_replay, recovery_poses
from .registration import IMAGE_UP, ModelFeatures, RegistrationParams, RegistrationResult, register

STATUSES = ("ok", "no_valid_depth", "no_points", "poor_fit", "implausible_pose", "no_overlap",
            "no_misplaced_cloth", "no_grasp")


def world_up_in_camera(T_world_camera: np.ndarray) -> np.ndarray:
    """The world's z axis (up) in the camera frame: the ``up_hint_camera`` of ``WasherRecovery.process``."""
    return np.asarray(T_world_camera, np.float64)[:3, :3].T @ np.array([0.0, 0.0, 1.0])


@dataclass
class RecoveryResult:
    status: str
    detail: str
    registration: RegistrationResult | None = None
    difference: DifferenceResult | None = None
    poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))  # camera frame, best first
    pose_method: str = ""
    drum_centre: np.ndarray | None = None      # camera frame
    door_open_rad: float | None = None         # estimated door angle
    door_share: float = 0.0                    # share of the door's (2 cm) points matched at that angle
    frames_used: int = 1                       # frames fused for the pinch replay (this one and earlier ones of the view)
    pose_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per pose: pinch replay score (m); NaN = free hem
    timings_s: dict = field(default_factory=dict)

    @property
    def T_camera_washer(self) -> np.ndarray | None:
        """Pose of the model in the camera frame, only when registration succeeded."""
        return self.registration.T_camera_washer if self.registration is not None and self.registration.ok else None


@dataclass
class WasherRecoveryParams:
    """``registration_stride_px``: the registration uses every n-th pixel (its 2 cm voxels are coarser
    than the pixels anyway); the difference map uses every pixel. ``min_door_share``: the door joins the
    model only when at least this share of its (2 cm) points found scene points at the estimated angle
    (measured with the door in view: 0.19-0.28 on synthetic frames)."""

    registration: RegistrationParams = field(default_factory=RegistrationParams)
    difference: DifferenceParams = field(default_factory=DifferenceParams)
    recovery: RecoveryParams = field(default_factory=RecoveryParams)
    registration_stride_px: int = 2
    min_valid_px: int = 500
    min_door_share: float = 0.05
    same_view_m: float = 0.005            # an earlier frame is fused when its machine pose is this close
    same_view_rad: float = float(np.deg2rad(1.0))


def _same_view(T_a: np.ndarray, T_b: np.ndarray, tol_m: float, tol_rad: float) -> bool:
    """Two ``T_camera_washer`` within ``tol_m`` (origin) and ``tol_rad`` (rotation) of each other."""
    R = T_a[:3, :3].T @ T_b[:3, :3]
    ang = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    return bool(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) <= tol_m and ang <= tol_rad)


class WasherRecovery:
    """The model prepared once (features, KD-trees), then one ``process`` call per depth frame."""

    def __init__(self, model: WasherModel, params: WasherRecoveryParams | None = None):
        self.model = model
        self.params = params or WasherRecoveryParams()
        self.features = ModelFeatures.of(model, self.params.registration)

    def process(self, depth_m: np.ndarray, K: np.ndarray, up_hint_camera: np.ndarray | None = IMAGE_UP,
                T_washer_camera_init: np.ndarray | None = None, depth_history=()) -> RecoveryResult:
        """One frame: depth (H, W) float32 metres, NaN = no data; K 3x3; ``up_hint_camera`` the world's up in
        the camera frame (default: the image's up), see ``registration``. ``T_washer_camera_init``: the
        previous frame's pose to track from (ICP only); when that fails the global search runs.
        ``depth_history``: (``T_camera_washer``, ``depth_m``) of earlier frames, newest last; the newest
        ``recovery.fuse_frames - 1`` whose machine pose agrees with this frame's within ``same_view_m`` /
        ``same_view_rad`` (the camera did not move) are fused with this one (per-pixel median) for the pinch
        replay (``recovery``, step 3); registration and the difference map use this frame alone."""
        p = self.params
        t0 = time.perf_counter()
        depth = np.asarray(depth_m, dtype=np.float32)
        valid = int(np.count_nonzero(np.isfinite(depth) & (depth > 0)))
        if depth.ndim != 2 or valid < p.min_valid_px:
            return RecoveryResult("no_valid_depth", f"{valid} valid pixels (< {p.min_valid_px})")
        pts = back_project(depth, K, stride=p.registration_stride_px)
        reg = None
        if T_washer_camera_init is not None:
            reg = register(pts, self.features, up_hint_camera, T_washer_camera_init)
            reg.detail = "tracked: " + reg.detail
        if reg is None or not reg.ok:
            reg = register(pts, self.features, up_hint_camera)
        timings = {f"registration.{k}": v for k, v in reg.timings_s.items()}
        res = RecoveryResult(reg.status, reg.detail, registration=reg, timings_s=timings)
        if not reg.ok:
            res.timings_s["total"] = time.perf_counter() - t0
            return res
        T = reg.T_camera_washer
        res.drum_centre = transform_points(T, self.model.drum_centre[None])[0]
        t = time.perf_counter()
        res.door_open_rad, res.door_share = estimate_door_angle(transform_points(reg.T_washer_camera, pts), self.model)
        model_pts = self.model.points
        if res.door_share >= p.min_door_share:
            model_pts = np.concatenate([model_pts, self.model.door_points_at(res.door_open_rad)])
        else:
            res.door_open_rad = None  # door not in view (or no door): a guessed door could hide cloth
        res.timings_s["door"] = time.perf_counter() - t
        t = time.perf_counter()
        diff = difference_map(depth, K, T, model_pts, self.model.plane, p.difference)
        res.timings_s["difference"] = time.perf_counter() - t
        res.difference = diff
        res.status, res.detail = diff.status, f"{reg.detail}; {diff.detail}"
        if diff.found:
            t = time.perf_counter()
            hem = (hem_poses(diff.mask, depth, K, diff.plane, res.drum_centre, p.recovery)
                   if p.recovery.selection == "fold" else None)
            earlier = [d for T_k, d in depth_history if T_k is not None and d is not None
                       and np.shape(d) == depth.shape and _same_view(T_k, T, p.same_view_m, p.same_view_rad)]
            keep = p.recovery.fuse_frames - 1
            earlier = earlier[-keep:] if keep > 0 else []
            seen = depth
            if earlier:
                seen = fuse_depth([*earlier, depth])
            res.poses, res.pose_method = recovery_poses(diff.points, diff.plane, res.drum_centre, p.recovery,
                                                        snap_points=diff.interior_points, hem=hem,
                                                        seen=(seen, K))
            res.frames_used = 1 + len(earlier)
            if p.recovery.selection == "fold" and len(res.poses):
                res.pose_scores = pinch_replay(res.poses, seen, K, p.recovery)
                if res.pose_method.startswith("hem"):
                    res.pose_scores[0] = np.nan      # the free hem is taken on its edge, not on a replayed fold
            res.timings_s["poses"] = time.perf_counter() - t
            if not len(res.poses):
                res.status = "no_grasp"
            else:
                res.detail += f"; {len(res.poses)} poses ({res.pose_method})"
        res.timings_s["total"] = time.perf_counter() - t0
        return res
