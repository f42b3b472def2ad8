"""The executive's bookkeeping of measured outcomes: tally per cloth, retry exclusion, bin placement."""

import json

import numpy as np

from robot.outcomes import OutcomeTally, RetryExclusion
from robot.placements import SCENES, scene_with_bin


def at(x, y, z):
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def test_tally_per_cloth_with_success_rate():
    t = OutcomeTally()
    for code in ("held", "missed", "held", "low_lift"):
        t.add(code, {"bin_cloth_names": ["hand_towel"]})
    t.add("dropped", {"cloth_names": ["shirt", "bath_towel", "shirt"]})
    t.add("held", {})
    assert t.table["hand_towel"] == {"grasps": 4, "held": 2, "dropped": 0, "missed": 1, "low_lift": 1,
                                     "success_rate": 0.5}
    assert t.table["bath_towel+shirt"]["dropped"] == 1 and t.table["unknown"]["success_rate"] == 1.0
    assert t.line().startswith("hand_towel: 2/4 held (50%); bath_towel+shirt: 0/1 held (0%)")
    assert json.loads(json.dumps(t.table)) == t.table


def test_retry_skips_failed_poses_until_the_cloth_moves():
    r = RetryExclusion(0.03)
    poses = [at(0.5, 0.3, -0.5), at(0.51, 0.3, -0.5), at(0.6, 0.3, -0.5)]
    assert r.choose(poses) is poses[0]
    r.outcome("missed", poses[0][:3, 3].copy())
    assert r.choose(poses) is poses[2]              # 1 cm from the miss: skipped too
    r.outcome("missed", None)                       # no grasp executed: nothing to remember
    r.not_executed(poses[2][:3, 3].copy())
    assert r.choose(poses) is poses[0]              # every pose near a failure: the best one
    r.outcome("dropped", None)                      # the cloth moved: a new scene
    assert r.failed_xyz == [] and r.choose(poses) is poses[0]


def test_scene_with_bin_from_tf():
    s = scene_with_bin(SCENES["baxter_left"], at(0.45, 0.25, -0.62))
    np.testing.assert_allclose(s.bin_center_m, [0.45, 0.25, -0.52])
    assert s.bin_floor_z_m == -0.62 and s.drum_axis == SCENES["baxter_left"].drum_axis
