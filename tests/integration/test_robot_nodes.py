"""The robot shells over real Zenoh between real processes: driver, controller, grasp executive."""

from pathlib import Path

import numpy as np
import pytest

import robot

from pipeline import bus, msgs
from pipeline.testing import RunningGraph, wait_for
from robot.placements import SCENES
from robot.model import load_arm

GRAPH = Path(robot.__file__).parent / "graph.yaml"  # the shipped robot graph


def put(session, key, msg, typename):
    session.put(key, bytes(msgs.encode(msg, typename)), encoding=bus.encoding(typename))


def test_grasp_cycle_over_zenoh(tmp_path):
    """A camera-frame grasp plus tf in; the arm goes through pre-grasp, approach, close and lift."""
    arm = load_arm("baxter_left")
    scene = SCENES["baxter_left"]
    T_world_camera = np.eye(4)
    T_world_camera[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    T_world_camera[:3, 3] = np.asarray(scene.bin_center_m) + [0.0, 0.0, 0.8]
    T_camera_grasp = np.eye(4)
    T_camera_grasp[:3, 3] = [0.03, -0.02, 0.82]  # on the cloth, approach = camera z = down
    with RunningGraph(tmp_path, GRAPH) as run:
        s = run.session()
        with run.tap("laundry/executive/phase", "laundry_msgs/msg/Status") as phases, \
                run.tap("laundry/driver/joint_states", "sensor_msgs/msg/JointState") as states, \
                run.tap("laundry/driver/gripper_state", "std_msgs/msg/Bool") as gripper:
            states.next(timeout=30)
            seen = []

            def phase_reached(name):
                stamp = msgs.now_ns()
                put(s, "laundry/tf", msgs.tf_message([("world", "camera", T_world_camera, stamp)]),
                    "tf2_msgs/msg/TFMessage")
                put(s, "laundry/grasps/grasps", msgs.pose_array([T_camera_grasp], 1, "camera"),
                    "geometry_msgs/msg/PoseArray")
                seen.extend(m.code for _, m, _ in phases.drain())
                return name in seen

            wait_for(lambda: phase_reached("lift"), 60, interval=0.2, what="the lift phase")
            assert seen[:4] == ["pre_grasp", "approach", "close", "lift"], seen
            assert any(m.data for _, m, _ in gripper.drain()), "gripper closed"
            _, js, _ = states.drain()[-1]
            T_grasp = T_world_camera @ T_camera_grasp
            # during the lift the tool is above the grasp point, within the arm's limits
            q = np.asarray(js.position)
            assert arm.ee_pose(q)[2, 3] > T_grasp[2, 3]
            assert np.all((q >= arm.q_min_rad) & (q <= arm.q_max_rad))
        assert run.stop() == 0


def test_driver_watchdog_over_zenoh(tmp_path):
    """The driver alone: a command moves the arm, then it stops 0.2 s after commands stop."""
    g = """\
name: d
nodes:
  - id: driver
    operator: robot.nodes:Driver
    params: {arm: panda, rate_hz: 100}
    inputs: {command: /laundry/test/command}
"""
    arm = load_arm("panda")
    with RunningGraph(tmp_path, g) as run:
        s = run.session()
        with run.tap("laundry/driver/joint_states", "sensor_msgs/msg/JointState") as states:
            q0 = np.asarray(states.next(timeout=30)[1].position)

            def moving():
                put(s, "laundry/test/command", msgs.joint_state(arm.joint_names, q0, np.full(7, 0.1), msgs.now_ns()),
                    "sensor_msgs/msg/JointState")
                return any(np.any(np.asarray(m.velocity) != 0) for _, m, _ in states.drain())

            wait_for(moving, 30, interval=0.05, what="motion on command")
            import time

            time.sleep(0.6)
            states.drain()
            _, last, _ = states.next(timeout=5)
            assert np.all(np.asarray(last.velocity) == 0.0)
            assert np.linalg.norm(np.asarray(last.position) - q0) > 0.0
        assert run.stop() == 0


def test_shipped_robot_graph_validates():
    from pipeline import graph

    g = graph.load(GRAPH)
    assert {n.id for n in g.nodes} == {"driver", "controller", "executive"}
