"""The simulated world as a graph node: ``SimWorld`` (operator ``sim.world_node:SimWorld``), the shell
around ``sim.world.World`` and ``sim.grasp_cycle.GraspCycle``.

Inputs: ``ee_pose`` (geometry_msgs/PoseStamped, the gripper's pose in the robot's world frame) and
``gripper`` (std_msgs/Bool, true = closed): the world needs no arm model. Outputs ``depth``,
``camera_info`` and ``tf`` exactly as ``operators.camera:Camera`` (in the default graph its node id is
``camera``, so every consumer and recording is unchanged), plus ``world_state`` (laundry_msgs/Status:
``ready`` / ``holding`` / ``simulating`` / ``settling`` / ``refilling`` (washer: the next cloth is hung in) /
``empty``) and ``grasp_outcome``
(laundry_msgs/Status, code ``held``, ``dropped``, ``missed`` or ``low_lift``: still in the gripper but
the arm rose less than ``min_lift_m``; detail = JSON with the cloth, attempt number, pinched vertex
count, lift). The simulated world sits in the robot's world at ``sim.geometry.robot_from_sim(sim_origin_m,
sim_yaw_rad)``.

Physics runs slower than real time (a 20x32 cloth: ~1-3 s of wall time per simulated second on a
2-core machine). The world therefore does not pretend to be in lock-step with the arm: it timestamps every
end-effector pose (the driver's ``ee_pose``, robot world frame) while the gripper is closed and
replays that trajectory in simulated time on a worker thread (the gripper follows exactly the path
the end effector took, at the speed it took it, only later in wall time); on open it releases,
settles and renders. While it is busy it publishes no depth
frames, so the next frame (stamped after the settle) shows the new configuration: the executive, which
accepts only grasps from frames stamped after its last execution ended, waits for it with no extra
protocol. ``world_state`` says what the world is doing.

``scene: washer`` (paper 001 sec. IV with the arm, ``sim.world.build_washer_world``): the front-loader
of scene ``seed`` with the cloth hanging out of its door, the camera in front of it; tf carries
``world -> washer_door`` (the door's centre, x out of the front face) and ``world -> basket`` (the
basket's floor beside the machine, ``basket_m`` of the washer frame) instead of ``world -> bin``; the
outcome judges the pull out of the door (``sim.grasp_cycle``). ``has_cloth: false``: the machine alone.
``rehang``: the next configuration is hung in once the cloth no longer hangs out (``when_out``), or after
every grasp (``every_grasp``, the paper's protocol); and whenever the executive's ``phase`` says
``unreachable`` (it gave the configuration up: none of its poses in reach) while the world is ready.

Driver lost: while the gripper is closed, an ``ee_pose`` silence longer than ``driver_timeout_s`` (the
arm's driver died), or an ``ee_pose`` / ``gripper`` message from a new publisher (its sequence number
went back: the driver was restarted sooner), releases the cloth where the gripper last was
(``released_by: driver_lost`` in the outcome), before the new driver's pose is taken. After such a release
a ``gripper: closed`` is not a new grasp until the gripper has been seen open (the old driver, only
starved, still reports the gripper closed: that was counted as a second grasp, closed in mid-air,
``off_cloth``). The silence is 5 s (as the executive's ``driver_gap_s``): at load 17 on 2 cores, 2 s
released two held cloths of a 20-grasp run.
"""

from __future__ import annotations

import json
import queue
import threading
import time

import numpy as np

from pipeline import msgs
from pipeline.node import Input, Operator, Output, Param

from .geometry import robot_from_sim
from .grasp_cycle import GraspCycle
from .world import WorldParams, build_washer_world, build_world, washer_frames


