"""Shells of the robot side: decode messages, call the cores, encode outputs.

Graph (what a ``pipeline.yaml`` wires)::

    driver/joint_states --> controller/joint_states        controller/command --> driver/command
                        \\-> executive/joint_states         executive/target (+ target_velocity) --> controller
                                                           executive/joint_target (return_home) --> controller
    <grasp selection>/grasps --> executive/grasps           executive/gripper --> driver/gripper
    /laundry/tf (T_world_camera) --> executive/tf

Velocity commands are ``sensor_msgs/msg/JointState`` (names + ``velocity``), stamped with the
stamp of the joint state they were computed from, so the driver's watchdog also catches a
controller that computes from stale states. Times on the bus are wall-clock nanoseconds.
"""

from __future__ import annotations

import json
import time

import numpy as np

from pipeline import msgs
from pipeline.node import Input, Operator, Output, Param
from robot.controller import ControllerParams, TaskPriorityController
from robot.driver import DriverParams, SimulatedArmDriver
from robot.executive import ExecutiveParams
from robot.executive import GraspExecutive as ExecutiveCore
from robot.outcomes import OutcomeTally, RetryExclusion
from robot.placements import SCENES, scene_with_bin, scene_with_washer
from robot.planner import DESTINATIONS, Phase, grasp_in_world, plan_grasp
from robot.model import ARM_NAMES, load_arm

ARM = Param(str, "baxter_left", "arm model", choices=ARM_NAMES)


def _reorder(msg_names, values, names) -> np.ndarray | None:
    """``values`` (named by ``msg_names``) in the order of ``names``; None if some are missing."""
    if len(values) != len(msg_names):
        return None
    if list(msg_names) == list(names):
        return np.asarray(values, dtype=float)
    index = {n: i for i, n in enumerate(msg_names)}
    if not all(n in index for n in names):
        return None
    return np.asarray([values[index[n]] for n in names], dtype=float)


def _ordered(msg, names) -> np.ndarray | None:
    """Positions (or None) of a JointState in the arm's joint order."""
    return _reorder(msg.name, msg.position, names)


def _replaced(outcome) -> bool:
    """The world's outcome says a cloth was taken away and another configuration hung in (the washer world's
    ``returned``): the scene is a new one."""
    try:
        return bool(json.loads(outcome.detail).get("returned")) and json.loads(outcome.detail).get("scene") == "washer"
    except (ValueError, AttributeError):
        return False


def _twist(v: np.ndarray, stamp_ns: int, frame_id: str):
    V = msgs.msg_class("geometry_msgs/msg/Vector3")
    return msgs.make("geometry_msgs/msg/TwistStamped", header=msgs.header(stamp_ns, frame_id),
                     twist=msgs.make("geometry_msgs/msg/Twist", linear=V(x=float(v[0]), y=float(v[1]), z=float(v[2])),
                                     angular=V(x=float(v[3]), y=float(v[4]), z=float(v[5]))))


