"""Ridge / valley map sign convention on synthetic depth (sim/groundtruth.py)."""

import numpy as np

from sim.groundtruth import ridge_valley_map


def test_fold_toward_camera_is_ridge_and_trough_is_valley():
    f, z0 = 500.0, 1.0
    H, W = 120, 160
    x = (np.arange(W) - W / 2) * z0 / f                      # lateral metres
    bump = 0.03 * np.exp(-(x / 0.015) ** 2)                   # 3 cm fold, ~1.5 cm wide
    depth = np.tile(z0 - bump, (H, 1)).astype(np.float32)     # closer to the camera: a ridge
    mask = np.ones((H, W), bool)
    r = ridge_valley_map(depth, mask, f)
    assert (r[:, W // 2 - 2: W // 2 + 3] == 1).mean() > 0.9
    assert (r == -1)[:, W // 2 - 5: W // 2 + 6].mean() < 0.05
    r2 = ridge_valley_map((2 * z0 - depth).astype(np.float32), mask, f)   # the mirrored trough
    assert (r2[:, W // 2 - 2: W // 2 + 3] == -1).mean() > 0.9
    flat = ridge_valley_map(np.full((H, W), z0, np.float32), mask, f)
    assert not flat.any()
