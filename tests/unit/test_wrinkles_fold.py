"""fold_heights: the pads read the height map's maximum over pad_height_window_m (the fingers stop on
the highest fabric under a pad, which the smoothed mean map underestimates next to a steep flank)."""

from dataclasses import replace

import numpy as np

from operators.wrinkles.poses import PoseParams, fold_heights


def test_pad_window_sees_a_flank_just_beside_the_pad():
    res, lower = 0.005, np.array([-0.1, -0.1])
    h = np.zeros((40, 40))
    h[:, 19:21] = 0.02          # a ridge along u through v = 0 (cells 19, 20: v in [-5, 5] mm)
    h[:, 26] = 0.03             # a higher flank whose cell centre is 4.5 mm beyond the pad's outer face
    pose = np.eye(4)[None]      # x along u, pads at v = +-(2 .. 2.8) cm
    args = (pose, h, np.zeros(3), np.eye(3), lower, res)
    without = fold_heights(*args, replace(PoseParams(), pad_height_window_m=0.0))[0]
    with_window = fold_heights(*args, PoseParams())[0]
    assert without > 0.015      # the mean map: only the ridge between the pads
    assert with_window < 0.0    # the pad lands on the flank, the fingertips end above the ridge


def _ridge_with_cliff():
    """A 2 cm ridge along u at v = 0 and, under the +v pad, the edge of a plateau as high as the ridge
    ending in a 12 cm cliff; the smoothed map smears the cliff (a lower plateau edge), the raw map
    keeps it."""
    from scipy import ndimage

    res, lower = 0.005, np.array([-0.1, -0.1])
    v = lower[1] + (np.arange(40) + 0.5) * res
    raw = np.tile(np.where(np.abs(v) < 0.006, 0.02, 0.0) + np.where((v > 0.014) & (v < 0.027), 0.02, 0.0)
                  - np.where(v >= 0.027, 0.12, 0.0), (40, 1)) + 0.12
    smooth = ndimage.gaussian_filter(raw, 1.2)
    return res, lower, raw, smooth


def test_pads_read_the_raw_map_at_a_cliff():
    res, lower, raw, smooth = _ridge_with_cliff()
    pose = np.eye(4)[None]
    args = (pose, smooth, np.zeros(3), np.eye(3), lower, res, PoseParams())
    assert fold_heights(*args)[0] >= 0.01                         # smoothed only: a fold that is not there
    assert fold_heights(*args, None, raw)[0] < 0.01                # the pad lands on the plateau's edge
    # a single-cell spike in the raw map (a flying pixel) is ignored by the 3x3 median
    spiky = raw.copy()
    spiky[20, 25] += 0.05
    assert np.isclose(fold_heights(*args, None, spiky)[0], fold_heights(*args, None, raw)[0])


def test_pads_outside_the_image_give_no_fold():
    res, lower = 0.005, np.array([-0.1, -0.1])
    h = np.zeros((40, 40))
    h[:, 19:21] = 0.02
    K = np.array([[200.0, 0, 100], [0, 200.0, 100], [0, 0, 1]])
    # camera 0.5 m above the map's plane (plane frame: axes rows e1, e2, n; n towards the camera)
    origin, axes = np.array([0.0, 0.0, 0.5]), np.diag([1.0, -1.0, -1.0])
    pose = np.eye(4)
    pose[:3, :3] = axes.T
    pose[:3, 3] = origin + 0.02 * axes[2]
    args = (pose[None], h, origin, axes, lower, res, PoseParams())
    inside = fold_heights(*args, (K, (201, 201)))[0]
    assert inside > 0.01 and np.isclose(inside, fold_heights(*args)[0])
    # the image ends 1 cm beside the ridge: one pad (2 .. 2.8 cm off the axis) is out of view
    assert fold_heights(*args, (K, (105, 201)))[0] == -np.inf


def test_pinch_score_prefers_folds_that_all_clear_the_gripper_need():
    """refine_fold's default score caps each variant's fold at the gripper's min_fold_height_m: a pose
    whose 9 variants all clear it ranks above one with a single tall variant and the rest below it
    (the plain mean ranks them the other way)."""
    from operators.wrinkles.poses import rank_by_fold, refine_fold

    need = PoseParams().gripper.min_fold_height_m
    folds = np.array([[need + 0.001] * 9, [need + 0.06] + [need - 0.003] * 8]).T   # (9 variants, 2 poses)
    poses = np.stack([np.eye(4), np.eye(4)])
    poses[1, 0, 3] = 0.1

    def fold_of(V):            # variant v of pose k at row v * 2 + k (pose_variants' order)
        return folds.reshape(-1)

    plane = np.array([0.0, 0.0, 1.0, 0.0])
    _, mean, score = refine_fold(poses, fold_of, PoseParams())
    assert mean[1] > mean[0] and score[0] > score[1]
    assert rank_by_fold(poses, plane, mean, score)[0] == 0
    _, mean, score = refine_fold(poses, fold_of, replace(PoseParams(), fold_score="mean"))
    assert rank_by_fold(poses, plane, mean, score)[0] == 1
