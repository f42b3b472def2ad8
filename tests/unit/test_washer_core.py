"""Washer recovery core: model, registration, difference map, recovery poses (synthetic scenes, seeded)."""

import numpy as np
import pytest

from operators.washer.core import WasherRecovery
from operators.washer.difference import DifferenceParams, difference_map
from geometry.camera import back_project, transform_points
from operators.washer.geometry import PICOFLEXX_K, WasherGeometry, random_offset, static_mesh, synthetic_scene
from operators.washer.model import MODEL_PATH, WasherModel, build_model, default_model, estimate_door_angle
from operators.washer.recovery import recovery_poses
from operators.washer.registration import rotation_angle_rad


@pytest.fixture(scope="module")
def core():
    return WasherRecovery(default_model())


def pose_errors(T_est, T_true, point):
    D = np.linalg.inv(T_true) @ T_est
    e = np.linalg.norm(transform_points(T_est, point[None]) - transform_points(T_true, point[None]))
    return np.rad2deg(rotation_angle_rad(D[:3, :3])), e


def iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


def test_stored_model_is_small_and_matches_its_generator(tmp_path):
    assert MODEL_PATH.stat().st_size < 400_000
    stored = default_model()
    fresh = WasherModel.load(build_model().save(tmp_path / "m.npz"))
    assert abs(len(fresh.points) - len(stored.points)) <= 0.01 * len(stored.points)
    assert np.allclose(stored.plane, [1, 0, 0, 0], atol=1e-3)   # the front face x = 0, toward the camera
    assert np.allclose(fresh.plane, stored.plane, atol=1e-6)


def test_mesh_front_has_the_door_opening():
    v, f = static_mesh(WasherGeometry())
    assert len(f) > 100 and f.max() < len(v)
    front = v[np.abs(v[:, 0]) < 1e-9]
    r = np.linalg.norm(front[:, 1:] - [0, 0.5], axis=1)
    assert r.min() == pytest.approx(0.16, abs=1e-6)   # nothing of the front face inside the opening


@pytest.mark.parametrize("seed", [3, 4])
def test_registration_within_2deg_5mm_from_30deg_10cm_offsets(core, seed):
    s = synthetic_scene(seed, with_cloth=True, max_view_angle_rad=np.deg2rad(30), max_view_shift_m=0.10)
    r = core.process(s.depth_m, s.K, up_hint_camera=s.T_camera_washer[:3, :3] @ [0, 0, 1.0])  # the arm knows up
    assert r.registration.ok, r.detail
    ang, e = pose_errors(r.registration.T_camera_washer, s.T_camera_washer, core.model.door_center)
    assert ang < 2.0 and e < 0.005, (ang, e)
    assert r.status == "ok"
    assert iou(r.difference.mask, s.cloth_mask) > 0.85
    P = r.poses
    assert len(P) > 0
    assert np.allclose(P[:, :3, :3] @ P[:, :3, :3].transpose(0, 2, 1), np.eye(3), atol=1e-6)
    assert np.all(P[:, :3, 2] @ r.difference.plane[:3] < -0.99)   # approach into the machine front
    from operators.washer.recovery import RecoveryParams

    P_paper, _ = recovery_poses(r.difference.points, r.difference.plane, r.drum_centre,
                                RecoveryParams(selection="distance"), snap_points=r.difference.interior_points)
    d = np.linalg.norm(P_paper[:, :3, 3] - r.drum_centre, axis=1)
    assert len(P_paper) > 0 and np.all(np.diff(d) <= 1e-9)   # the paper's rule: farthest first
    assert len(P_paper) <= len(P) <= RecoveryParams().max_poses   # "fold" scores the wrinkle frames and every cell


def test_no_cloth_is_recognised(core):
    s = synthetic_scene(11, with_cloth=False)
    r = core.process(s.depth_m, s.K)
    assert r.registration.ok, r.detail
    assert r.status == "no_misplaced_cloth"
    assert len(r.poses) == 0


