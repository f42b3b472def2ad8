"""The grasp executive: a state machine that drives the controller through a plan's way-points.

Between way-points the end-effector target follows ``robot.planner.interpolate_pose`` with a quintic
smooth step as timing law (our choice: zero velocity and acceleration at both ends) whose duration
comes from a linear and an angular speed limit. ``GraspExecutive.step`` once per control tick; the
class docstring gives the phases' rules, the free-orientation lift and the joint-space escape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.planner import Phase, Waypoint, interpolate_pose, pose_error
from robot.tasks import smooth_step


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
    best_effort_s: float = 2.0  # a way-point with ``accept_within_m`` not settled by then ends if that close
    # The timeouts above count only while the arm has stopped closing in: a motion phase ends short (the
    # lift) or fails (the others) once its timeout has passed *and* the distance to the way-point has not
    # shrunk by ``progress_m`` for ``stall_window_s`` (an arm slowed down, e.g. a starved control loop on a
    # busy machine, is still on its way); ``max_overrun_s`` after the interpolation it ends regardless.
    progress_m: float = 0.002
    progress_rad: float = 0.02  # orientation (a way-point) or largest joint error (the return home)
    stall_window_s: float = 1.0
    max_overrun_s: float = 20.0
    # Lift with the orientation free once the cloth is off the bin (choice, see GraspExecutive): the
    # end-effector task's orientation rows fade out between these rises of the target above the grasp
    # (bins are at most 0.30 m deep), and back in over ``orientation_return_s`` at the transfer's start.
    lift_free_orientation_from_m: float = 0.05
    lift_free_orientation_width_m: float = 0.20
    orientation_return_s: float = 1.0
    # Joint-space escape (ours, see GraspExecutive): after a motion phase that failed, return to the home
    # posture along a straight line in joint space, then end failed. Needs ``q_home_rad`` and ``q_rad``.
    return_home: bool = True
    # After the plan's last way-point, back to the home posture the same way (then done): the next grasp's
    # reach check and execution start from home, not from wherever the last one left the arm (ours).
    home_after_done: bool = False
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
    way-point (its own ``position_tolerance_m`` where it has one: the approach's is tighter, since the
    gripper closes where it ends; one with ``accept_within_m`` also ends that close once
    ``best_effort_s`` have passed after its interpolation: the approach's fallback, the release over a
    bin); gripper phases after ``gripper_time_s``. The timeouts below apply once the arm has stopped
    closing in on the way-point (``ExecutiveParams.progress_m`` / ``stall_window_s``): a slow arm is not
    a stuck one. A motion phase that does not settle within
    ``settle_timeout_s`` after its interpolation ends fails the execution (``Phase.FAILED``), holding
    the current target; except the lift (and the washer's pull), which ends ``lift_timeout_s`` after its
    interpolation wherever the arm got (a grasp high on a pile asks for more than the arm reaches above the shoulder; the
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
    With ``home_after_done`` the same joint-space return follows the plan's last way-point too (message
    ``"cycle done; returning home ..."``), and the execution then ends ``done``.
    """

    def __init__(self, plan: list[Waypoint], params: ExecutiveParams | None = None,
                 q_home_rad: np.ndarray | None = None):
        self.plan = plan
        self.params = params or ExecutiveParams()
        self.q_home_rad = None if q_home_rad is None else np.asarray(q_home_rad, float).copy()
        self._q_start: np.ndarray | None = None
        self._failure_message = ""
        self._home_then_done = False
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
        self._progress_dp, self._progress_dr, self._progress_s = dp, dr, now_s
        self.history.append(PhaseRecord(wp.phase, now_s))

    def _stalled(self, now_s: float, t: float, dp: float, timeout_s: float) -> bool:
        """Past ``timeout_s`` after the interpolation and no progress for ``stall_window_s`` (or past
        ``max_overrun_s``): see ``ExecutiveParams``."""
        p = self.params
        over = t - self._duration_s
        return over >= p.max_overrun_s or (over >= timeout_s and now_s - self._progress_s >= p.stall_window_s)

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
            dp_now, dr_now = pose_error(T_world_ee, wp.T_world_ee)
            if dp_now <= self._progress_dp - p.progress_m or dr_now <= self._progress_dr - p.progress_rad:
                self._progress_dp, self._progress_dr = min(dp_now, self._progress_dp), min(dr_now, self._progress_dr)
                self._progress_s = now_s
            if t >= self._duration_s:
                dp, dr = pose_error(T_world_ee, wp.T_world_ee)
                free = self.orientation_activation < 1.0
                tol = p.position_tolerance_m if wp.position_tolerance_m is None else wp.position_tolerance_m
                if t >= self._duration_s + p.best_effort_s and wp.accept_within_m is not None:
                    tol = max(tol, wp.accept_within_m)
                done = dp <= tol and (free or dr <= p.orientation_tolerance_rad)
                if not done and wp.phase in (Phase.LIFT, Phase.PULL) and self._stalled(now_s, t, dp, p.lift_timeout_s):
                    done = True   # best effort: lift as high as the arm reaches, then go on (reported)
                    self.lift_shortfall_m = dp
                if not done and self._stalled(now_s, t, dp, p.settle_timeout_s):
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
            if (self.index + 1 >= len(self.plan) and p.home_after_done and self.q_home_rad is not None
                    and q_rad is not None):
                self._home_then_done = True
                return self._begin_return_home(now_s, T_world_ee, q_rad, "cycle done")
            self._begin(self.index + 1, now_s, T_world_ee)
            changed = True
            if self.finished:
                return ExecutiveCommand(self.phase, self._target.copy(), np.zeros(6), self._gripper_closed, True)
            msg = f"{wp.phase.value} ended {self.lift_shortfall_m:.2f} m short (out of reach)" if (
                wp.phase in (Phase.LIFT, Phase.PULL) and self.lift_shortfall_m > 0) else ""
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
        self._progress_dp, self._progress_dr, self._progress_s = np.inf, float(np.max(np.abs(self.q_home_rad - self._q_start))), now_s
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
        err = float(np.max(np.abs(self.q_home_rad - q_rad))) if q_rad is not None else np.inf
        if err <= self._progress_dr - p.progress_rad:
            self._progress_dr, self._progress_s = err, now_s
        if t >= self._duration_s:
            reached = err <= p.joint_tolerance_rad
            if reached or self._stalled(now_s, t, err, p.settle_timeout_s):
                rec = self.history[-1]
                rec.end_s = now_s
                rec.position_error_m = err   # here: the largest joint error, rad
                self.phase = Phase.DONE if self._home_then_done else Phase.FAILED
                self.history.append(PhaseRecord(self.phase, now_s, now_s))
                how = f"returned home in {t:.1f} s" if reached else f"home not reached ({err:.3f} rad)"
                return ExecutiveCommand(self.phase, self._target.copy(), np.zeros(6), False, True,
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