class Driver(Operator):
    """Simulated arm driver (``robot.driver.SimulatedArmDriver``): integrates velocity commands at
    ``rate_hz``, clamps them to the model's limits, stops when commands are older than
    ``command_timeout_s``, publishes the joint state and the end effector's pose every tick."""

    inputs = {"command": Input("sensor_msgs/msg/JointState", queue=1, policy="latest", doc="joint velocities"),
              "gripper": Input("std_msgs/msg/Bool", queue=1, policy="latest", doc="true = closed")}
    outputs = {"joint_states": Output("sensor_msgs/msg/JointState", reliable=False),
               "ee_pose": Output("geometry_msgs/msg/PoseStamped", "the end effector's (gripper's) pose in frame "
                                 "world, from the joint states of the same tick", reliable=False),
               "gripper_state": Output("std_msgs/msg/Bool", reliable=False)}
    params = {"arm": ARM,
              "rate_hz": Param(float, 100.0, "integration and publish rate", unit="Hz"),
              "command_timeout_s": Param(float, 0.2, "zero velocity when the newest command is older", unit="s")}

    def setup(self):
        self.arm = load_arm(self.params.arm)
        self.core = SimulatedArmDriver(self.arm, params=DriverParams(self.params.rate_hz, self.params.command_timeout_s),
                                       start_s=msgs.now_ns() * 1e-9)
        self.add_timer(1.0 / self.params.rate_hz, self.tick)
        self.set_status("starting", "no command yet")

    def on_input(self, name, msg, meta):
        if name == "gripper":
            self.core.command_gripper(bool(msg.data))
            return
        qdot = _reorder(msg.name, msg.velocity, self.arm.joint_names)
        if qdot is None:
            self.set_status("bad_command", f"command names {list(msg.name)} do not cover the arm's joints")
            return
        stamp_ns = msgs.stamp_ns(msg.header) or msgs.now_ns()
        self.core.command_velocity(qdot, stamp_ns * 1e-9)

    def tick(self):
        now_ns = msgs.now_ns()
        state = self.core.step(now_ns * 1e-9)
        self.publish("joint_states", msgs.joint_state(state.names, state.q_rad, state.qdot_rad_s, now_ns))
        self.publish("ee_pose", msgs.make("geometry_msgs/msg/PoseStamped", header=msgs.header(now_ns, "world"),
                                          pose=msgs.pose(self.arm.ee_pose(state.q_rad))))
        self.publish("gripper_state", msgs.make("std_msgs/msg/Bool", data=state.gripper_closed))
        if state.stopped_by_watchdog:
            self.set_status("stopped", f"no command for {state.command_age_s:.2f} s")
        else:
            self.set_status("ok")


class Controller(Operator):
    """Task-priority controller (``robot.controller``, paper 001 eqs. 3-4): on every joint state,
    one tick towards the newest end-effector target; publishes joint velocities and task errors.

    Joint mode (the executive's ``return_home``): while the newest ``joint_target`` is stamped later
    than the newest ``target``, the controller tracks it (joint limits > joint target,
    ``TaskPriorityController.set_joint_target``); the next ``target`` switches back. Whichever
    command came last wins, so the executive needs no mode message."""

    inputs = {"joint_states": Input("sensor_msgs/msg/JointState", queue=1, policy="latest"),
              "target": Input("geometry_msgs/msg/PoseStamped", queue=1, policy="latest",
                              doc="end-effector target in world"),
              "target_velocity": Input("geometry_msgs/msg/TwistStamped", queue=1, policy="latest",
                                       doc="feed-forward, used when its stamp equals the target's"),
              "orientation_activation": Input("std_msgs/msg/Float64", queue=1, policy="latest",
                                              doc="activation of the target's orientation (1 = pose, 0 = "
                                                  "position only; 1 until received)"),
              "joint_target": Input("sensor_msgs/msg/JointState", queue=1, policy="latest",
                                    doc="joint-space target (position, velocity feed-forward); tracked in place "
                                        "of the pose while it is newer than the newest target")}
    outputs = {"command": Output("sensor_msgs/msg/JointState", doc="joint velocities", reliable=False),
               "task_errors": Output("std_msgs/msg/Float64MultiArray",
                                     doc="activation-weighted error norm per task, labels in layout", reliable=False)}
    params = {"arm": ARM,
              "form": Param(str, "pinv", "pinv (iCAT) or qp (sequential QPs)", choices=("pinv", "qp")),
              "qp_solver": Param(str, "osqp", "qpsolvers backend for the qp form"),
              "dt_s": Param(float, 0.01, "control period (the driver's joint-state period)", unit="s")}

    def setup(self):
        self.arm = load_arm(self.params.arm)
        self.core = TaskPriorityController(self.arm, ControllerParams(dt_s=self.params.dt_s, form=self.params.form,
                                                                      qp_solver=self.params.qp_solver))
        self.target = None
        self.target_stamp = None
        self.velocity = (None, np.zeros(6))
        self.joint_target = None  # (stamp_ns, q, qdot)
        self.set_status("starting", "no target yet")

    def on_input(self, name, msg, meta):
        if name == "target":
            if msg.header.frame_id not in ("", "world"):
                self.set_status("bad_frame", f"target in {msg.header.frame_id!r}, expected 'world'")
                return
            self.target = msgs.pose_matrix(msg.pose)
            self.target_stamp = msgs.stamp_ns(msg.header)
            return
        if name == "orientation_activation":
            self.core.ee.set_orientation_activation(msg.data)
            return
        if name == "joint_target":
            qt = _ordered(msg, self.arm.joint_names)
            if qt is None:
                self.set_status("bad_joint_target", "joint target names do not match the arm")
                return
            v = _reorder(msg.name, msg.velocity, self.arm.joint_names) if len(msg.velocity) else None
            self.joint_target = (msgs.stamp_ns(msg.header), qt, v)
            return
        if name == "target_velocity":
            t, r = msg.twist.linear, msg.twist.angular
            self.velocity = (msgs.stamp_ns(msg.header), np.array([t.x, t.y, t.z, r.x, r.y, r.z]))
            return
        q = _ordered(msg, self.arm.joint_names)
        if q is None:
            self.set_status("bad_joint_states", "joint names do not match the arm")
            return
        if self.target is None:  # hold still until told where to go
            self.core.ee.set_target(self.arm.ee_pose(q))
            self.target = self.core.ee.target
        v = self.velocity[1] if self.velocity[0] is not None and self.velocity[0] == self.target_stamp else None
        self.core.ee.set_target(self.target, v)
        jt = self.joint_target
        if jt is not None and (self.target_stamp is None or jt[0] > self.target_stamp):
            self.core.set_joint_target(jt[1], jt[2])
        else:
            self.core.clear_joint_target()
        res = self.core.update(q)
        stamp = msgs.stamp_ns(msg.header) or msgs.now_ns()
        self.publish("command", msgs.joint_state(self.arm.joint_names, q, res.qdot_rad_s, stamp))
        labels = ",".join(res.task_errors)
        dim = msgs.make("std_msgs/msg/MultiArrayDimension", label=labels, size=len(res.task_errors),
                        stride=len(res.task_errors))
        self.publish("task_errors", msgs.make("std_msgs/msg/Float64MultiArray",
                                              layout=msgs.make("std_msgs/msg/MultiArrayLayout", dim=[dim], data_offset=0),
                                              data=np.array(list(res.task_errors.values()), dtype=np.float64)))
        where = (f"joint target {np.max(np.abs(self.core.joint_target.error)):.3f} rad" if self.core.joint_mode
                 else f"ee {self.core.ee.position_error_m * 1e3:.1f} mm")
        self.set_status("ok" if res.solver_ok else "solver_failed", f"{where}, {res.solve_time_s * 1e3:.2f} ms")


