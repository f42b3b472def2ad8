"""Small operators that publish every type the monitor maps, with the keys and shapes the real
operators use (``camera/depth``, ``<ns>/tf``, ``wrinkles/grasps`` ...). For tests, the bench and
trying the viewer without the perception stack; the numbers are plausible, not meaningful.

The scene: a towel-like bump on a table 0.8 m below a camera that looks straight down.
"""

from __future__ import annotations

import json
import time

import numpy as np

from geometry.camera import back_project, pinhole

from .. import msgs
from ..node import Input, Operator, Output, Param

IMG = "sensor_msgs/msg/Image"
INFO = "sensor_msgs/msg/CameraInfo"
POSES = "geometry_msgs/msg/PoseArray"


def camera_pose(height_m: float = 0.8) -> np.ndarray:
    """T_world_camera of a camera ``height_m`` above the world origin looking down (optical z = -world z)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    T[:3, 3] = [0.0, 0.0, height_m]
    return T


def intrinsics(width: int, height: int) -> np.ndarray:
    return pinhole(width, height, 0.9 * width)


def scene_depth(width: int, height: int, t_s: float, height_m: float = 0.8) -> np.ndarray:
    """Depth (m) of a table with a moving bump; a NaN border column (no data)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    cx, cy = width * (0.5 + 0.2 * np.sin(t_s)), height * 0.5
    r2 = ((u - cx) ** 2 + (v - cy) ** 2) / (0.15 * width) ** 2
    d = (height_m - 0.08 * np.exp(-r2)).astype(np.float32)
    d[:, :2] = np.nan
    return d


def backproject(depth: np.ndarray, K: np.ndarray, stride: int = 4) -> np.ndarray:
    """float32 camera-frame points of every ``stride``-th valid pixel (``geometry.camera.back_project``)."""
    return back_project(depth, K, stride=stride).astype(np.float32)