def test_bad_input_gives_a_status_not_an_exception(core):
    assert core.process(np.full((171, 224), np.nan, np.float32), PICOFLEXX_K).status == "no_valid_depth"
    wall = np.full((171, 224), 0.9, np.float32)           # no washer in view: a flat wall
    r = core.process(wall, PICOFLEXX_K)
    assert r.status in ("poor_fit", "implausible_pose") and r.T_camera_washer is None
    assert core.process(np.zeros((0, 0), np.float32), PICOFLEXX_K).status == "no_valid_depth"


def test_difference_map_with_true_pose_separates_cloth_from_noise():
    m = default_model()
    s = synthetic_scene(5, with_cloth=True)
    pts = np.concatenate([m.points, m.door_points_at(s.geometry.door_open_rad)])
    r = difference_map(s.depth_m, s.K, s.T_camera_washer, pts, m.plane)
    assert r.found and iou(r.mask, s.cloth_mask) > 0.9
    assert np.all(r.point_difference_m > DifferenceParams().grow_difference_m)
    s0 = synthetic_scene(5, with_cloth=False)
    r0 = difference_map(s0.depth_m, s0.K, s0.T_camera_washer, pts, m.plane)
    assert r0.status == "no_misplaced_cloth" and not r0.mask.any()
    # without the door in the model, the open door is "something in front of the machine"
    r1 = difference_map(s0.depth_m, s0.K, s0.T_camera_washer, m.points, m.plane)
    assert r1.status == "ok"


def test_door_angle_is_estimated_from_the_registered_scene():
    m = default_model()
    for seed in (6, 7):
        s = synthetic_scene(seed, with_cloth=True)
        pts = transform_points(np.linalg.inv(s.T_camera_washer), back_project(s.depth_m, s.K, stride=2))
        a, share = estimate_door_angle(pts, m)
        assert abs(np.rad2deg(a - s.geometry.door_open_rad)) < 3.0 and share > 0.1


def test_recovery_poses_stand_in_ranks_by_distance_from_drum_centre():
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.1, 0.1, 2000), rng.uniform(0, 0.3, 2000), np.full(2000, 0.6)])
    plane = np.array([0, 0, -1.0, 0.62])     # n toward the camera (at the origin)
    from operators.washer.recovery import RecoveryParams

    P, how = recovery_poses(pts, plane, np.array([0, -0.2, 1.0]), RecoveryParams(selection="distance"))
    assert len(P) > 3 and how in ("stand_in", "wrinkles")
    assert len(recovery_poses(pts, plane, np.array([0, -0.2, 1.0]))[0]) == len(P)   # "fold" keeps every pose
    d = np.linalg.norm(P[:, :3, 3] - [0, -0.2, 1.0], axis=1)
    assert np.all(np.diff(d) <= 1e-9)
    assert recovery_poses(np.zeros((0, 3)), plane, np.zeros(3))[0].shape == (0, 4, 4)


def test_tracking_from_previous_pose_skips_the_global_search(core):
    s = synthetic_scene(21, with_cloth=True)
    first = core.process(s.depth_m, s.K)
    assert first.registration.ok
    s2 = synthetic_scene(22, with_cloth=True, max_view_angle_rad=0.0, max_view_shift_m=0.0)
    near = np.linalg.inv(s2.T_camera_washer) @ np.linalg.inv(random_offset(np.random.default_rng(1), np.deg2rad(3), 0.02))
    r = core.process(s2.depth_m, s2.K, T_washer_camera_init=near)
    assert r.registration.detail.startswith("tracked") and "ransac" not in r.registration.timings_s
    ang, e = pose_errors(r.registration.T_camera_washer, s2.T_camera_washer, core.model.door_center)
    assert ang < 2.0 and e < 0.005
    # a wrong initial pose: tracking fails, the global search recovers
    far = np.linalg.inv(s2.T_camera_washer) @ np.linalg.inv(random_offset(np.random.default_rng(2), np.deg2rad(40), 0.3))
    r2 = core.process(s2.depth_m, s2.K, T_washer_camera_init=far)
    ang, e = pose_errors(r2.registration.T_camera_washer, s2.T_camera_washer, core.model.door_center)
    assert r2.registration.ok and ang < 2.0 and e < 0.005