class GraspExecutive(Operator):
    """Grasp execution (``robot.planner``, ``robot.executive``, paper 001 Fig. 5 / 8): takes the best grasp of the newest
    PoseArray, maps it to world through ``T_world_camera`` (from tf) when it is in ``camera``, and
    drives the controller's target and the gripper through pre-grasp, approach, close, lift,
    transfer, release, retreat; reports every phase. Then waits for a grasp whose stamp (camera
    acquisition time) is later than the end of that execution: grasps seen while the arm was in
    the way, or of the cloth before it was moved, are dropped.

    Closing the loop (paper 001, sec. VI-A): with ``outcome`` wired to the simulated world's
    ``grasp_outcome`` (``sim.world_node:SimWorld``), every measured outcome (held / dropped / missed /
    low_lift) is tallied per cloth type (``robot.outcomes.OutcomeTally``); the success rate per cloth
    (held / grasps) is logged and published on ``stats`` (Status, code ``bin_picking``, detail JSON
    ``{cloth: {grasps, held, dropped, missed, low_lift, success_rate}}``). Where tf carries ``world ->
    bin`` (the simulated world publishes it), releases over the bin go above that bin instead of the
    arm's fixed placement (``robot.placements.scene_with_bin``).

    Not the same failure twice (ours, beyond the paper, ``robot.outcomes.RetryExclusion``): after a
    grasp that missed or could not be executed, the best-ranked pose farther than
    ``retry_exclusion_m`` from every such failure since the cloth last moved (at the washer also when the
    outcome says the world hung another configuration in, ``returned``: every grasp, with ``rehang:
    every_grasp``). When every offered pose is that close, none is executed: ``phase`` says ``excluded``
    and the next frame is waited for; after ``retry_patience_frames`` such frames in a row the cloth is
    nudged (``phase`` code ``nudge``: a grasp at the best pose turned a quarter turn, then moved across /
    along it), at most ``max_nudges`` times on the unchanged scene, then it waits.

    Washer recovery (paper 001 sec. IV with the arm, ``destination: basket``): grasps are the washer
    node's recovery poses; where tf carries ``world -> washer_door`` (and ``world -> basket``), the pull
    goes along that door's axis and the release over that basket (``robot.placements.scene_with_washer``).

    Reach check (``reach_check`` > 0): before executing, the best-ranked poses (in the order the
    retry exclusion leaves them, at most ``reach_check`` of them) are tried in a closed loop without any
    bus (``robot.closed_loop.execute_in_sim`` up to the approach, from the current joint positions, the
    same controller and executive): the first one the arm gets the gripper to is executed; each one
    out of reach is said so on ``phase`` (code ``skipped``) and kept out of the next choices like a
    failed execution; when none of them is reachable the frame is left and the next one waited for.
    At the washer (``destination: basket``) the check runs through the pull: of the two twins the first whose
    pull ends within ``pull_short_m`` of its way-point is executed (else the one whose pull ends nearer): a
    twin that reaches the grasp can turn the wrist toward its limit and end the pull 0.07-0.13 m short.
    After ``give_up_after`` poses in a row out of reach (0 = never) the scene is given up: ``phase`` says
    ``unreachable`` (the washer world then hangs the next configuration in, as the person running the
    experiment would), the failures are forgotten and the next frame waited for.

    Driver lost: joint states whose publisher's sequence number starts again (the driver died and was
    restarted), or whose stamps jump by more than ``driver_gap_s`` (5 s: the gap between two received
    states also holds this node's own pauses, e.g. a reach check of several poses, 1.1 s measured), end
    the execution in progress at once:
    phase ``failed`` with ``driver lost in <phase> ...``, gripper open (the cloth stays where it is), and
    the executive waits for a grasp from a frame after that, as after any execution.

    Joint-space escape (ours): a way-point not reached sends the arm home in joint space first (phase
    ``return_home`` on ``phase``, its targets on ``joint_target``, ``robot.executive.GraspExecutive``), then
    the execution ends ``failed`` and the next grasp starts from home (``return_home: false`` turns it off)."""

    inputs = {"grasps": Input("geometry_msgs/msg/PoseArray", queue=1, policy="latest", doc="ranked best first"),
              "tf": Input("tf2_msgs/msg/TFMessage", queue=4, policy="latest", doc="world -> camera (and bin)"),
              "joint_states": Input("sensor_msgs/msg/JointState", queue=1, policy="latest"),
              "outcome": Input("laundry_msgs/msg/Status", queue=8, policy="block",
                               doc="measured grasp outcome (held / dropped / missed, detail JSON)")}
    outputs = {"target": Output("geometry_msgs/msg/PoseStamped", reliable=False),
               "target_velocity": Output("geometry_msgs/msg/TwistStamped", reliable=False),
               "orientation_activation": Output("std_msgs/msg/Float64", reliable=False,
                                                doc="1 = pose target, 0 = position only (the lift)"),
               "joint_target": Output("sensor_msgs/msg/JointState", reliable=False,
                                      doc="phase return_home: joint positions and velocities to track"),
               "gripper": Output("std_msgs/msg/Bool"),
               "phase": Output("laundry_msgs/msg/Status", doc="code = phase name; detail = progress"),
               "stats": Output("laundry_msgs/msg/Status", doc="success rate per cloth (detail JSON)")}
    params = {"arm": ARM,
              "destination": Param(str, "drum", "where the cloth goes", choices=DESTINATIONS),
              "camera_frame": Param(str, "camera", "frame id of camera-frame grasps"),
              "bin_frame": Param(str, "bin", "frame id of the bin in tf (release above it when present)"),
              "washer_frame": Param(str, "washer_door", "frame id of the washer's door in tf (pull along its axis)"),
              "basket_frame": Param(str, "basket", "frame id of the basket beside the washer in tf"),
              "reach_check": Param(int, 0, "check up to this many ranked poses for reach (closed loop without a "
                                   "bus, up to the approach) and execute the first reachable one; 0 = off"),
              "pull_short_m": Param(float, 0.02, "destination basket: the reach check runs through the pull and "
                                    "takes the twin whose pull ends within this of its way-point (else the one "
                                    "whose pull ends nearer)", unit="m"),
              "give_up_after": Param(int, 0, "poses found out of reach in a row (reach check) after which the "
                                     "scene is given up: phase unreachable, the failures forgotten (the washer "
                                     "world hangs the next configuration in); 0 = never"),
              "driver_gap_s": Param(float, 5.0, "joint-state stamps this far apart (or a new publisher): the "
                                    "driver was lost, the execution in progress ends", unit="s"),
              "linear_speed_m_s": Param(float, ExecutiveParams.linear_speed_m_s, "way-point speed limit", unit="m/s"),
              "retry_exclusion_m": Param(float, 0.03, "skip poses this close to a failed grasp of the unchanged scene",
                                         unit="m"),
              "retry_patience_frames": Param(int, 2, "frames in a row offering only excluded poses before a nudge"),
              "max_nudges": Param(int, 5, "nudges of the cloth on an unchanged scene before waiting for good"),
              "return_home": Param(bool, True, "after a way-point not reached, back to the home posture in joint "
                                               "space before the next grasp"),
              "home_after_cycle": Param(bool, False, "after every completed cycle too (phase return_home, "
                                        "'cycle done'): the next reach check and grasp start from home")}

    def setup(self):
        self.arm = load_arm(self.params.arm)
        self.scene = SCENES[self.params.arm]
        self.T_world_camera = None
        self.pending = None  # (stamp, T_world_grasp or (frame, T))
        self.last_grasp_stamp = None
        self.accept_after_ns = 0
        self.executive = None
        self.tally = OutcomeTally()
        self.retry = self._new_retry()
        self.out_of_reach_run = 0                # poses found out of reach since the last execution started
        self.current_xyz = None                  # world position of the grasp being executed
        self.last_js = None                      # (stamp ns, seq) of the newest joint state
        self.door = self.basket = None
        self.set_status(Phase.IDLE.value, "waiting for grasps")

    def on_input(self, name, msg, meta):
        if name == "tf":
            tfs = msgs.transforms(msg)
            T = tfs.get(("world", self.params.camera_frame))
            if T is not None:
                self.T_world_camera = T
            B = tfs.get(("world", self.params.bin_frame))
            if B is not None:
                self.scene = scene_with_bin(SCENES[self.params.arm], B)
            D = tfs.get(("world", self.params.washer_frame))
            if D is not None:
                self.scene = scene_with_washer(SCENES[self.params.arm], D, tfs.get(("world", self.params.basket_frame)))
            return
        if name == "outcome":
            self._count(msg)
            self.retry.outcome(msg.code, self.current_xyz)
            if _replaced(msg):       # the world hung another configuration in: no earlier failure applies
                self.retry = self._new_retry()
            return
        if name == "grasps":
            stamp = msgs.stamp_ns(msg.header)
            if msg.poses and stamp >= self.accept_after_ns and stamp != self.last_grasp_stamp:
                self.pending = (stamp, msg.header.frame_id, msgs.pose_matrices(msg))
            return
        q = _ordered(msg, self.arm.joint_names)
        if q is None:
            return
        now_ns = msgs.now_ns()
        T_ee = self.arm.ee_pose(q)
        self.q_now = q
        if self._driver_lost(msgs.stamp_ns(msg.header), meta.seq, now_ns, T_ee):
            return
        if (self.executive is None or self.executive.finished) and self.pending is not None:
            self._start(T_ee, now_ns)
        if self.executive is None or self.executive.finished:
            return
        cmd = self.executive.step(now_ns * 1e-9, T_ee, q)
        if cmd.q_target_rad is not None:   # return_home: the controller tracks this instead of the pose
            self.publish("joint_target", msgs.joint_state(self.arm.joint_names, cmd.q_target_rad,
                                                          cmd.qdot_target_rad_s, now_ns))
        else:
            self.publish("target", msgs.make("geometry_msgs/msg/PoseStamped", header=msgs.header(now_ns, "world"),
                                             pose=msgs.pose(cmd.T_world_target)))
            self.publish("target_velocity", _twist(cmd.velocity_world, now_ns, "world"))
        self.publish("orientation_activation", msgs.make("std_msgs/msg/Float64", data=float(cmd.orientation_activation)))
        self.publish("gripper", msgs.make("std_msgs/msg/Bool", data=cmd.gripper_closed))
        if cmd.phase_changed:
            if "not reached" in cmd.message or "short" in cmd.message:
                cmd.message += self._near_limits(q)
            if cmd.phase == Phase.CLOSE:
                # where the gripper closes, in the grasp's frame (x sliding, z approach), mm
                G = next(w.T_world_ee for w in self.executive.plan if w.phase == Phase.CLOSE)
                d = G[:3, :3].T @ (T_ee[:3, 3] - G[:3, 3])
                cmd.message = f"at ({d[0] * 1e3:+.1f}, {d[1] * 1e3:+.1f}, {d[2] * 1e3:+.1f}) mm from the grasp pose"
            self.publish("phase", msgs.status(cmd.phase.value, cmd.message, now_ns, "world"))
            self.log.info("phase %s %s", cmd.phase.value, cmd.message)
            self.set_status(cmd.phase.value, cmd.message)
        if self.executive.finished:
            if cmd.phase == Phase.FAILED and cmd.gripper_closed:
                # abandoned while holding (a way-point out of reach): let go here rather than hold the
                # cloth until the next grasp; the world sees the release and the cloth falls
                self.publish("gripper", msgs.make("std_msgs/msg/Bool", data=False))
            if cmd.phase == Phase.FAILED and self.current_xyz is not None:
                self.retry.not_executed(self.current_xyz)
            self.accept_after_ns = now_ns
            self.pending = None

    def _new_retry(self) -> RetryExclusion:
        """The failures of a new scene (none yet)."""
        return RetryExclusion(self.params.retry_exclusion_m, self.params.retry_patience_frames,
                              self.params.max_nudges)

    def _driver_lost(self, stamp_ns, seq, now_ns, T_ee) -> bool:
        """True (and the execution in progress ended, gripper open, the arm told to stay at ``T_ee``)
        when this joint state comes after a gap of more than ``driver_gap_s`` or from a new publisher
        (class docstring)."""
        prev, self.last_js = self.last_js, (stamp_ns, seq)
        if prev is None or self.executive is None or self.executive.finished:
            return False
        gap_s = (stamp_ns - prev[0]) * 1e-9 if stamp_ns and prev[0] else 0.0
        restarted = seq is not None and prev[1] is not None and seq < prev[1]
        if gap_s <= self.params.driver_gap_s and not restarted:
            return False
        phase = self.executive.phase.value
        why = "a new driver" if restarted else f"no joint state for {gap_s:.1f} s"
        msg = f"driver lost in {phase} ({why}); gripper opened, the cloth stays where it is"
        self.executive.phase = Phase.FAILED
        self.publish("gripper", msgs.make("std_msgs/msg/Bool", data=False))
        self.publish("target", msgs.make("geometry_msgs/msg/PoseStamped", header=msgs.header(now_ns, "world"),
                                         pose=msgs.pose(T_ee)))
        self.publish("phase", msgs.status(Phase.FAILED.value, msg, now_ns, "world"))
        self.log.warning("phase failed: %s", msg)
        self.set_status("driver_lost", msg)
        self.accept_after_ns = now_ns
        self.pending = None
        return True

    def _first_reachable(self, Ts, T_ee, now_ns):
        """(pose, the twin of it to execute) of the first of the ranked poses ``Ts`` (those the retry exclusion
        left, or a nudge) the
        arm reaches (class docstring), or None. Each pose is tried as the twin nearer in orientation
        first, then as the other (``robot.planner.nearest_symmetric_grasp``): the nearer one can ask the
        wrist's last joint to pass its limit where the other turns it back (measured on washer recovery
        poses, sliding axis near vertical: 10 of 40 reached as the nearer twin, 38 of 40 either way)."""
        from robot.closed_loop import execute_in_sim
        from robot.planner import nearest_symmetric_grasp

        order = Ts[:self.params.reach_check]
        params = ExecutiveParams(linear_speed_m_s=self.params.linear_speed_m_s, return_home=False)
        pull = self.params.destination == "basket"     # the washer: the pull out of the door is checked too
        for T in order:
            rank = next(k for k, U in enumerate(Ts) if U is T)
            near = nearest_symmetric_grasp(T, T_ee)
            other = near.copy()
            other[:3, :2] *= -1.0
            best = None                                  # (pull shortfall m, twin) of a twin that reaches
            for cand in (near, other):
                r = execute_in_sim(self.arm, cand, self.scene, self.params.destination, q0_rad=self.q_now,
                                   max_time_s=30.0, until=Phase.PULL if pull else Phase.APPROACH,
                                   executive_params=params, choose_twin=False)
                if not r.success:
                    continue
                short = next((h.position_error_m or 0.0 for h in r.history if h.phase == Phase.PULL), 0.0)
                if short <= self.params.pull_short_m:
                    return T, cand
                if best is None or short < best[0]:
                    best = (short, cand)
            if best is not None:
                self.log.info("grasp pose %d of %d: the pull ends %.2f m short either way", rank + 1, len(Ts), best[0])
                return T, best[1]
            msg = f"grasp pose {rank + 1} of {len(Ts)} out of reach ({r.message})"
            self.log.info("%s", msg)
            self.publish("phase", msgs.status("skipped", msg, now_ns, "world"))
            self.retry.not_executed(T[:3, 3].copy())
            self.out_of_reach_run += 1
        self.accept_after_ns = now_ns
        if self.params.give_up_after > 0 and self.out_of_reach_run >= self.params.give_up_after:
            msg = f"{self.out_of_reach_run} poses in a row out of reach: the scene is given up"
            self.log.warning("%s", msg)
            self.publish("phase", msgs.status("unreachable", msg, now_ns, "world"))
            self.set_status("unreachable", msg)
            self.out_of_reach_run = 0
            self.retry = self._new_retry()     # the next scene is another one
            return None
        self.set_status("unreachable", f"none of the best {len(order)} poses is in reach; waiting for the next frame")
        return None

    def _all_excluded(self, Ts, now_ns) -> None:
        """Every offered pose lies within ``retry_exclusion_m`` of a failure since the cloth last moved:
        none is executed (``robot.outcomes.RetryExclusion``); said on ``phase`` (code ``excluded``), and the
        next frame waited for."""
        r = self.retry
        near = min(min(float(np.linalg.norm(T[:3, 3] - f)) for f in r.failed_xyz) for T in Ts)
        if r.nudges >= r.max_nudges:
            msg = (f"all {len(Ts)} poses within {100 * r.exclusion_m:.0f} cm of the {len(r.failed_xyz)} failures of "
                   f"the unchanged scene (nearest {100 * near:.1f} cm) and {r.nudges} nudges made: waiting")
        else:
            msg = (f"all {len(Ts)} poses within {100 * r.exclusion_m:.0f} cm of the {len(r.failed_xyz)} failures of "
                   f"the unchanged scene (nearest {100 * near:.1f} cm): waiting for a fresh frame "
                   f"({r.excluded_frames} of {r.patience_frames} before a nudge)")
        self.publish("phase", msgs.status("excluded", msg, now_ns, "world"))
        self.log.info("%s", msg)
        self.set_status("excluded", msg)
        self.accept_after_ns = now_ns

    def _near_limits(self, q, band_rad: float = 0.25) -> str:
        """Joints within ``band_rad`` of a limit (the joint-limit task's margin + transition, 0.05 + 0.2),
        as a suffix for the phase message: tells a joint-limit lock from a pose out of reach."""
        near = [f"{n} {v:+.2f}" for n, v, lo, hi in zip(self.arm.joint_names, q, self.arm.q_min_rad, self.arm.q_max_rad)
                if v - lo < band_rad or hi - v < band_rad]
        return f" [near a joint limit: {', '.join(near)}]" if near else ""

    def _count(self, msg):
        try:
            detail = json.loads(msg.detail)
        except ValueError:
            detail = {}
        self.tally.add(msg.code, detail)
        self.log.info("grasp %s: %s; success rate %s", detail.get("attempt", "?"), msg.code, self.tally.line())
        self.publish("stats", msgs.status("bin_picking", json.dumps(self.tally.table), msgs.now_ns(), "world"))

    def _start(self, T_ee, now_ns):
        stamp, frame, Ts = self.pending
        self.pending = None
        if frame == self.params.camera_frame:
            if self.T_world_camera is None:
                self.set_status("no_tf", f"no world -> {frame} transform yet")
                self.pending = (stamp, frame, Ts)
                return
            Ts = [grasp_in_world(T, self.T_world_camera) for T in Ts]
        elif frame not in ("world", ""):
            self.set_status("bad_frame", f"grasps in {frame!r}")
            return
        T_plan, T_ee_twin = None, T_ee      # the pose as checked (its twin already chosen), or the planner's choice
        allowed = self.retry.order(Ts)
        what = ""
        if not allowed:     # every pose near a failure of the unchanged scene: never the same grasp again
            nudge = self.retry.nudge(Ts)
            if nudge is None:
                self._all_excluded(Ts, now_ns)
                return
            allowed, what = [nudge[0]], nudge[1]
            self.publish("phase", msgs.status("nudge", what, now_ns, "world"))
            self.log.info("%s", what)
        if self.params.reach_check > 0:
            found = self._first_reachable(allowed, T_ee, now_ns)
            self.last_js = None     # the check's pause is not the driver's
            if found is None:
                return
            T, T_plan = found
            T_ee_twin = None
            self.out_of_reach_run = 0
        else:
            T = allowed[0]
        rank = next((k for k, U in enumerate(Ts) if U is T), -1)
        self.current_xyz = T[:3, 3].copy()
        self.log.info("grasp pose %s of %d: world (%.3f, %.3f, %.3f) m, approach (%.2f, %.2f, %.2f), "
                      "sliding (%.2f, %.2f, %.2f)", rank + 1 if rank >= 0 else "nudge", len(Ts),
                      *T[:3, 3], *T[:3, 2], *T[:3, 0])
        self.last_grasp_stamp = stamp
        self.executive = ExecutiveCore(plan_grasp(T if T_plan is None else T_plan, self.scene, self.params.destination,
                                                  T_world_ee=T_ee_twin),
                                       ExecutiveParams(linear_speed_m_s=self.params.linear_speed_m_s,
                                                       return_home=self.params.return_home,
                                                       home_after_done=self.params.home_after_cycle),
                                       self.arm.q_home_rad)


class TargetCircle(Operator):
    """End-effector targets on a horizontal circle around the arm's home pose (a moving target for
    demonstrations and tests: the arm keeps moving while commands arrive)."""

    outputs = {"target": Output("geometry_msgs/msg/PoseStamped", reliable=False)}
    params = {"arm": ARM,
              "radius_m": Param(float, 0.05, "circle radius", unit="m"),
              "period_s": Param(float, 4.0, "time for one turn", unit="s"),
              "rate_hz": Param(float, 50.0, "publish rate", unit="Hz")}

    def setup(self):
        arm = load_arm(self.params.arm)
        self.home = arm.ee_pose(arm.q_home_rad)
        self.t0 = time.monotonic()
        self.add_timer(1.0 / self.params.rate_hz, self.tick)

    def tick(self):
        a = 2 * np.pi * (time.monotonic() - self.t0) / self.params.period_s
        T = self.home.copy()
        T[:2, 3] += self.params.radius_m * np.array([np.cos(a) - 1.0, np.sin(a)])
        stamp = msgs.now_ns()
        self.publish("target", msgs.make("geometry_msgs/msg/PoseStamped", header=msgs.header(stamp, "world"),
                                         pose=msgs.pose(T)))
