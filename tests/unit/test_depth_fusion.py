"""Fusion of a static view's depth frames (operators.depth_fusion) and what the ToF model keeps fixed per
view (sim.noise.tof's fixed_rng): the fused noise falls, a moved scene starts anew, the fixed parts stay."""

import numpy as np

from operators.depth_fusion import StaticViewFusion, fuse_depth, scene_changed
from sim.noise import ToFParams, tof


def _slope(shape=(120, 160)):
    v, u = np.mgrid[0:shape[0], 0:shape[1]]
    return (1.0 + 0.001 * u + 0.0005 * v).astype(np.float32)


def _frames(clean, n, sigma, seed=0):
    rng = np.random.default_rng(seed)
    return [(clean + rng.normal(0.0, sigma, clean.shape)).astype(np.float32) for _ in range(n)]


def test_median_of_static_frames_lowers_the_noise():
    clean = _slope()
    frames = _frames(clean, 8, 0.01)
    err1 = np.std(frames[0] - clean)
    err8 = np.std(fuse_depth(frames) - clean)
    assert err8 < 0.5 * err1            # median of 8: ~ 1.25 / sqrt(8) = 0.44 of one frame


def test_far_camera_noise_alone_is_no_change_but_a_moved_cloth_is():
    clean = _slope()
    a, b = _frames(clean, 2, 0.018)     # 18 mm: a camera 1.2 m above a bin
    assert scene_changed(a, b, 0.05, 0.04)                       # without the noise: "changed"
    assert not scene_changed(a, b, 0.05, 0.04, noise_m=0.018)    # with it: the same view
    moved = b.copy()
    moved[20:80, 30:110] -= 0.15                                  # the cloth lifted 15 cm over a quarter
    assert scene_changed(a, moved, 0.05, 0.04, noise_m=0.018)
    assert scene_changed(a, b[:, :-1], 0.05, 0.04)               # another shape


def test_static_view_fusion_caps_and_restarts():
    clean = _slope()
    fusion = StaticViewFusion(4)
    used = [fusion.add(f, 0.01)[1] for f in _frames(clean, 6, 0.01)]
    assert used == [1, 2, 3, 4, 4, 4]
    moved = clean.copy()
    moved[:60] -= 0.2
    fused, n = fusion.add(moved, 0.01)
    assert n == 1 and np.array_equal(fused, moved)
    single = StaticViewFusion(1)
    assert single.add(clean)[1] == 1 and single.add(clean)[1] == 1


def test_tof_fixed_stream_keeps_flying_pixels_and_dropouts_with_the_view():
    clean = _slope()
    clean[:, 80:] += 0.3                                          # a depth jump: edge pixels fly
    ray = np.ones_like(clean)
    inc = np.full(clean.shape, np.deg2rad(78.0))                  # half the pixels drop out
    p = ToFParams()
    f1 = tof(clean, ray, inc, np.random.default_rng(1), p, fixed_rng=np.random.default_rng(7))
    f2 = tof(clean, ray, inc, np.random.default_rng(2), p, fixed_rng=np.random.default_rng(7))
    assert np.array_equal(np.isnan(f1), np.isnan(f2))             # the same dropouts
    assert not np.allclose(np.nan_to_num(f1), np.nan_to_num(f2))  # new range noise
    g1 = tof(clean, ray, inc, np.random.default_rng(1), p)
    g2 = tof(clean, ray, inc, np.random.default_rng(2), p)
    assert not np.array_equal(np.isnan(g1), np.isnan(g2))         # one stream: everything new
    # one generator for everything is the same draw as passing none
    assert np.array_equal(np.nan_to_num(g1), np.nan_to_num(tof(clean, ray, inc, np.random.default_rng(1), p)))
    fixed_all = ToFParams(fixed_noise_fraction=1.0)
    h1 = tof(clean, ray, inc, np.random.default_rng(1), fixed_all, fixed_rng=np.random.default_rng(7))
    h2 = tof(clean, ray, inc, np.random.default_rng(2), fixed_all, fixed_rng=np.random.default_rng(7))
    assert np.allclose(np.nan_to_num(h1), np.nan_to_num(h2))      # all noise fixed: fusion gains nothing
