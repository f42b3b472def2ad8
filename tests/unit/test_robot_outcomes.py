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
    assert r.choose(poses) is None                  # every pose near a failure: none of them again
    assert r.order(poses) == []
    r.outcome("dropped", None)                      # the cloth moved: a new scene
    assert r.failed_xyz == [] and r.choose(poses) is poses[0]


def test_a_miss_is_never_repeated_on_the_unchanged_scene():
    """Every offered pose near a miss: wait ``patience_frames`` frames, then nudges (each a pose not tried
    before: turned, then moved beyond the exclusion), at most ``max_nudges``, then nothing."""
    r = RetryExclusion(0.03, patience_frames=2, max_nudges=3)
    best = at(0.5, 0.3, -0.5)
    best[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])   # sliding along world y
    frame = [best, at(0.505, 0.31, -0.5)]
    tried = [best.copy()]
    r.outcome("missed", best[:3, 3].copy())
    for _ in range(20):                                # frames of the unchanged scene
        T = r.choose(frame)
        if T is None:
            n = r.nudge(frame)
            if n is None:
                continue
            T, what = n
            assert what.startswith("nudge")
        assert not any(np.allclose(T, U) for U in tried)      # never a grasp made before
        tried.append(T.copy())
        r.outcome("missed", T[:3, 3].copy())
    assert len(tried) == 1 + 3                         # the miss, then max_nudges nudges, then waiting
    turned = tried[1]
    np.testing.assert_allclose(turned[:3, 3], best[:3, 3])
    assert abs(turned[:3, 0] @ best[:3, 0]) < 1e-9 and np.allclose(turned[:3, 2], best[:3, 2])
    assert np.isclose(np.linalg.det(turned[:3, :3]), 1.0)
    for T in tried[2:]:                                # moved beyond the exclusion of the first miss
        assert np.linalg.norm(T[:3, 3] - best[:3, 3]) > 0.03
    r.outcome("held", None)                            # the cloth moved: the nudges count again from 0
    assert r.nudges == 0 and r.choose(frame) is best


def test_scene_with_bin_from_tf():
    s = scene_with_bin(SCENES["baxter_left"], at(0.45, 0.25, -0.62))
    np.testing.assert_allclose(s.bin_center_m, [0.45, 0.25, -0.52])
    assert s.bin_floor_z_m == -0.62 and s.drum_axis == SCENES["baxter_left"].drum_axis