def test_plane_start_registers_when_ransac_finds_nothing():
    """RANSAC starved (one iteration, one attempt): the plane start (front face + up hint) still finds the pose."""
    from operators.washer.registration import ModelFeatures, RegistrationParams, register

    p = RegistrationParams(ransac_max_iterations=1, ransac_attempts=1)
    feats = ModelFeatures.of(default_model(), p)
    s = synthetic_scene(3, with_cloth=True)
    up = s.T_camera_washer[:3, :3] @ np.array([0.0, 0.0, 1.0])
    r = register(back_project(s.depth_m, s.K, stride=2), feats, up)
    assert r.ok and "plane start" in r.detail, r.detail
    rot, e = pose_errors(r.T_camera_washer, s.T_camera_washer, default_model().door_center)
    assert rot < 2.0 and e < 0.005
    off = register(back_project(s.depth_m, s.K, stride=2), ModelFeatures.of(default_model(),
                   RegistrationParams(ransac_max_iterations=1, ransac_attempts=1, plane_start=False)), up)
    assert not off.ok                                       # without it this frame fails


def _sheet_with_a_fold(seed=0):
    """A flat sheet 2 cm in front of the plane z = 0.62 (v = y in 0..0.3 m), hanging away from the drum
    centre (y = -0.2), with one fold (a 6 cm high ridge along x, 4 cm wide) at y = 0.08 m."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-0.1, 0.1, 12000), rng.uniform(0.0, 0.3, 12000)
    ridge = 0.06 * np.clip(1 - np.abs(y - 0.08) / 0.02, 0, None)
    z = 0.60 - ridge + rng.normal(0, 0.001, x.size)
    return np.column_stack([x, y, z]), np.array([0, 0, -1.0, 0.62]), np.array([0, -0.2, 1.0])


def _pose(y, z):
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])   # x along the ridge, z into the front
    T[:3, 3] = [0.0, y, z]
    return T


def test_recovery_fold_selection_prefers_a_fold_over_the_farthest_flat_sheet():
    from operators.washer.recovery import RecoveryParams, _fold_ranked

    pts, plane, centre = _sheet_with_a_fold()
    P = np.array([_pose(0.28, 0.60), _pose(0.20, 0.60), _pose(0.08, 0.54)])   # farthest (flat) first
    ranked, folds = _fold_ranked(P, pts, plane, centre, None, RecoveryParams())
    assert abs(ranked[0, 1, 3] - 0.08) < 0.01 and folds[0] >= RecoveryParams().min_fold_m   # the fold, although nearer the drum
    assert np.all(folds[1:] < RecoveryParams().min_fold_m)   # then the flat ones
    P_fold, _ = recovery_poses(pts, plane, centre)
    assert len(P_fold) and abs(P_fold[0, 1, 3] - 0.08) < 0.03


def test_recovery_fold_selection_takes_the_farthest_of_the_folded_poses():
    from operators.washer.recovery import RecoveryParams, _fold_ranked

    pts, plane, centre = _sheet_with_a_fold()
    P, _ = recovery_poses(pts, plane, centre, RecoveryParams(selection="distance", max_poses=100))
    ranked, folds = _fold_ranked(P, pts, plane, centre, None, RecoveryParams())
    k = int((folds >= RecoveryParams().min_fold_m).sum())
    assert k >= 1 and np.all(folds[:k] >= RecoveryParams().min_fold_m)      # folded poses first
    d = np.linalg.norm(ranked[:k, :3, 3] - centre, axis=1)
    assert np.all(np.diff(d) <= 1e-9)                # farthest first among them
    with pytest.raises(ValueError):
        recovery_poses(pts, plane, centre, RecoveryParams(selection="height"))


def _hanging_sheet_image(bottom_in_view=True):
    """Depth image (60 x 80 px, fx = fy = 100) of a machine front at 0.8 m with a sheet 5 cm in front of it,
    hanging down from the top of the image (the drum centre above it); its lower hem at row 45, or cut by
    the image's bottom border."""
    H, W = 60, 80
    K = np.array([[100.0, 0, W / 2], [0, 100.0, H / 2], [0, 0, 1]])
    depth = np.full((H, W), 0.80, np.float32)
    mask = np.zeros((H, W), bool)
    mask[:45 if bottom_in_view else H, 25:55] = True
    depth[mask] = 0.75
    plane = np.array([0, 0, -1.0, 0.80])                  # the front, n toward the camera
    centre = np.array([0.0, -0.40, 1.00])                 # behind the front, above the image
    return mask, depth, K, plane, centre


