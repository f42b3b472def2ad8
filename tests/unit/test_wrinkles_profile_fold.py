"""The fold estimate of the ranking (``fold_estimate``): the across-axis profile of the unsmoothed depth
(``poses.profile_folds``), lowered by its noise, beside the smoothed map's (``poses.fold_heights``)."""

from dataclasses import replace

import numpy as np
import pytest

from geometry.camera import back_project
from operators.wrinkles.core import WrinkleParams, fold_estimator, smooth_depth
from operators.wrinkles.entropy import projected_entropy_map
from operators.wrinkles.poses import PoseParams, cell_means, profile_folds, rank_by_fold, refine_fold
from operators.wrinkles.segmentation import depth_noise_m

Z0 = 1.3                     # camera 1.3 m above the plane (a far camera: 6.5 mm pixels)
PLANE = np.array([0.0, 0.0, -1.0, Z0])


def folds_height_m(y):
    """Two folds along camera x: at y = -8 cm a broad mound 3.5 cm high (the highest point; the pads
    land on its flanks: 9.3 mm between the fingers, less than the 1 cm the pinch needs), at y = +8 cm a
    narrow 3 cm fold between two lower ones (25 mm between the fingers: pinchable)."""
    g = lambda c, s: np.exp(-0.5 * ((y - c) / s) ** 2)
    return 0.035 * g(-0.08, 0.035) + 0.03 * g(0.08, 0.005) + 0.018 * (g(0.115, 0.006) + g(0.045, 0.006))


def true_fold_m(yc):
    """The pinch rule on the clean profile: fingertips 4 mm into the highest fabric under a pad
    (2-2.8 cm off the axis), fold = highest fabric between the pads above them."""
    y = np.linspace(-0.028, 0.028, 561)
    h = folds_height_m(yc + y)
    tip = max(h[np.abs(y) >= 0.02].max() - 0.004, 0.0)
    return h[np.abs(y) <= 0.02].max() - tip


def far_view(seed, noise_fraction=0.0045):
    """224 x 171 depth image (f = 200 px) looking straight down, 0.45 % range noise (8 fused ToF
    frames), and what the core makes of it: the smoothed points' projected map, the raw points."""
    W, H, f = 224, 171, 200.0
    K = np.array([[f, 0, 111.5], [0, f, 85.0], [0, 0, 1.0]])
    ry = (np.arange(H)[:, None] - K[1, 2]) / f * np.ones((1, W))
    z = np.full((H, W), Z0)
    for _ in range(30):                      # the ray through pixel v meets the surface at depth z
        z = Z0 - folds_height_m(ry * z)
    depth = (z * (1.0 + noise_fraction * np.random.default_rng(seed).normal(size=z.shape))).astype(np.float32)
    p = WrinkleParams()
    noise = depth_noise_m(depth)
    smoothed = smooth_depth(depth, min(p.max_depth_smoothing_px, noise / (2 * np.sqrt(np.pi) * p.noise_target_m)))
    pm = projected_entropy_map(back_project(smoothed, K), PLANE, p)
    return pm, back_project(depth, K), noise, (K, depth.shape)


def along_x(yc):
    T = np.eye(4)
    T[:3, 2] = -PLANE[:3]                        # approach: into the plane
    T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])
    T[:3, 3] = [0.0, yc, Z0 - folds_height_m(np.array(yc))]
    return T


def test_truth_of_the_two_folds():
    need = PoseParams().gripper.min_fold_height_m
    assert true_fold_m(-0.08) < need < true_fold_m(0.08)
    assert folds_height_m(np.array(-0.08)) > folds_height_m(np.array(0.08))   # the broad one is the highest


@pytest.mark.parametrize("seed", range(6))
def test_pinchable_fold_ranks_first_from_a_far_noisy_view(seed):
    """The smoothed map flattens the narrow fold's crest (25 mm -> 5-9 mm estimated); the profile of the
    unsmoothed points keeps it: the default estimate ranks the pinchable fold first with a wider
    margin over the broad one than the map alone gives."""
    pm, raw, noise, view = far_view(seed)
    poses = np.stack([along_x(-0.08), along_x(0.08)])
    margin = {}
    for est in ("map", "both"):
        p = replace(WrinkleParams(), fold_estimate=est)
        P, folds, score = refine_fold(poses, fold_estimator(pm, p, view, raw, noise), p)
        margin[est] = score[1] - score[0]
        if est == "both":
            assert rank_by_fold(P, PLANE, folds, score)[0] == 1
    assert margin["both"] > margin["map"] > -0.002


def test_profile_lowers_a_fold_seen_by_fewer_points():
    """The same fold seen through fewer points is lowered more (the maximum of noisy profile bins is
    biased up the more, the fewer points behind them): by noise_factor x noise / sqrt(points) for the
    gap's and the pad's bin."""
    res, lower = 0.005, np.array([-0.1, -0.1])
    shape = (40, 40)
    y = lower[1] + (np.arange(shape[1]) + 0.5) * res
    h = np.tile(0.02 * np.exp(-0.5 * (y / 0.005) ** 2), (shape[0], 1))
    args = (np.eye(4)[None], h, None, np.zeros(3), np.eye(3), lower, res)

    def fold(points_per_cell, noise_m, k):
        p = replace(PoseParams(), profile_noise_factor=k)
        count = np.full(shape, points_per_cell)
        return profile_folds(args[0], h, count, *args[3:], p, noise_m)[0]

    clean = fold(1, 0.0, 2.0)
    assert clean == pytest.approx(0.02, abs=0.003)                 # 2 cm fold, pads on the bottom
    assert fold(1, 0.005, 0.0) == pytest.approx(clean)             # no lowering without the factor
    dense, sparse = fold(16, 0.005, 2.0), fold(1, 0.005, 2.0)
    assert clean > dense > sparse
    assert clean - sparse == pytest.approx(4 * (clean - dense), rel=0.05)   # 1 / sqrt(points)


def test_cell_means_and_counts():
    pts = np.array([[0.001, 0.001, 0.01], [0.002, 0.003, 0.03], [0.012, 0.001, 0.05], [1.0, 1.0, 0.0]])
    mean, count = cell_means(pts, np.zeros(2), 0.005, (3, 3))
    assert count[0, 0] == 2 and count[2, 0] == 1 and count.sum() == 3      # the last point is off the grid
    assert mean[0, 0] == pytest.approx(0.02) and mean[2, 0] == pytest.approx(0.05)
    assert np.isnan(mean[1, 1])