def grasp_poses(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` poses at the nearest points (top of the bump), approach z = camera z, sliding x = camera x."""
    idx = np.argsort(points[:, 2])[: max(n * 20, 1)][:: 20][:n]
    T = np.tile(np.eye(4), (len(idx), 1, 1))
    T[:, :3, 3] = points[idx]
    return T


class FakeCamera(Operator):
    """Depth (32FC1), camera info and TF world->camera at ``rate_hz``."""

    outputs = {"depth": Output(IMG), "camera_info": Output(INFO),
               "tf": Output("tf2_msgs/msg/TFMessage", key="tf")}
    params = {"width": Param(int, 64, "image width", unit="px"), "height": Param(int, 48, "image height", unit="px"),
              "rate_hz": Param(float, 10.0, "frame rate", unit="Hz")}

    def setup(self):
        self.K = intrinsics(self.params.width, self.params.height)
        self.t0 = time.monotonic()
        self.add_timer(1.0 / self.params.rate_hz, self.tick)

    def tick(self):
        st = time.time_ns()
        w, h = self.params.width, self.params.height
        self.publish("tf", msgs.tf_message([("world", "camera", camera_pose(), st)]))
        self.publish("camera_info", msgs.camera_info(self.K, w, h, st, "camera"))
        self.publish("depth", msgs.depth_image(scene_depth(w, h, time.monotonic() - self.t0), st, "camera"))


class _DepthStage(Operator):
    inputs = {"depth": Input(IMG, queue=1, policy="latest"), "camera_info": Input(INFO, queue=1, policy="latest")}

    def setup(self):
        self.K = None

    def on_input(self, name, msg, meta):
        if name == "camera_info":
            self.K = msgs.intrinsics(msg)
            return
        if self.K is None:
            self.set_status("no_camera_info", "waiting for camera_info")
            return
        depth = msgs.depth_array(msg)
        self.process(depth, backproject(depth, self.K), meta.stamp_ns or time.time_ns())
        self.set_status("ok")


class FakeWrinkles(_DepthStage):
    """Grasps, cloud, entropy map and wrinkle splines from the depth, in the camera frame."""

    outputs = {"grasps": Output(POSES), "cloud": Output("sensor_msgs/msg/PointCloud2"),
               "entropy": Output(IMG), "splines": Output("visualization_msgs/msg/MarkerArray")}

    def process(self, depth, cloud, st):
        gy, gx = np.gradient(np.nan_to_num(depth, nan=float(np.nanmax(depth))))
        entropy = np.hypot(gx, gy).astype(np.float32)
        T = grasp_poses(cloud, 5)
        self.publish("cloud", msgs.point_cloud(cloud, st, "camera"))
        self.publish("entropy", msgs.depth_image(entropy, st, "camera"))
        self.publish("grasps", msgs.pose_array(T, st, "camera"))
        strip = cloud[np.argsort(cloud[:, 0])][:: max(1, len(cloud) // 12)]
        self.publish("splines", msgs.line_strips([strip], st, "camera"))


class FakeHems(_DepthStage):
    """Hem grasps, hem elements, a likelihood map and a cloth mask (mono8), in the camera frame."""

    outputs = {"grasps": Output(POSES), "elements": Output(POSES), "likelihood": Output(IMG),
               "mask": Output(IMG)}

    def process(self, depth, cloud, st):
        d = np.nan_to_num(depth, nan=float(np.nanmax(depth)))
        lik = np.clip((d.max() - d) / max(float(d.max() - d.min()), 1e-6), 0, 1).astype(np.float32)
        self.publish("likelihood", msgs.depth_image(lik, st, "camera"))
        self.publish("mask", msgs.mono8_image((lik > 0.3).astype(np.uint8), st, "camera"))
        self.publish("elements", msgs.pose_array(grasp_poses(cloud, 8), st, "camera"))
        self.publish("grasps", msgs.pose_array(grasp_poses(cloud, 3), st, "camera"))


class FakeDriver(Operator):
    """Joint states of a 7-joint arm (slow sinusoids) and controller task errors."""

    outputs = {"joint_states": Output("sensor_msgs/msg/JointState"),
               "task_errors": Output("std_msgs/msg/Float64MultiArray")}
    params = {"rate_hz": Param(float, 20.0, "publish rate", unit="Hz"),
              "joint_prefix": Param(str, "panda_joint", "joint names are prefix + 1..7")}

    def setup(self):
        self.names = [f"{self.params.joint_prefix}{i}" for i in range(1, 8)]
        self.t0 = time.monotonic()
        self.add_timer(1.0 / self.params.rate_hz, self.tick)

    def tick(self):
        t = time.monotonic() - self.t0
        q = 0.3 * np.sin(t + np.arange(7)) + np.array([0, -0.6, 0, -2.2, 0, 1.6, 0.785])
        self.publish("joint_states", msgs.joint_state(self.names, q, np.zeros(7), time.time_ns()))
        dim = msgs.make("std_msgs/msg/MultiArrayDimension", label="position_m,orientation_rad", size=2, stride=2)
        err = np.array([0.1 * np.exp(-0.2 * t), 0.2 * np.exp(-0.3 * t)])
        self.publish("task_errors", msgs.make("std_msgs/msg/Float64MultiArray",
                                              layout=msgs.make("std_msgs/msg/MultiArrayLayout", dim=[dim]), data=err))


class ImageRelay(Operator):
    """Passes images on unchanged (a stand-in for a perception stage in the bench)."""

    inputs = {"image": Input(IMG, queue=4, policy="block")}
    outputs = {"image": Output(IMG)}

    def on_input(self, name, msg, meta):
        self.publish("image", msg)


class RateSink(Operator):
    """Counts received messages; every ``report_s`` appends {"t": wall s, "count": n, "latency_ms":
    median of now - header.stamp over the period} to ``path``."""

    inputs = {"image": Input(IMG, queue=4, policy="block")}
    params = {"path": Param(str, "", "JSON-lines file to append to"),
              "report_s": Param(float, 0.5, "report period", unit="s")}

    def setup(self):
        self.n = 0
        self.lat: list[float] = []
        self.f = open(self.params.path, "a", buffering=1) if self.params.path else None
        self.add_timer(self.params.report_s, self.report)

    def on_input(self, name, msg, meta):
        self.n += 1
        if meta.stamp_ns:
            self.lat.append((time.time_ns() - meta.stamp_ns) / 1e6)

    def report(self):
        lat = float(np.median(self.lat)) if self.lat else None
        self.lat = []
        if self.f:
            self.f.write(json.dumps({"t": time.time(), "count": self.n, "latency_ms": lat}) + "\n")

    def stop(self):
        self.report()
        if self.f:
            self.f.close()