def test_hem_poses_lie_across_the_free_edges_and_the_tip_hem_comes_first():
    from operators.washer.recovery import RecoveryParams, hem_poses

    mask, depth, K, plane, centre = _hanging_sheet_image()
    H = hem_poses(mask, depth, K, plane, centre)
    assert len(H)
    assert np.allclose(H[:, :3, :3] @ H[:, :3, :3].transpose(0, 2, 1), np.eye(3), atol=1e-9)
    assert np.all(np.abs(H[:, 2, 3] - 0.75) < 1e-9)       # on the sheet, not on the machine behind it
    assert np.allclose(H[:, :3, 2], [0, 0, 1.0])          # approach into the front
    v = K[1, 1] * H[:, 1, 3] / H[:, 2, 3] + K[1, 2]
    assert abs(v[0] - 44) <= 1 and H[0, 1, 1] > 0.6         # farthest: on the lower hem (a corner), y outward
    u = K[0, 0] * H[:, 0, 3] / H[:, 2, 3] + K[0, 2]
    mid = (np.abs(v - 44) <= 1) & (np.abs(u - 40) < 8)
    assert mid.any() and np.all(H[mid, 1, 1] > 0.99) and np.all(np.abs(H[mid, 0, 0]) > 0.99)  # across / along the hem
    rows, cols = np.nonzero(mask)
    pts = np.column_stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], np.ones(len(rows))]) * 0.75
    P, how = recovery_poses(pts, plane, centre, RecoveryParams(), hem=H)
    assert how.startswith("hem+") and np.allclose(P[0], H[0])
    assert not recovery_poses(pts, plane, centre, RecoveryParams(selection="distance"), hem=H)[1].startswith("hem")
    # cut by the image border: no free edge at the far end, the border is not a hem
    mask, depth, K, plane, centre = _hanging_sheet_image(bottom_in_view=False)
    H = hem_poses(mask, depth, K, plane, centre)
    v = K[1, 1] * H[:, 1, 3] / H[:, 2, 3] + K[1, 2]
    assert len(H) and v.max() < 60 - RecoveryParams().hem_border_px   # only the side edges
    rows, cols = np.nonzero(mask)
    pts = np.column_stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], np.ones(len(rows))]) * 0.75
    assert not recovery_poses(pts, plane, centre, RecoveryParams(), hem=H)[1].startswith("hem")


def test_a_replayed_fold_comes_before_the_free_hem():
    from operators.washer.recovery import RecoveryParams, hem_poses, pinch_replay

    mask, depth, K, plane, centre = _hanging_sheet_image()
    H = hem_poses(mask, depth, K, plane, centre)
    rows, cols = np.nonzero(mask)
    pts = np.column_stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], np.ones(len(rows))]) * 0.75
    P, how = recovery_poses(pts, plane, centre, RecoveryParams(), hem=H, seen=(depth, K))
    flat = pinch_replay(P[1:], depth, K).max()              # a flat sheet: only the pads' few mm into it
    assert how.startswith("hem+") and flat < RecoveryParams().fold_over_hem_m
    # a fold scoring at least fold_over_hem_m comes first (here: the flat sheet's best, with the bar lowered)
    P, how = recovery_poses(pts, plane, centre, RecoveryParams(fold_over_hem_m=flat), hem=H, seen=(depth, K))
    assert not how.startswith("hem") and not np.allclose(P[0], H[0])


def _ridge_image():
    """Depth image (120 x 160 px, fx = fy = 200) of a front at 0.8 m seen head on, with a ridge along the
    image's x: 2.5 cm proud, 1.6 cm wide (a fold), centred 5 cm below the image centre, and a 3 x 3 cm box
    0.1 m in front of the front on the ridge, 10 cm right of the centre."""
    H, W = 120, 160
    K = np.array([[200.0, 0, W / 2], [0, 200.0, H / 2], [0, 0, 1]])
    v, u = np.mgrid[:H, :W]
    ray_y, ray_x = (v - K[1, 2]) / K[1, 1], (u - K[0, 2]) / K[0, 0]
    depth = np.full((H, W), 0.80)
    for _ in range(3):          # z on the ridge depends on y = ray_y z: a few fixed-point steps
        depth = 0.80 - 0.025 * np.clip(1 - np.abs(ray_y * depth - 0.05) / 0.008, 0, None)
    box = (np.abs(ray_x * 0.7 - 0.10) <= 0.015) & (np.abs(ray_y * 0.7 - 0.05) <= 0.015)
    depth[box] = 0.70
    return depth.astype(np.float32), K


