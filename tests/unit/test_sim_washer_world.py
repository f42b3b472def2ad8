"""sim.world's washer: the cloth hanging out of the door, the washer node's recovery pose grasped and
pulled out along the drum axis (held = out of the door region still pinched), a release forced by a
lost driver, the next cloth hung in, and the machine without cloth (the recovery finds none)."""

import numpy as np
import pytest

from geometry.washer import WasherParams
from operators.washer.core import WasherRecovery, world_up_in_camera
from operators.washer.geometry import WasherGeometry
from operators.washer.model import build_model
from sim.grasp_cycle import GraspCycle
from sim.world import build_washer_world, washer_frames


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("washer_cache")


@pytest.fixture(scope="module")
def core():
    from sim.scenes import make_scene

    w = make_scene("washer", 1).params["washer"]
    g = WasherGeometry.from_dict({"door_center_height_m": w["door_center_height_m"], "door_radius_m": w["door_radius_m"]})
    return WasherRecovery(build_model(g))


def best_pose(world, T_wc, K, prof, core, rng):
    hist, r = [], None
    for _ in range(3):   # the node fuses a few frames of a static view for the pinch replay
        depth = world.render(prof, T_wc, rng)
        r = core.process(depth, K, world_up_in_camera(T_wc), depth_history=hist)
        hist.append((r.T_camera_washer, depth))
    return r


def pull_out(cycle, G, T_door, T_basket, released_by="gripper", steps=40):
    T = G.copy()
    for k in range(1, steps + 1):                # 0.45 m along the door's normal in 1.8 s
        T = G.copy()
        T[:3, 3] = G[:3, 3] + 0.45 * (k / 40) * T_door[:3, 0]
        cycle.move(T, 0.045)
    if steps == 40:
        for k in range(1, 21):                   # over the basket
            T2 = T.copy()
            T2[:3, 3] = T[:3, 3] + (T_basket[:3, 3] + [0, 0, 0.35] - T[:3, 3]) * k / 20
            cycle.move(T2, 0.1)
    return cycle.open(False, np.random.default_rng(0), released_by)


def test_recovery_pose_grasped_pulled_out_and_the_next_cloth_hung_in(cache, core):
    world, T_wc, K, prof = build_washer_world("hand_towel", 1, grid=(12, 20), cache_dir=str(cache))
    assert 0.2 < world.door_fraction() < 1.0                 # partly in the drum, partly hanging out
    before = world.vertices().copy()
    r = best_pose(world, T_wc, K, prof, core, np.random.default_rng(0))
    assert r.status == "ok" and len(r.poses), r.detail
    T_door, T_basket = washer_frames(world.scene)
    cycle = GraspCycle(world, 1)
    assert cycle.close(T_wc @ r.poses[0]).reason == "ok"
    rec = pull_out(cycle, T_wc @ r.poses[0], T_door, T_basket)
    assert rec.outcome == "held" and rec.left_door and rec.scene == "washer", rec.to_json()
    assert rec.pull_m > 0.4 and rec.in_basket >= 0.4
    assert rec.removed == [0] and rec.returned == [0]       # taken away, the next one to be hung in
    assert not world.in_bin[0] and world.refill() == [0]
    assert world.in_bin[0] and world.door_fraction() > 0.2
    assert np.abs(world.vertices() - before).max() > 0.05
    assert sorted(p.name for p in cache.iterdir() if p.suffix == ".npz")[:1] == ["washerhang_hand_towel_12x20_1_1.npz"]


def test_driver_lost_mid_pull_releases_the_cloth_where_it_is(cache, core):
    world, T_wc, K, prof = build_washer_world("hand_towel", 1, grid=(12, 20), cache_dir=str(cache))
    r = best_pose(world, T_wc, K, prof, core, np.random.default_rng(1))
    T_door, T_basket = washer_frames(world.scene)
    cycle = GraspCycle(world, 1)
    cycle.close(T_wc @ r.poses[0])
    rec = pull_out(cycle, T_wc @ r.poses[0], T_door, T_basket, "driver_lost", steps=4)   # 4.5 cm out
    assert rec.released_by == "driver_lost" and not rec.left_door
    assert rec.outcome == "dropped" and rec.pull_m < 0.1
    assert world.in_bin[0] and rec.removed == []           # still hanging out: stays for the next grasp


def test_every_grasp_rehangs_a_missed_one_too_and_a_given_up_configuration_is_replaced(cache, core):
    world, T_wc, K, prof = build_washer_world("hand_towel", 1, grid=(12, 20), cache_dir=str(cache),
                                              rehang_every_grasp=True)
    before = world.vertices().copy()
    T_door, T_basket = washer_frames(world.scene)
    G = T_door.copy()                                      # in front of the door, 0.3 m out: nothing to pinch
    G[:3, 3] += 0.3 * T_door[:3, 0]
    cycle = GraspCycle(world, 1)
    assert cycle.close(G).reason == "off_cloth"
    rec = pull_out(cycle, G, T_door, T_basket, steps=4)
    assert rec.outcome == "missed" and rec.removed == [0] and rec.returned == [0]   # the paper's protocol
    assert world.refill() == [0] and world.in_bin[0]
    after_miss = world.vertices().copy()
    assert np.abs(after_miss - before).max() > 0.05          # another configuration hangs out of the door
    assert world.rehang() == [0] and world.in_bin[0]         # given up (none in reach): the next one
    assert np.abs(world.vertices() - after_miss).max() > 0.05 and world.door_fraction() > 0.2


def test_machine_without_cloth_recovery_finds_none(cache, core):
    world, T_wc, K, prof = build_washer_world("hand_towel", 1, grid=(12, 20), cache_dir=str(cache), has_cloth=False)
    assert not world.in_bin.any()
    r = core.process(world.render(prof, T_wc, np.random.default_rng(0)), K, world_up_in_camera(T_wc))
    assert r.status == "no_misplaced_cloth" and not len(r.poses), r.detail


def test_washer_frames():
    from sim.scenes import make_scene

    s = make_scene("washer", 1)
    D, B = washer_frames(s, (0.40, -0.35))
    zc = s.params["washer"]["door_center_height_m"]
    np.testing.assert_allclose(D[:3, 3], s.T_world_object[:3, 3] + [0, 0, zc])
    np.testing.assert_allclose(B[:3, 3], s.T_world_object[:3, :3] @ [0.40, -0.35, 0.0] + s.T_world_object[:3, 3])
    assert B[2, 3] == 0.0 and WasherParams().door_center_height_m > 0
