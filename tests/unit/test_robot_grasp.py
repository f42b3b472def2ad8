import numpy as np
import pytest

from robot.closed_loop import execute_in_sim
from robot.executive import ExecutiveParams, GraspExecutive
from robot.placements import SCENES
from robot.planner import Phase, grasp_in_world, interpolate_pose, plan_grasp, pose_error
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


def _run_stuck_cartesian(ex, q0, q_follows=True, t_max=60.0, dt=0.01):
    """An arm whose end effector never gets anywhere (identity pose) but whose joints follow a
    joint-space target exactly when one is commanded (the controller's joint mode, ideally)."""
    q, t, cmds = np.array(q0, float), 0.0, []
    while not ex.finished and t < t_max:
        cmd = ex.step(t, np.eye(4), q)
        cmds.append((t, cmd, q.copy()))
        if cmd.q_target_rad is not None and q_follows:
            q = cmd.q_target_rad.copy()
        t += dt
    return cmds


def test_return_home_after_a_waypoint_not_reached():
    """A pre-grasp not reached: phase return_home (gripper open) moves a joint-space target from the
    joints where the arm is stuck to home, continuously and with its velocity; then failed, with the
    original failure's message (the experiment counts it as not executed)."""
    scene = SCENES["baxter_left"]
    arm = load_arm("baxter_left")
    q0 = arm.q_max_rad - 0.01   # caught at the upper limits
    ex = GraspExecutive(plan_grasp(top_grasp(scene), scene, "bin"), ExecutiveParams(settle_timeout_s=1.0),
                        arm.q_home_rad)
    cmds = _run_stuck_cartesian(ex, q0)
    assert ex.phase == Phase.FAILED
    assert [h.phase for h in ex.history] == [Phase.PRE_GRASP, Phase.RETURN_HOME, Phase.FAILED]
    home = [(t, c) for t, c, _ in cmds if c.phase == Phase.RETURN_HOME]
    first = home[0][1]
    assert first.phase_changed and first.message.startswith("pre_grasp: not reached")
    assert np.allclose(first.q_target_rad, q0)                     # starts where the arm is: no jump
    assert all(not c.gripper_closed for _, c in home)
    assert np.allclose(home[-1][1].q_target_rad, arm.q_home_rad, atol=1e-6)
    steps = [np.max(np.abs(b.q_target_rad - a.q_target_rad)) for (_, a), (_, b) in zip(home, home[1:])]
    assert max(steps) <= ex.params.joint_speed_rad_s * 1.875 * 0.01 + 1e-9   # quintic peak speed 15/8 x mean
    for (ta, a), (tb, b) in zip(home[10:-10:25], home[11:-9:25]):   # feed-forward = d/dt of the target
        assert np.allclose((b.q_target_rad - a.q_target_rad) / (tb - ta), 0.5 * (a.qdot_target_rad_s + b.qdot_target_rad_s),
                           atol=1e-3)
    last = cmds[-1][1]
    assert last.phase == Phase.FAILED and last.q_target_rad is None and not last.gripper_closed
    assert last.message.startswith("pre_grasp: not reached") and "returned home" in last.message


def test_return_home_gives_up_when_home_is_not_reached():
    scene = SCENES["baxter_left"]
    arm = load_arm("baxter_left")
    ex = GraspExecutive(plan_grasp(top_grasp(scene), scene, "bin"), ExecutiveParams(settle_timeout_s=1.0),
                        arm.q_home_rad)
    cmds = _run_stuck_cartesian(ex, arm.q_max_rad - 0.01, q_follows=False)   # the joints do not move either
    assert [h.phase for h in ex.history] == [Phase.PRE_GRASP, Phase.RETURN_HOME, Phase.FAILED]
    assert "home not reached" in cmds[-1][1].message


@pytest.mark.parametrize("q_given,enabled", [(False, True), (True, False)])
def test_no_return_home_without_joints_or_when_off(q_given, enabled):
    scene = SCENES["baxter_left"]
    arm = load_arm("baxter_left")
    ex = GraspExecutive(plan_grasp(top_grasp(scene), scene, "bin"),
                        ExecutiveParams(settle_timeout_s=1.0, return_home=enabled), arm.q_home_rad)
    t = 0.0
    while not ex.finished and t < 30.0:
        cmd = ex.step(t, np.eye(4), arm.q_home_rad if q_given else None)
        assert cmd.q_target_rad is None
        t += 0.05
    assert [h.phase for h in ex.history] == [Phase.PRE_GRASP, Phase.FAILED]


# Where a chained run of random bin-picking cycles (execute_in_sim from the previous cycle's joints, the
# graph's bin) got caught: both wrist rolls wound up towards -pi over the earlier free-orientation lifts.
# From there the next pre-grasp asks the wrist to turn on, into its limits (joint-limit task active on w0
# and w2), and the local controller stops 0.32 m / 0.10 rad short, the signature of the bath-towel stall
# (0.34 m / 0.11 rad, docs/experiments/robot.md).
STUCK_Q = np.array([-0.6159, 0.5791, -0.6216, 0.3985, -2.4264, -0.94, -2.1179])
STUCK_GRASP = np.array([[-0.90829, -0.39754, -0.13028, 0.3515], [-0.41581, 0.8921, 0.17681, 0.30172],
                        [0.04593, 0.21476, -0.97559, -0.42547], [0.0, 0.0, 0.0, 1.0]])


def _stuck_case():
    import dataclasses

    from robot.reach import bin_in_robot_world, graph_placement

    T, _ = bin_in_robot_world(1, *graph_placement())
    scene = dataclasses.replace(SCENES["baxter_left"], bin_center_m=tuple(T[:3, 3] + [0.0, 0.0, 0.10]),
                                bin_floor_z_m=float(T[2, 3]))
    G = STUCK_GRASP.copy()
    u, _, vt = np.linalg.svd(G[:3, :3])   # the stored rotation is rounded: back onto SO(3)
    G[:3, :3] = u @ vt
    return scene, G


def test_stall_reproduced_and_escaped_by_the_return_home():
    """Before: from the wound-up wrist the pre-grasp is not reached, and again from where the arm
    stopped (the stall: every later pre-grasp the same). After: the failed attempt returns home in
    joint space, and from home the same grasp completes."""
    arm = load_arm("baxter_left")
    scene, G = _stuck_case()
    off = ExecutiveParams(return_home=False)
    r1 = execute_in_sim(arm, G, scene, "bin", q0_rad=STUCK_Q, max_time_s=60.0, executive_params=off)
    assert not r1.success and r1.message.startswith("pre_grasp: not reached")
    assert float(r1.message.split("(")[1].split(" m")[0]) > 0.2
    r2 = execute_in_sim(arm, G, scene, "bin", q0_rad=r1.q_rad, max_time_s=60.0, executive_params=off)
    assert not r2.success and r2.message.startswith("pre_grasp: not reached")

    r3 = execute_in_sim(arm, G, scene, "bin", q0_rad=STUCK_Q, max_time_s=60.0)
    assert [h.phase for h in r3.history] == [Phase.PRE_GRASP, Phase.RETURN_HOME, Phase.FAILED]
    assert "returned home" in r3.message and np.max(np.abs(r3.q_rad - arm.q_home_rad)) <= 0.02
    assert r3.max_abs_qdot_ratio <= 1.0 + 1e-12
    assert np.all((r3.q_rad >= arm.q_min_rad) & (r3.q_rad <= arm.q_max_rad))
    r4 = execute_in_sim(arm, G, scene, "bin", q0_rad=r3.q_rad, max_time_s=60.0)
    assert r4.success, r4.message
