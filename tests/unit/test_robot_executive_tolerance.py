"""The executive's per-way-point tolerances: the gripper closes at the grasp pose (the approach ends
within 2 mm, not the general 1 cm), and a release over the bin that the arm cannot settle on happens
where the arm got when within 5 cm."""

import numpy as np

from robot.closed_loop import execute_in_sim
from robot.executive import ExecutiveParams, GraspExecutive
from robot.placements import SCENES
from robot.planner import Phase, PlanParams, Waypoint, plan_grasp
from robot.model import load_arm


def top_grasp(scene, offset=(0.05, -0.05, -0.02)):
    G = np.eye(4)
    G[:3, :3] = np.diag([1.0, -1.0, -1.0])
    G[:3, 3] = np.asarray(scene.bin_center_m) + offset
    return G


def run_at(plan, T_ee, seconds, params=None, dt=0.01):
    """Step the executive with the end effector held at ``T_ee``; the phases it went through."""
    ex = GraspExecutive(plan, params)
    phases = []
    for k in range(int(seconds / dt)):
        cmd = ex.step(k * dt, T_ee)
        if not phases or phases[-1] != cmd.phase:
            phases.append(cmd.phase)
        if ex.finished:
            break
    return phases, ex


def test_plan_sets_the_approach_and_release_tolerances():
    scene = SCENES["baxter_left"]
    plan = {w.phase: w for w in plan_grasp(top_grasp(scene), scene, "bin")}
    assert plan[Phase.APPROACH].position_tolerance_m == PlanParams.grasp_position_tolerance_m == 0.002
    assert plan[Phase.APPROACH].accept_within_m == PlanParams.grasp_fallback_tolerance_m
    assert plan[Phase.TRANSFER].accept_within_m == PlanParams.release_tolerance_m
    assert plan[Phase.RETREAT].accept_within_m == PlanParams.release_tolerance_m
    drum = {w.phase: w for w in plan_grasp(top_grasp(scene), scene, "drum")}
    assert drum[Phase.TRANSFER].accept_within_m is None          # into the drum: the executive's tolerance


def test_the_arm_closes_at_the_grasp_pose_in_closed_loop():
    arm = load_arm("baxter_left")
    scene = SCENES["baxter_left"]
    r = execute_in_sim(arm, top_grasp(scene), scene, "bin", rate_hz=100.0, max_time_s=40.0)
    assert r.success, r.message
    approach = next(p for p in r.history if p.phase == Phase.APPROACH)
    assert approach.position_error_m <= 0.002 + 1e-4


def test_way_point_tolerance_and_best_effort():
    G = np.eye(4)
    near = G.copy()
    near[2, 3] += 0.005                                       # 5 mm off: inside 1 cm, outside 2 mm
    p = ExecutiveParams(min_segment_s=0.1, settle_timeout_s=3.0, best_effort_s=1.0)
    strict = [Waypoint(Phase.APPROACH, G, False, 0.002)]
    phases, ex = run_at(strict, near, 10.0, p)
    assert phases[-1] == Phase.FAILED                           # 2 mm asked, 5 mm held: never settles
    fallback = [Waypoint(Phase.APPROACH, G, False, 0.002, 0.01)]
    phases, ex = run_at(fallback, near, 10.0, p)
    assert phases[-1] == Phase.DONE
    t_end = ex.history[0].end_s
    assert 1.0 <= t_end <= 1.0 + p.min_segment_s + 0.05        # after best_effort_s, not before
    far = G.copy()
    far[0, 3] += 0.03                                           # a release 3 cm short of its point
    phases, _ = run_at([Waypoint(Phase.TRANSFER, G, True, None, 0.05)], far, 10.0, p)
    assert phases[-1] == Phase.DONE
    phases, _ = run_at([Waypoint(Phase.TRANSFER, G, True)], far, 10.0, p)
    assert phases[-1] == Phase.FAILED


def test_a_slow_arm_is_not_a_stuck_one():
    """The lift ends short only once the arm stops rising; one rising slowly (a starved control loop)
    gets there."""
    G = np.eye(4)
    top = G.copy()
    top[2, 3] = 0.5
    p = ExecutiveParams(min_segment_s=0.1)
    for speed_m_s, reached in ((0.05, True), (0.0, False)):
        ex = GraspExecutive([Waypoint(Phase.LIFT, top, True)], p)
        T, t = G.copy(), 0.0
        while not ex.finished and t < 60.0:
            ex.step(t, T)
            T[2, 3] = min(0.5, T[2, 3] + speed_m_s * 0.01)
            t += 0.01
        assert ex.phase == Phase.DONE
        assert (ex.lift_shortfall_m == 0.0) == reached, ex.lift_shortfall_m
        if not reached:
            assert ex.history[0].end_s <= ex._duration_s + p.lift_timeout_s + p.stall_window_s + 0.05
