"""The grasp cycle closed loop without any bus: simulated driver + task-priority controller + executive.

The same cores the graph's nodes run (``robot.nodes``), stepped in one process at a fixed rate, so
a whole cycle runs in about a second of wall time: used by the reachability study (``python -m
robot.reach``) and the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.executive import ExecutiveParams, GraspExecutive, PhaseRecord
from robot.placements import Scene
from robot.planner import Phase, PlanParams, plan_grasp


@dataclass
class ExecutionResult:
    success: bool
    history: list[PhaseRecord]
    duration_s: float
    q_rad: np.ndarray  # final configuration
    max_abs_qdot_ratio: float  # max over the run of |qdot| / qdot_max (<= 1)
    message: str = ""


def execute_in_sim(arm, T_world_grasp: np.ndarray, scene: Scene, destination: str = "drum",
                   q0_rad: np.ndarray | None = None, rate_hz: float = 100.0, max_time_s: float = 60.0,
                   plan_params: PlanParams | None = None, executive_params: ExecutiveParams | None = None,
                   controller_params=None, until: Phase | None = None, choose_twin: bool = True) -> ExecutionResult:
    """Closed loop without any bus: simulated driver + task-priority controller + executive.

    ``until``: run the plan only up to and including that phase (e.g. ``Phase.APPROACH``: can the arm
    get the gripper to the grasp pose from ``q0_rad``?). ``choose_twin`` False: the grasp pose as given,
    not its symmetric twin when that is closer in orientation (``robot.planner.nearest_symmetric_grasp``).

    One tick: read the driver state, step the executive with the current end-effector pose (and joint
    positions), set the controller's target (a joint-space target during ``return_home``), command the controller's velocity, step the driver (``rate_hz``).
    """
    from robot.controller import ControllerParams, TaskPriorityController
    from robot.driver import DriverParams, SimulatedArmDriver

    cparams = controller_params or ControllerParams(dt_s=1.0 / rate_hz)
    controller = TaskPriorityController(arm, cparams)
    driver = SimulatedArmDriver(arm, q0_rad, DriverParams(rate_hz=rate_hz))
    state = driver.read_state()
    plan = plan_grasp(T_world_grasp, scene, destination, plan_params, arm.ee_pose(state.q_rad) if choose_twin else None)
    if until is not None:
        plan = plan[:next(k for k, w in enumerate(plan) if w.phase == until) + 1]
    executive = GraspExecutive(plan, executive_params, arm.q_home_rad)
    worst = 0.0
    cmd = None
    while state.stamp_s < max_time_s and not executive.finished:
        T_ee = arm.ee_pose(state.q_rad)
        cmd = executive.step(state.stamp_s, T_ee, state.q_rad)
        if cmd.q_target_rad is not None:
            controller.set_joint_target(cmd.q_target_rad, cmd.qdot_target_rad_s)
        else:
            controller.clear_joint_target()
            controller.ee.set_target(cmd.T_world_target, cmd.velocity_world)
        controller.ee.set_orientation_activation(cmd.orientation_activation)
        result = controller.update(state.q_rad)
        driver.command_velocity(result.qdot_rad_s, state.stamp_s)
        driver.command_gripper(cmd.gripper_closed)
        state = driver.step()
        worst = max(worst, float(np.max(np.abs(state.qdot_rad_s) / arm.qdot_max_rad_s)))
    message = cmd.message if cmd is not None else ""
    if not executive.finished:
        message = f"timed out in {executive.phase.value}"
    return ExecutionResult(executive.phase == Phase.DONE, executive.history, state.stamp_s, state.q_rad, worst, message)
