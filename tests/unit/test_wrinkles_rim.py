"""Bin walls from the rim's top faces when the camera looks straight down (inner faces edge-on), and
what must stay ``no_bin``: a bare floor, a floor with one wall, a filled box top."""

import numpy as np

from operators.wrinkles.core import WrinkleParams, detect_grasps
from operators.wrinkles.segmentation import SegmentationParams, segment_bin

H_CAM_M = 0.85
W_PX, H_PX = 224, 171
K = np.array([[210.0, 0.0, 111.5], [0.0, 210.0, 85.0], [0.0, 0.0, 1.0]])


def _top_down(height_fn, noise_m=0.001, seed=0):
    """Depth of a height field seen straight down from H_CAM_M; vertical faces are edge-on (unseen)."""
    u, v = np.meshgrid(np.arange(W_PX), np.arange(H_PX))
    x = (u - K[0, 2]) * H_CAM_M / K[0, 0]
    y = (v - K[1, 2]) * H_CAM_M / K[1, 1]
    for _ in range(2):      # fixed point: the ray hits the height field at depth z
        z = H_CAM_M - height_fn(x, y)
        x = (u - K[0, 2]) * z / K[0, 0]
        y = (v - K[1, 2]) * z / K[1, 1]
    z = H_CAM_M - height_fn(x, y)
    return (z + np.random.default_rng(seed).normal(0.0, noise_m, z.shape)).astype(np.float32)


def _bin(x, y, inner=(0.46, 0.30), wall_m=0.012, rim_m=0.22, cloth=True):
    ax, ay = np.abs(x), np.abs(y)
    h = np.zeros_like(x)
    outer = (ax < inner[0] / 2 + wall_m) & (ay < inner[1] / 2 + wall_m)
    inside = (ax < inner[0] / 2) & (ay < inner[1] / 2)
    h[outer] = rim_m
    h[inside] = 0.012
    if cloth:       # a cloth patch with a ridge on part of the bottom
        patch = inside & (np.abs(x + 0.03) < 0.13) & (np.abs(y) < 0.09)
        h[patch] += 0.008 + 0.05 * np.exp(-((x[patch] + 0.03) ** 2 / 0.004 + (y[patch] - 0.02) ** 2 / 0.0004))
    return h


def test_walls_from_the_rim_when_faces_are_edge_on():
    depth = _top_down(_bin)
    seg = segment_bin(depth, K, SegmentationParams())
    assert seg.status == "ok", seg.detail
    assert "from the rim" in seg.detail and len(seg.wall_planes) == 4
    assert abs(seg.rim_height_m - 0.21) < 0.01
    # interior: inside the walls (nothing of the floor around the bin), the bottom 0.85 - 0.012 m away
    assert np.all(np.abs(seg.points[:, 0]) < 0.23 + 0.01)
    assert np.all(np.abs(seg.points[:, 1]) < 0.15 + 0.01)
    assert abs(-seg.bottom_plane[3] / seg.bottom_plane[2] - (H_CAM_M - 0.012)) < 0.005
    r = detect_grasps(depth, K, WrinkleParams())
    assert r.status == "ok" and r.best is not None, r.detail


def test_empty_bin_from_the_rim():
    seg = segment_bin(_top_down(lambda x, y: _bin(x, y, cloth=False)), K, SegmentationParams())
    assert seg.status == "empty_bin", seg.detail


def test_bare_floor_one_wall_and_box_top_are_not_a_bin():
    floor = _top_down(lambda x, y: np.zeros_like(x))
    one_wall = _top_down(lambda x, y: np.where(np.abs(x - 0.1) < 0.006, 0.22, 0.0) * (np.abs(y) < 0.2))
    box_top = _top_down(lambda x, y: np.where((np.abs(x) < 0.2) & (np.abs(y) < 0.12), 0.22, 0.0))
    for depth in (floor, one_wall, box_top):
        seg = segment_bin(depth, K, SegmentationParams())
        assert seg.status == "no_bin", seg.detail


def test_two_opposite_rim_bands_make_a_bin():
    """Straight down over a long bin whose ends are out of view: only the two long rims are seen."""
    long_bin = lambda x, y: _bin(x, y, inner=(1.4, 0.30))
    seg = segment_bin(_top_down(long_bin), K, SegmentationParams())
    assert seg.status == "ok", seg.detail
    assert "from the rim" in seg.detail
    assert np.all(np.abs(seg.points[:, 1]) < 0.15 + 0.01)
    r = detect_grasps(_top_down(long_bin), K, WrinkleParams())
    assert r.status == "ok" and r.best is not None, r.detail
    # two parallel walls standing on a bare floor, nothing between them but floor: an empty channel,
    # still not a bin with cloth; a single long wall stays no_bin
    empty = _top_down(lambda x, y: _bin(x, y, inner=(1.4, 0.30), cloth=False))
    assert segment_bin(empty, K, SegmentationParams()).status == "empty_bin"
    one_long_wall = _top_down(lambda x, y: np.where(np.abs(y - 0.05) < 0.006, 0.22, 0.0))
    assert segment_bin(one_long_wall, K, SegmentationParams()).status == "no_bin"


def _bin_with_missing_wall(top_band=True, heap=False):
    """Points of a bin in a frame with up = +z and the bottom at z = 0: the walls found are x = 0
    (interior x > 0) and y = +-0.2; the wall whose inner face is x = 0.44 is missing, its top (rim
    0.2 m, 12 mm thick) seen when ``top_band``; optionally a cloth heap at rim height beside it."""
    rng = np.random.default_rng(0)
    bottom = np.array([0.0, 0.0, 1.0, 0.0])
    W = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.2], [0.0, -1.0, 0.0, 0.2]])
    floor = np.c_[rng.uniform(0.0, 0.44, (3000, 1)), rng.uniform(-0.2, 0.2, (3000, 1)), np.zeros((3000, 1))]
    parts = [floor]
    if top_band:
        parts.append(np.c_[rng.uniform(0.44, 0.452, (400, 1)), rng.uniform(-0.2, 0.2, (400, 1)), np.full((400, 1), 0.2)])
    if heap:
        parts.append(np.c_[rng.uniform(0.36, 0.44, (800, 1)), rng.uniform(-0.1, 0.1, (800, 1)), np.full((800, 1), 0.195)])
    return np.vstack(parts), W, bottom


def test_missing_wall_bound_pulled_in_to_its_top():
    from operators.wrinkles.segmentation import SegmentationParams, pull_in_bound

    pts, W, bottom = _bin_with_missing_wall()
    stand_in = np.array([-1.0, 0.0, 0.0, 0.5])             # x < 0.5: 6 cm beyond the real wall
    b, rim = pull_in_bound(stand_in, W, bottom, pts, 0.2, SegmentationParams())
    assert abs(b[3] - 0.44) < 0.003 and abs(rim - 0.2) < 1e-6     # x < 0.44: the top's inner edge
    # no top seen, or cloth heaped to the rim beside it (a broad band): the stand-in stays
    for kw in ({"top_band": False}, {"heap": True}):
        pts, W, bottom = _bin_with_missing_wall(**kw)
        b, rim = pull_in_bound(stand_in, W, bottom, pts, 0.2, SegmentationParams())
        assert np.allclose(b, stand_in) and rim is None
