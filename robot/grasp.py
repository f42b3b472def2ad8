"""Grasp execution: way-points of paper 001's Fig. 5 / Fig. 8 and a state machine that drives the
controller through them.

Sequence (paper 001, sec. V and VI-A): pre-grasp above the grasp pose, approach along the approach
axis, close the gripper, lift (1 m in the bin-picking experiment), move over the drum (or back over
the bin), release, retreat. Between way-points the end-effector target moves along a straight line
with a slerp of orientation (the paper: "the end-effector trajectory is generated in the operational
space by interpolating the current pose and the grasp pose"); the timing law is a quintic smooth
step (our choice: zero velocity and acceleration at both ends) whose duration comes from a linear
and an angular speed limit.

Grasp poses follow the project convention: x = gripper sliding axis, z = approach direction; the
arm's end-effector frame uses the same convention, so a grasp pose is an end-effector target as is.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from robot.tasks import smooth_step


DESTINATIONS = ("drum", "bin", "outside")


class Phase(str, enum.Enum):
    IDLE = "idle"
    PRE_GRASP = "pre_grasp"
    APPROACH = "approach"
    CLOSE = "close"
    LIFT = "lift"
    TRANSFER = "transfer"
    RELEASE = "release"
    RETREAT = "retreat"
    RETURN_HOME = "return_home"  # after a way-point not reached: back to the home posture in joint space
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class Scene:
    """Where the bin and the washer drum are in ``world`` (robot base, z up), metres.

    ``drum_axis`` points from the door into the drum (horizontal for a front loader).
    ``lift_height_m``: how far the grasped cloth is lifted (paper 001, sec. VI-A: 1 m on Baxter).
    """

    bin_center_m: tuple[float, float, float]
    bin_floor_z_m: float
    drum_door_center_m: tuple[float, float, float]
    drum_axis: tuple[float, float, float]
    lift_height_m: float = 1.0
    outside_center_m: tuple[float, float, float] | None = None  # a destination outside the bin (on the floor)


OUTSIDE_LEFT = (0.15, 0.90, -0.30)
OUTSIDE_RIGHT = (0.15, -0.90, -0.30)

# Placements checked reachable by tests/test_robot_grasp.py (grasp in the bin, 1 m lift, release).
SCENES = {
    # Baxter's base is its torso (~0.93 m above the floor; left shoulder at (0.11, 0.31, 0.40)): the bin
    # stands on the floor in front, the washer door faces the robot, front-left. A 1 m lift with the
    # gripper pointing down needs the bin this low and close.
    # The "outside" destination (emptying a bin): beside the robot, clear of every bin the simulated
    # world draws (robot x 0.40-0.55, y 0.16-0.36 for the left arm, inner half-sizes up to 0.30 m).
    "baxter_left": Scene((0.50, 0.30, -0.50), -0.60, (0.75, 0.70, -0.10), (1.0, 0.0, 0.0), 1.0, OUTSIDE_LEFT),
    "baxter_right": Scene((0.50, -0.30, -0.50), -0.60, (0.75, -0.70, -0.10), (1.0, 0.0, 0.0), 1.0, OUTSIDE_RIGHT),
    # Panda's base is on a bench; shoulder at (0, 0, 0.33). Its 0.85 m reach does not allow a 1 m
    # vertical lift with the gripper down over a bin: it lifts 0.6 m.
    "panda": Scene((0.50, 0.0, -0.25), -0.35, (0.30, 0.40, 0.10), (0.0, 1.0, 0.0), 0.6),
}


@dataclass
class PlanParams:
    pre_grasp_distance_m: float = 0.15  # back off along -approach
    lift_height_m: float | None = None  # None: the scene's (paper 001, sec. VI-A: "lift the item 1 meter")
    release_height_m: float = 0.35  # above the bin centre when placing back in the bin
    drum_insert_m: float = 0.10  # past the door plane along the drum axis
    retreat_distance_m: float = 0.20


@dataclass
class Waypoint:
    phase: Phase
    T_world_ee: np.ndarray  # 4x4 target at the end of the phase
    gripper_closed: bool  # gripper command during the phase


def grasp_in_world(T_camera_grasp: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """``T_world_grasp = T_world_camera T_camera_grasp`` (poses as 4x4)."""
    return np.asarray(T_world_camera, float) @ np.asarray(T_camera_grasp, float)


def _frame_with_z(z_axis: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation whose z is ``z_axis`` and whose x is ``x_hint`` made orthogonal to it."""
    z = z_axis / np.linalg.norm(z_axis)
    x = x_hint - (x_hint @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def nearest_symmetric_grasp(T_world_grasp: np.ndarray, T_world_ee: np.ndarray) -> np.ndarray:
    """The grasp pose or its half-turn about its approach axis, whichever is closer in orientation
    to ``T_world_ee``: a parallel gripper closes the same either way, and the wrist turns less."""
    G = np.asarray(T_world_grasp, float)
    flipped = G.copy()
    flipped[:3, :2] *= -1.0
    return flipped if pose_error(flipped, T_world_ee)[1] < pose_error(G, T_world_ee)[1] else G.copy()


def plan_grasp(T_world_grasp: np.ndarray, scene: Scene, destination: str = "drum",
               params: PlanParams | None = None, T_world_ee: np.ndarray | None = None) -> list[Waypoint]:
    """Way-points for one grasp (Fig. 5a / 5b and Fig. 8 of paper 001).

    With the current end-effector pose ``T_world_ee`` given, the grasp is first replaced by its
    symmetric twin if that is closer (``nearest_symmetric_grasp``).

    ``destination`` ``"drum"``: lift, then into the drum door along ``scene.drum_axis`` and release
    (bin to washer; also the washer recovery of sec. IV, where the cloth is moved to the drum centre).
    ``"bin"``: lift and release over the bin (the bin-picking experiment of sec. VI-A).
    ``"outside"``: lift, move over ``scene.outside_center_m`` (a place on the floor beside the bin) and
    release there (emptying a bin, sec. VI-A's second experiment).
    """
    if destination not in DESTINATIONS:
        raise ValueError(f"destination must be one of {DESTINATIONS}, not {destination!r}")
    if destination == "outside" and scene.outside_center_m is None:
        raise ValueError("this scene has no 'outside' destination")
    p = params or PlanParams()
    G = np.asarray(T_world_grasp, float)
    if T_world_ee is not None:
        G = nearest_symmetric_grasp(G, T_world_ee)
    approach = G[:3, 2]
    pre = G.copy()
    pre[:3, 3] -= p.pre_grasp_distance_m * approach
    lift = G.copy()
    lift[:3, 3] += np.array([0.0, 0.0, scene.lift_height_m if p.lift_height_m is None else p.lift_height_m])
    place = np.eye(4)
    if destination == "drum":
        axis = np.asarray(scene.drum_axis, float)
        place[:3, :3] = _frame_with_z(axis, G[:3, 0])
        place[:3, 3] = np.asarray(scene.drum_door_center_m) + p.drum_insert_m * axis / np.linalg.norm(axis)
    else:
        place[:3, :3] = _frame_with_z(np.array([0.0, 0.0, -1.0]), G[:3, 0])
        centre = scene.bin_center_m if destination == "bin" else scene.outside_center_m
        place[:3, 3] = np.asarray(centre) + np.array([0.0, 0.0, p.release_height_m if destination == "bin" else 0.0])
    retreat = place.copy()
    retreat[:3, 3] -= p.retreat_distance_m * place[:3, 2]
    return [
        Waypoint(Phase.PRE_GRASP, pre, False),
        Waypoint(Phase.APPROACH, G, False),
        Waypoint(Phase.CLOSE, G, True),
        Waypoint(Phase.LIFT, lift, True),
        Waypoint(Phase.TRANSFER, place, True),
        Waypoint(Phase.RELEASE, place, False),
        Waypoint(Phase.RETREAT, retreat, False),
    ]


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """Straight line in position, slerp in orientation, ``s`` in [0, 1]."""
    T = np.eye(4)
    T[:3, 3] = (1.0 - s) * T0[:3, 3] + s * T1[:3, 3]
    T[:3, :3] = T0[:3, :3] @ pin.exp3(s * pin.log3(T0[:3, :3].T @ T1[:3, :3]))
    return T


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(position error m, orientation error rad) between two 4x4 poses."""
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dr = float(np.linalg.norm(pin.log3(T_a[:3, :3].T @ T_b[:3, :3])))
    return dp, dr


@dataclass
class ExecutiveParams:
    linear_speed_m_s: float = 0.25
    angular_speed_rad_s: float = 0.8
    min_segment_s: float = 0.5
    position_tolerance_m: float = 0.01
    orientation_tolerance_rad: float = 0.05
    gripper_time_s: float = 0.5  # dwell while the gripper closes / opens
    settle_timeout_s: float = 5.0  # after the interpolation ends, this long to reach tolerance
    lift_timeout_s: float = 1.0  # a lift not reached by then ends where the arm got (out of reach above)
    # Lift with the orientation free once the cloth is off the bin (choice, see GraspExecutive): the
    # end-effector task's orientation rows fade out between these rises of the target above the grasp
    # (bins are at most 0.30 m deep), and back in over ``orientation_return_s`` at the transfer's start.
    lift_free_orientation_from_m: float = 0.05
    lift_free_orientation_width_m: float = 0.20
    orientation_return_s: float = 1.0
    # Joint-space escape (ours, see GraspExecutive): after a motion phase that failed, return to the home
    # posture along a straight line in joint space, then end failed. Needs ``q_home_rad`` and ``q_rad``.
    return_home: bool = True
    joint_speed_rad_s: float = 0.5  # of the joint that moves farthest (the duration's limit)
    joint_tolerance_rad: float = 0.02  # every joint within this of home ends the return


@dataclass
class ExecutiveCommand:
    phase: Phase
    T_world_target: np.ndarray  # end-effector target for the controller now
    velocity_world: np.ndarray  # the target's velocity [v; w] (feed-forward for the controller)
    gripper_closed: bool
    phase_changed: bool
    message: str = ""
    orientation_activation: float = 1.0  # of the end-effector task's orientation rows (1 pose, 0 position only)
    # Joint-space target (phase return_home only; None otherwise): the controller tracks it instead of the pose
    q_target_rad: np.ndarray | None = None
    qdot_target_rad_s: np.ndarray | None = None


@dataclass
class PhaseRecord:
    phase: Phase
    start_s: float
    end_s: float | None = None
    position_error_m: float | None = None  # at the end of the phase (return_home: the largest joint error, rad)
    orientation_error_rad: float | None = None


class GraspExecutive:
    """State machine over a plan's way-points; ``step`` once per control tick.

    Motion phases end when the interpolation is over and the end effector is within tolerance of the
    way-point; gripper phases after ``gripper_time_s``. A motion phase that does not settle within
    ``settle_timeout_s`` after its interpolation ends fails the execution (``Phase.FAILED``), holding
    the current target; except the lift, which ends ``lift_timeout_s`` after its interpolation wherever
    the arm got (a grasp high on a pile asks for more than the arm reaches above the shoulder; the
    lift achieved is what the world measures), with ``lift_shortfall_m`` recorded. ``history`` reports every phase with its times and final errors.

    The lift goes straight up in world z by the plan's lift height; its orientation is free once the
    cloth is off the bin (our choice: the paper lifts 1 m without saying how the wrist turns; with the
    gripper kept pointing down, Baxter's left arm cannot rise 1 m from the near half of a bin on the
    floor, see docs/experiments/robot.md): ``orientation_activation`` falls from 1 to 0 (quintic) while the
    target rises from ``lift_free_orientation_from_m`` to that plus ``lift_free_orientation_width_m``
    above the grasp, so the controller's end-effector task becomes a position task and the lower
    levels turn the wrist as the arm needs; the lift ends on position alone. The transfer starts from
    the pose reached (its interpolation begins there, so the orientation error is zero) and the
    orientation rows fade back in over ``orientation_return_s``.

    Joint-space escape (ours, beyond the paper): the controller is local (velocity level), and after a
    lift it can be caught at a joint limit / local minimum from which no Cartesian way-point is reached
    (measured: a 30-grasp bath-towel run stalled after 29 grasps, the arm 0.34 m short of every new
    pre-grasp, docs/experiments/robot.md). So, given the arm's home posture ``q_home_rad`` and the joint
    positions (``step(..., q_rad)``), a motion phase that fails does not end the execution at once:
    phase ``return_home`` opens the gripper (an execution abandoned while holding lets the cloth fall
    where it is, as before) and commands a joint-space target moving from the current joint positions
    to ``q_home_rad`` along a straight line (the joint box is convex, so the line stays inside the
    limits) with the quintic timing law, its duration from ``joint_speed_rad_s``
    (``ExecutiveCommand.q_target_rad`` / ``qdot_target_rad_s``; the controller tracks it in place of
    the pose). Once every joint is within ``joint_tolerance_rad`` of home (or ``settle_timeout_s``
    after the interpolation) the execution ends ``failed``, with the original failure's message
    (``"pre_grasp: not reached ...; returned home in 3.1 s"``), and the next grasp starts from home.
    """

    def __init__(self, plan: list[Waypoint], params: ExecutiveParams | None = None,
                 q_home_rad: np.ndarray | None = None):
        self.plan = plan
        self.params = params or ExecutiveParams()
        self.q_home_rad = None if q_home_rad is None else np.asarray(q_home_rad, float).copy()
        self._q_start: np.ndarray | None = None
        self._failure_message = ""
        self.index = -1
        self.phase = Phase.IDLE
        self.history: list[PhaseRecord] = []
        self._start_pose: np.ndarray | None = None
        self._start_s = 0.0
        self._duration_s = 0.0
        self._target = np.eye(4)
        self._gripper_closed = False
        self.lift_shortfall_m = 0.0  # how far below the lift way-point the lift ended (0 = reached)
        self.orientation_activation = 1.0

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.FAILED)

    def _begin(self, index: int, now_s: float, T_world_ee: np.ndarray) -> None:
        self.index = index
        if index >= len(self.plan):
            self.phase = Phase.DONE
            self.history.append(PhaseRecord(Phase.DONE, now_s, now_s))
            return
        wp = self.plan[index]
        self.phase = wp.phase
        self._start_pose = np.array(T_world_ee, float)
        self._start_s = now_s
        dp, dr = pose_error(self._start_pose, wp.T_world_ee)
        p = self.params
        self._duration_s = max(dp / p.linear_speed_m_s, dr / p.angular_speed_rad_s, p.min_segment_s)
        self._gripper_closed = wp.gripper_closed
        self.history.append(PhaseRecord(wp.phase, now_s))

    def step(self, now_s: float, T_world_ee: np.ndarray, q_rad: np.ndarray | None = None) -> ExecutiveCommand:
        """One tick: ``T_world_ee`` the end effector's pose; ``q_rad`` the joint positions (needed for the
        joint-space escape, class docstring; without them a failed phase ends the execution at once)."""
        changed = False
        if self.phase == Phase.IDLE:
            self._begin(0, now_s, T_world_ee)
            changed = True
        if self.phase == Phase.RETURN_HOME:
            return self._step_return_home(now_s, T_world_ee, q_rad)
        if self.finished:
            return ExecutiveCommand(self.phase, self._target.copy(), np.zeros(6), self._gripper_closed, changed)
        p = self.params
        wp = self.plan[self.index]
        t = now_s - self._start_s
        gripper_phase = wp.phase in (Phase.CLOSE, Phase.RELEASE)
        velocity = np.zeros(6)
        self.orientation_activation = self._orientation_activation(wp, t)
        if gripper_phase:
            self._target = wp.T_world_ee
            done = t >= p.gripper_time_s
        else:
            s = float(smooth_step(t / self._duration_s))
            self._target = interpolate_pose(self._start_pose, wp.T_world_ee, s)
            if s < 1.0:  # feed-forward: target velocity by a forward difference of the path
                h = 1e-3
                ahead = interpolate_pose(self._start_pose, wp.T_world_ee, float(smooth_step((t + h) / self._duration_s)))
                velocity[:3] = (ahead[:3, 3] - self._target[:3, 3]) / h
                velocity[3:] = pin.log3(ahead[:3, :3] @ self._target[:3, :3].T) / h
            done = False
            if t >= self._duration_s:
                dp, dr = pose_error(T_world_ee, wp.T_world_ee)
                free = self.orientation_activation < 1.0
                done = dp <= p.position_tolerance_m and (free or dr <= p.orientation_tolerance_rad)
                if not done and wp.phase == Phase.LIFT and t >= self._duration_s + p.lift_timeout_s:
                    done = True   # best effort: lift as high as the arm reaches, then go on (reported)
                    self.lift_shortfall_m = dp
                if not done and t >= self._duration_s + p.settle_timeout_s:
                    rec = self.history[-1]
                    rec.end_s, rec.position_error_m, rec.orientation_error_rad = now_s, dp, dr
                    msg = f"{wp.phase.value}: not reached ({dp:.3f} m, {dr:.3f} rad)"
                    if p.return_home and self.q_home_rad is not None and q_rad is not None:
                        return self._begin_return_home(now_s, T_world_ee, q_rad, msg)
                    self.phase = Phase.FAILED
                    self.history.append(PhaseRecord(Phase.FAILED, now_s, now_s))
                    return ExecutiveCommand(self.phase, self._target.copy(), np.zeros(6), self._gripper_closed, True, msg,
                                            self.orientation_activation)
        if done:
            rec = self.history[-1]
            rec.end_s = now_s
            rec.position_error_m, rec.orientation_error_rad = pose_error(T_world_ee, wp.T_world_ee)
            self._begin(self.index + 1, now_s, T_world_ee)
            changed = True
            if self.finished:
                return ExecutiveCommand(self.phase, self._target.copy(), np.zeros(6), self._gripper_closed, True)
            msg = f"lift ended {self.lift_shortfall_m:.2f} m short (out of reach)" if (
                wp.phase == Phase.LIFT and self.lift_shortfall_m > 0) else ""
            self.orientation_activation = self._orientation_activation(self.plan[self.index], 0.0)
            return ExecutiveCommand(self.phase, self._start_pose.copy(), np.zeros(6), self._gripper_closed, True, msg,
                                    self.orientation_activation)
        return ExecutiveCommand(self.phase, self._target.copy(), velocity, self._gripper_closed, changed, "",
                                self.orientation_activation)

    def _begin_return_home(self, now_s: float, T_world_ee: np.ndarray, q_rad: np.ndarray, failure: str) -> ExecutiveCommand:
        p = self.params
        self.phase = Phase.RETURN_HOME
        self._q_start = np.asarray(q_rad, float).copy()
        self._start_s = now_s
        self._duration_s = max(float(np.max(np.abs(self.q_home_rad - self._q_start))) / p.joint_speed_rad_s,
                               p.min_segment_s)
        self._gripper_closed = False
        self._target = np.array(T_world_ee, float)
        self._failure_message = failure
        self.orientation_activation = 1.0
        self.history.append(PhaseRecord(Phase.RETURN_HOME, now_s))
        return ExecutiveCommand(Phase.RETURN_HOME, self._target.copy(), np.zeros(6), False, True,
                                f"{failure}; returning home in joint space ({self._duration_s:.1f} s)", 1.0,
                                self._q_start.copy(), np.zeros_like(self._q_start))

    def _step_return_home(self, now_s: float, T_world_ee: np.ndarray, q_rad: np.ndarray | None) -> ExecutiveCommand:
        """Joint-space line ``q_start -> q_home`` with the quintic timing law (class docstring)."""
        p = self.params
        t = now_s - self._start_s
        x = t / self._duration_s
        s = float(smooth_step(x))
        dq = self.q_home_rad - self._q_start
        q_t = self._q_start + s * dq
        xc = min(max(x, 0.0), 1.0)
        qdot_t = (30.0 * xc * xc * (1.0 - xc) ** 2 / self._duration_s) * dq  # d/dt of 6x^5 - 15x^4 + 10x^3
        self._target = np.array(T_world_ee, float)
        if t >= self._duration_s:
            err = float(np.max(np.abs(self.q_home_rad - q_rad))) if q_rad is not None else np.inf
            reached = err <= p.joint_tolerance_rad
            if reached or t >= self._duration_s + p.settle_timeout_s:
                rec = self.history[-1]
                rec.end_s = now_s
                rec.position_error_m = err   # here: the largest joint error, rad
                self.phase = Phase.FAILED
                self.history.append(PhaseRecord(Phase.FAILED, now_s, now_s))
                how = f"returned home in {t:.1f} s" if reached else f"home not reached ({err:.3f} rad)"
                return ExecutiveCommand(Phase.FAILED, self._target.copy(), np.zeros(6), False, True,
                                        f"{self._failure_message}; {how}")
        return ExecutiveCommand(Phase.RETURN_HOME, self._target.copy(), np.zeros(6), False, False, "", 1.0,
                                q_t, qdot_t)

    def _orientation_activation(self, wp: Waypoint, t: float) -> float:
        """Activation of the orientation rows in phase ``wp`` at ``t`` s into it (class docstring)."""
        p = self.params
        if wp.phase == Phase.LIFT:
            rise = self._target[2, 3] - self._start_pose[2, 3] if t > 0.0 else 0.0
            return 1.0 - float(smooth_step((rise - p.lift_free_orientation_from_m) / p.lift_free_orientation_width_m))
        if wp.phase == Phase.TRANSFER:
            return float(smooth_step(t / p.orientation_return_s))
        return 1.0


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
                   controller_params=None) -> ExecutionResult:
    """Closed loop without any bus: simulated driver + task-priority controller + executive.

    One tick: read the driver state, step the executive with the current end-effector pose (and joint
    positions), set the controller's target (a joint-space target during ``return_home``), command the controller's velocity, step the driver (``rate_hz``).
    """
    from robot.controller import ControllerParams, TaskPriorityController
    from robot.driver import DriverParams, SimulatedArmDriver

    cparams = controller_params or ControllerParams(dt_s=1.0 / rate_hz)
    controller = TaskPriorityController(arm, cparams)
    driver = SimulatedArmDriver(arm, q0_rad, DriverParams(rate_hz=rate_hz))
    state = driver.read_state()
    plan = plan_grasp(T_world_grasp, scene, destination, plan_params, arm.ee_pose(state.q_rad))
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
