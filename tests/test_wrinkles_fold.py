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
