import numpy as np
import pytest

from robot.grasp import (SCENES, ExecutiveParams, GraspExecutive, Phase, grasp_in_world, interpolate_pose,
                         execute_in_sim, plan_grasp, pose_error)
from robot.model import load_arm

EXPECTED = [Phase.PRE_GRASP, Phase.APPROACH, Phase.CLOSE, Phase.LIFT, Phase.TRANSFER, Phase.RELEASE, Phase.RETREAT,
            Phase.DONE]


def top_grasp(scene, offset=(0.05, -0.05, -0.02), yaw=0.3):
    """A grasp from above in the bin: z (approach) down, x (sliding axis) yawed."""
    c, s = np.cos(yaw), np.sin(yaw)
    G = np.eye(4)
    G[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    G[:3, 3] = np.asarray(scene.bin_center_m) + offset
    return G


def test_grasp_in_world_through_camera():
    T_world_camera = np.eye(4)
    T_world_camera[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down
    T_world_camera[:3, 3] = [0.5, 0.3, 0.8]
    T_camera_grasp = np.eye(4)
    T_camera_grasp[:3, 3] = [0.1, 0.0, 1.0]  # 1 m in front of the camera, approach = camera z
    G = grasp_in_world(T_camera_grasp, T_world_camera)
    np.testing.assert_allclose(G[:3, 3], [0.6, 0.3, -0.2])
    np.testing.assert_allclose(G[:3, 2], [0.0, 0.0, -1.0])


def test_plan_geometry():
    scene = SCENES["baxter_left"]
    G = top_grasp(scene)
    plan = plan_grasp(G, scene, "bin")
    assert [w.phase for w in plan] == EXPECTED[:-1]
    pre, approach, close, lift, transfer, release, retreat = plan
    np.testing.assert_allclose(pre.T_world_ee[:3, 3], G[:3, 3] + [0, 0, 0.15])  # above, along -approach
    np.testing.assert_allclose(approach.T_world_ee, G)
    assert close.gripper_closed and lift.gripper_closed and transfer.gripper_closed
    assert not release.gripper_closed and not pre.gripper_closed
    np.testing.assert_allclose(lift.T_world_ee[:3, 3], G[:3, 3] + [0, 0, 1.0])  # lift 1 m (paper, sec. VI-A)
    np.testing.assert_allclose(transfer.T_world_ee[:3, 2], [0, 0, -1], atol=1e-12)
    drum = plan_grasp(G, scene, "drum")[4].T_world_ee
    np.testing.assert_allclose(drum[:3, 2], scene.drum_axis)
    R = drum[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        plan_grasp(G, scene, "floor")


def test_interpolation_ends():
    scene = SCENES["panda"]
    A, B = np.eye(4), top_grasp(scene)
    assert pose_error(interpolate_pose(A, B, 0.0), A) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert pose_error(interpolate_pose(A, B, 1.0), B) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_executive_fails_on_unreachable_waypoint():
    scene = SCENES["baxter_left"]
    plan = plan_grasp(top_grasp(scene), scene, "bin")
    ex = GraspExecutive(plan, ExecutiveParams(settle_timeout_s=1.0))
    T_stuck = np.eye(4)  # an arm that never moves
    t = 0.0
    while not ex.finished and t < 30.0:
        cmd = ex.step(t, T_stuck)
        t += 0.05
    assert ex.phase == Phase.FAILED and "pre_grasp" in cmd.message


@pytest.mark.parametrize("name,destination", [("baxter_left", "bin"), ("baxter_left", "drum"), ("panda", "drum")])
def test_full_grasp_in_closed_loop(name, destination):
    """Driver + controller + executive through every phase; the world placement is reachable."""
    arm = load_arm(name)
    scene = SCENES[name]
    r = execute_in_sim(arm, top_grasp(scene), scene, destination, rate_hz=100.0, max_time_s=40.0)
    assert r.success, r.message
    assert [h.phase for h in r.history] == EXPECTED
    for h in r.history[:-1]:   # the lift ends on position alone (orientation free once off the bin)
        assert h.position_error_m <= 0.01 and (h.phase == Phase.LIFT or h.orientation_error_rad <= 0.05)
    assert r.max_abs_qdot_ratio <= 1.0 + 1e-12
    assert np.all((r.q_rad >= arm.q_min_rad) & (r.q_rad <= arm.q_max_rad))


def test_lift_frees_the_orientation_once_off_the_bin():
    """An arm that follows its target exactly: the orientation activation is 1 until the lift has
    risen ``lift_free_orientation_from_m``, 0 at the top, back to 1 during the transfer, and it never
    jumps (the quintic profiles)."""
    scene = SCENES["baxter_left"]
    G = top_grasp(scene)
    ex = GraspExecutive(plan_grasp(G, scene, "bin"))
    p = ex.params
    T, t, rows = np.eye(4), 0.0, []
    T[:] = plan_grasp(G, scene, "bin")[0].T_world_ee
    while not ex.finished and t < 60.0:
        cmd = ex.step(t, T)
        rows.append((cmd.phase, cmd.T_world_target[2, 3] - G[2, 3], cmd.orientation_activation))
        T = cmd.T_world_target
        t += 0.01
    assert ex.phase == Phase.DONE
    by_phase = {}
    for ph, rise, a in rows:
        by_phase.setdefault(ph, []).append((rise, a))
    for ph in (Phase.PRE_GRASP, Phase.APPROACH, Phase.CLOSE, Phase.RELEASE, Phase.RETREAT):
        assert all(a == 1.0 for _, a in by_phase[ph]), ph
    lift = by_phase[Phase.LIFT]
    assert all(a == 1.0 for rise, a in lift if rise <= p.lift_free_orientation_from_m)
    assert lift[-1][1] == 0.0 and lift[-1][0] == pytest.approx(1.0, abs=0.02)
    transfer = [a for _, a in by_phase[Phase.TRANSFER]]
    assert transfer[0] == 0.0 and transfer[-1] == 1.0
    steps = np.abs(np.diff([a for _, _, a in rows]))
    assert steps.max() < 0.05