def _pose_at(x, y, z, tilt_rad=0.0):
    """x along the image's x (the ridge), y across it, z into the front, tilted about y by ``tilt_rad``."""
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    T[:3, 3] = [x, y, z]
    return T


def test_pinch_replay_finds_the_fold_between_the_pads_and_not_on_flat_unseen_or_hidden_surface():
    from operators.washer.recovery import RecoveryParams, pinch_replay

    depth, K = _ridge_image()
    P = np.array([_pose_at(-0.05, 0.05, 0.78), _pose_at(-0.05, -0.08, 0.80), _pose_at(-0.05, 0.03, 0.80)])
    ridge, flat, pad_on_ridge = pinch_replay(P, depth, K)
    assert ridge >= 0.015                        # the ridge rises between the pads, far above the tips
    assert 0.0 < flat < 0.01                     # flat: only the pads' 4 mm into the surface
    assert pad_on_ridge < 0.01                   # a pad lands on the ridge: the tips stop on its crest
    holed = depth.copy()
    holed[:, :] = np.where(np.abs((np.mgrid[:120, :160][1] - K[0, 2]) / K[0, 0] * 0.8 + 0.05) < 0.006, np.nan, depth)
    assert pinch_replay(P[:1], holed, K)[0] == -2.0          # a strip of the pads unseen
    # the pads' sweep passes behind the box (approach from the right, 40 deg): hidden, whatever lies between
    behind = _pose_at(0.07, 0.05, 0.78, np.deg2rad(-40))
    assert -2.0 < pinch_replay(behind[None], depth, K)[0] <= -1.0
    assert pinch_replay(_pose_at(-0.07, 0.05, 0.78, np.deg2rad(-40))[None], depth, K)[0] >= 0.015  # nothing in the way
    assert len(pinch_replay(np.zeros((0, 4, 4)), depth, K)) == 0
    # aimed 5 cm behind the surface: the tips stop more than a pad length before the origin, the fold
    # between the pads is not at the point aimed at: the score drops below every pose that reaches its target
    short = pinch_replay(_pose_at(-0.05, 0.05, 0.83)[None], depth, K)[0]        # 2.6 cm before: kept
    deep = pinch_replay(_pose_at(-0.05, 0.05, 0.85)[None], depth, K)[0]
    assert short >= 0.015 and deep == pytest.approx(short - 0.5, abs=1e-6)        # the same tips, the same fold
    # in the selection (step 3): the pose the replay finds a fold at comes first
    pts, plane, centre = _sheet_with_a_fold()
    Q, _ = recovery_poses(pts, plane, centre, RecoveryParams(), seen=(depth, K))
    assert len(Q)


def test_the_pinch_replay_fuses_the_frames_of_the_same_view_only(core):
    s = synthetic_scene(3, with_cloth=True)
    up = s.T_camera_washer[:3, :3] @ [0, 0, 1.0]
    first = core.process(s.depth_m, s.K, up)
    assert first.status == "ok" and first.frames_used == 1
    T = first.T_camera_washer
    moved = T.copy()
    moved[:3, 3] += [0.02, 0, 0]
    same = core.process(s.depth_m, s.K, up, depth_history=[(T, s.depth_m)] * 10)
    assert same.frames_used == core.params.recovery.fuse_frames         # the newest 7 earlier frames + this one
    assert core.process(s.depth_m, s.K, up, depth_history=[(moved, s.depth_m)] * 3).frames_used == 1
    assert core.process(s.depth_m, s.K, up, depth_history=[(T, s.depth_m[:10])]).frames_used == 1   # other size
    assert same.status == "ok" and len(same.poses)