class SimWorld(Operator):
    """The simulated world (see module docstring): depth camera over a bin of cloth whose gripper
    follows the arm; publishes frames, the world's state and each grasp's measured outcome."""

    inputs = {"ee_pose": Input("geometry_msgs/msg/PoseStamped", queue=8, policy="latest", optional=True,
                               doc="the gripper's pose in the robot's world frame (the arm driver's ee_pose)"),
              "gripper": Input("std_msgs/msg/Bool", queue=4, policy="latest", optional=True,
                               doc="gripper state, true = closed"),
              "executive_phase": Input("laundry_msgs/msg/Status", queue=16, policy="latest", optional=True,
                                       doc="washer: the executive's phase; code unreachable = it gave the "
                                           "configuration up, the next one is hung in")}
    outputs = {"depth": Output("sensor_msgs/msg/Image", "depth, 32FC1 metres, NaN = no data"),
               "camera_info": Output("sensor_msgs/msg/CameraInfo", "intrinsics of the depth image"),
               "tf": Output("tf2_msgs/msg/TFMessage", "world -> camera, world -> bin", key="tf"),
               "world_state": Output("laundry_msgs/msg/Status", "ready / holding / simulating / settling / refilling / empty"),
               "grasp_outcome": Output("laundry_msgs/msg/Status", "code held / dropped / missed / low_lift; detail JSON")}
    params = {
        "scene": Param(str, "bin", "bin (bin picking) or washer (the cloth hanging out of a front-loader's door)",
                       choices=("bin", "washer")),
        "has_cloth": Param(bool, True, "washer: a cloth hangs out of the door (false: the machine alone)"),
        "rehang": Param(str, "when_out", "washer: when the next configuration is hung in: when_out (the cloth no "
                        "longer hangs out of the door, e.g. pulled out) or every_grasp (after every grasp, held or "
                        "missed: paper 001 sec. VI-A)", choices=("when_out", "every_grasp")),
        "basket_m": Param(list, [0.40, -0.35], "washer: the basket's centre on the floor, (x in front of the "
                          "front face, y to the machine's left) of the washer frame", unit="m"),
        "driver_timeout_s": Param(float, 5.0, "gripper closed and no ee_pose for this long: the driver is "
                                  "lost, the cloth is released where it is", unit="s"),
        "cloth": Param(str, "hand_towel", "cloth(s) in the bin, comma-separated (hand_towel, bath_towel, shirt)"),
        "clothes": Param(int, 1, "number of clothes in the bin (the cloth list is cycled)"),
        "seed": Param(int, 0, "scene seed"),
        "drop_seed": Param(int, -1, "seed of how the second and further clothes are dropped in, and of the "
                                   "sensor noise (-1 = seed); vary it for independent runs on the same bin"),
        "profile": Param(str, "picoflexx", "camera profile"),
        "grid": Param(list, [], "cloth grid [nx, ny] (empty = the cloth's own)"),
        "rate_hz": Param(float, 5.0, "frame rate while the world is idle", unit="Hz"),
        "frame_id": Param(str, "camera", "frame of the depth image"),
        "cache_dir": Param(str, "", "folder keeping simulated scenes (empty = none)"),
        "sim_origin_m": Param(list, [0.0, 0.0, 0.0], "where the simulated world's origin lies in the robot's "
                              "world frame", unit="m"),
        "sim_yaw_rad": Param(float, 0.0, "the simulated world's turn about the vertical in the robot's world "
                             "(robot = Rz(yaw) sim + origin)", unit="rad"),
        "return_outside": Param(bool, True, "drop clothes that land outside the bin back in (bin picking); "
                                "false: they leave the bin (emptying a bin)"),
        "grip_force_n": Param(float, WorldParams.grip_force_n, "gripper closing force (slip threshold: "
                              "2 x pad_friction x this)", unit="N"),
        "pad_friction": Param(float, WorldParams.pad_friction, "friction coefficient fabric on the pads"),
        "min_lift_m": Param(float, WorldParams.min_lift_m, "lift above the close pose that makes a grasp held",
                            unit="m"),
        "sample_period_s": Param(float, 0.02, "end-effector trajectory sampling while closed", unit="s"),
        "touch_misses": Param(bool, True, "a missed grasp's fingers touch (and move) the cloth: the gripper's "
                              "collision body (sim.world.World.touch); false: a miss leaves the scene as it was"),
    }

    def setup(self):
        p = self.params
        self.set_status("starting", "simulating the scene")
        names = [c.strip() for c in p.cloth.split(",") if c.strip()]
        cloths = [names[i % len(names)] for i in range(max(1, p.clothes))]
        wp = WorldParams(grip_force_n=p.grip_force_n, pad_friction=p.pad_friction, min_lift_m=p.min_lift_m)
        drop_seed = None if p.drop_seed < 0 else p.drop_seed
        if p.scene == "washer":
            self.world, T_wc, self.K, self.profile = build_washer_world(
                cloths[0], p.seed, p.profile, p.grid or None, p.cache_dir or None, wp, self.log, drop_seed,
                p.has_cloth, p.basket_m, p.rehang == "every_grasp")
        else:
            self.world, T_wc, self.K, self.profile = build_world(cloths, p.seed, p.profile, p.grid or None,
                                                                 p.cache_dir or None, wp, self.log, drop_seed)
        self.T_robot_sim = robot_from_sim(p.sim_origin_m, p.sim_yaw_rad)
        self.T_sim_robot = np.linalg.inv(self.T_robot_sim)
        self.T_wc_sim = T_wc
        self.T_wc = self.T_robot_sim @ T_wc
        if p.scene == "washer":
            D, B = washer_frames(self.world.scene, p.basket_m)
            self.frames = [("washer_door", self.T_robot_sim @ D), ("basket", self.T_robot_sim @ B)]
        else:   # bin frame: centre of the inner bottom face
            self.frames = [("bin", self.T_robot_sim @ self.world.scene.T_world_object)]
        self.last_ee_s = None          # wall time of the newest ee_pose
        self.last_seq: dict = {}       # input name -> the newest message's publisher sequence number
        self.rng = np.random.default_rng([p.seed, max(p.drop_seed, 0), 11])   # sensor noise, drops
        self.jobs: queue.Queue = queue.Queue()
        self.results: queue.Queue = queue.Queue()
        self.closed = False
        self.await_open = False       # after a driver-lost release: a closed gripper is not a new grasp yet
        self.last_sample_s = -1.0
        self.attempt = 0
        self.rehung = 0               # washer: configurations given up by the executive (unreachable)
        self.T_ee = None              # the gripper's pose, robot world frame (last ee_pose)
        self.state = "ready"
        self.frame = self.world.render(self.profile, self.T_wc_sim, self.rng)
        self.frame_index = 0
        self.published_state = None
        self.worker = threading.Thread(target=self._physics, daemon=True)
        self.worker.start()
        fractions = ", ".join(f"{self.world.specs[i].name} {self.world.bin_fraction(i):.2f}"
                              for i in range(len(self.world.specs)) if self.world.in_bin[i]) if p.scene == "bin" else ""
        if fractions:
            self.log.info("clothes in the bin, share of each over the bin's footprint: %s", fractions)
        self.set_status("ok", f"{int(self.world.in_bin.sum())} cloth(s) in the {p.scene}"
                        + (f" (over its footprint: {fractions})" if fractions else ""))
        self.add_timer(1.0 / p.rate_hz, self.tick)

    def _T_sim(self) -> np.ndarray:
        """The gripper's pose in the simulated world's frame."""
        return self.T_sim_robot @ self.T_ee

    def _new_driver(self, name, meta) -> bool:
        """This ``ee_pose`` / ``gripper`` message comes from a new publisher (its sequence number went back):
        the driver was restarted."""
        prev = self.last_seq.get(name)
        self.last_seq[name] = meta.seq
        return meta.seq is not None and prev is not None and meta.seq < prev

    def on_input(self, name, msg, meta):
        if name == "executive_phase":
            if (msg.code == "unreachable" and self.params.scene == "washer" and not self.closed
                    and self.state == "ready" and self.world.in_bin.any()):
                self.log.info("the executive gave the configuration up (%s): hanging the next one in", msg.detail)
                self.state = "refilling"
                self.rehung += 1
                self.jobs.put(("rehang", time.time(), None, None))
            return
        if self._new_driver(name, meta) and self.closed:
            self._release_lost()      # let go where the old driver left the gripper, before the new one's pose
        if name == "gripper":
            closed = bool(msg.data)
            if self.await_open:          # released as driver lost: the next grasp starts from open
                self.await_open = closed
                return
            if closed != self.closed and self.T_ee is not None:
                self.closed = closed
                stamp_s = time.time()
                if closed:
                    self.attempt += 1
                    self.state = "holding"
                    self.jobs.put(("close", stamp_s, self._T_sim(), self.attempt))
                else:
                    self.state = "simulating"
                    self.jobs.put(("open", stamp_s, self._T_sim(), None))
            return
        if self._driver_silent():    # the first pose of a restarted driver: let go where the old one left off
            self._release_lost()
        self.T_ee = msgs.pose_matrix(msg.pose)
        self.last_ee_s = time.time()
        stamp_s = (msgs.stamp_ns(msg.header) or msgs.now_ns()) * 1e-9
        if self.closed and stamp_s - self.last_sample_s >= self.params.sample_period_s:
            self.last_sample_s = stamp_s
            self.jobs.put(("move", stamp_s, self._T_sim(), None))

    def _physics(self):
        cycle, last_s = None, None
        while True:
            kind, stamp_s, T, attempt = self.jobs.get()
            if kind == "stop":
                return
            try:
                cycle, last_s = self._job(kind, stamp_s, T, attempt, cycle, last_s)
            except Exception:   # never leave the world "holding" for ever: log, let go, go on
                self.log.exception("physics failed on %s", kind)
                self.world.release()
                cycle = None
                self.results.put(("error", None, self.world.render(self.profile, self.T_wc_sim, self.rng)))

    def _job(self, kind, stamp_s, T, attempt, cycle, last_s):
        """One trajectory event on the physics thread; returns the (cycle, last stamp) carried on."""
        if kind == "rehang":
            self.world.rehang()
            self.results.put(("frame", None, self.world.render(self.profile, self.T_wc_sim, self.rng)))
            return None, last_s
        if kind == "close":
            cycle = GraspCycle(self.world, attempt, touch_misses=self.params.touch_misses)
            cycle.close(T)
            return cycle, stamp_s
        if cycle is None:
            return None, last_s
        cycle.move(T, max(1e-3, stamp_s - last_s))
        if kind == "open":
            self.results.put(("settling", None, None))
            rec = cycle.open(self.params.return_outside, self.rng, attempt or "gripper")
            if self.world.refill_pending:     # washer: the outcome first, then the next cloth is hung in
                self.results.put(("record", rec, None))
                self.world.refill()
                self.results.put(("frame", None, self.world.render(self.profile, self.T_wc_sim, self.rng)))
            else:
                self.results.put(("record", rec, self.world.render(self.profile, self.T_wc_sim, self.rng)))
            return None, stamp_s
        return cycle, stamp_s

    def _driver_silent(self) -> bool:
        return (self.closed and self.last_ee_s is not None
                and time.time() - self.last_ee_s > self.params.driver_timeout_s)

    def _release_lost(self):
        """The driver went silent (or a new one started) with the gripper closed: let go where the gripper
        last was."""
        self.log.warning("driver lost with the gripper closed (last ee_pose %.1f s ago): releasing the cloth",
                         time.time() - self.last_ee_s)
        self.closed = False
        self.await_open = True
        self.state = "simulating"
        self.jobs.put(("open", self.last_ee_s, self._T_sim(), "driver_lost"))

    def tick(self):
        if self._driver_silent():
            self._release_lost()
        while True:
            try:
                kind, rec, frame = self.results.get_nowait()
            except queue.Empty:
                break
            if kind == "settling":
                self.state = "settling"
                continue
            if kind in ("error", "frame"):
                self.frame, self.frame_index = frame, 0
                if self.state != "holding":
                    self.state = "ready" if self.world.in_bin.any() else "empty"
                continue
            if frame is None:             # the outcome; the next cloth is being hung in
                if self.state != "holding":
                    self.state = "refilling"
            else:
                self.frame = frame
                self.frame_index = 0
                if self.state != "holding":   # a new close may already be queued
                    self.state = "ready" if self.world.in_bin.any() else "empty"
            stamp = msgs.now_ns()
            self.publish("grasp_outcome", msgs.status(rec.outcome, rec.to_json(), stamp, "world"))
            self.log.info("grasp %d: %s (%s)", rec.attempt, rec.outcome, rec.to_json())
        stamp = msgs.now_ns()
        busy = self.state in ("holding", "simulating", "settling", "refilling") or not self.jobs.empty()
        if self.state != self.published_state or self.frame_index % 5 == 0:
            self.publish("world_state", msgs.status(self.state, json.dumps(
                {"in_bin": int(self.world.in_bin.sum()), "attempts": self.attempt, "rehung": self.rehung,
                 "sim_time_s": round(self.world.sim_time_s, 1), "physics_wall_s": round(self.world.wall_time_s, 1)}),
                stamp, "world"))
            self.published_state = self.state
            self.set_status(self.state, f"{int(self.world.in_bin.sum())} in bin, {self.attempt} grasps")
        if busy:   # no frames while the world is changing: the next one shows where the cloth settled
            self.frame_index += 1
            return
        if self.frame_index > 0:   # fresh sensor noise on every frame of the same scene
            self.frame = self.world.render(self.profile, self.T_wc_sim, self.rng)
        self.frame_index += 1
        H, W = self.frame.shape
        fid = self.params.frame_id
        self.publish("depth", msgs.depth_image(self.frame, stamp, fid))
        self.publish("camera_info", msgs.camera_info(self.K, W, H, stamp, fid))
        self.publish("tf", msgs.tf_message([("world", fid, self.T_wc, stamp)]
                                           + [("world", name, T, stamp) for name, T in self.frames]))

    def stop(self):
        self.jobs.put(("stop", 0.0, None, None))
