"""Shell of the wrinkle-based grasp poses (paper 001 sec. III): decode, call ``core.detect_grasps``, encode.

``WrinkleGrasps``: inputs ``depth`` (Image 32FC1 metres or 16UC1 millimetres) and ``camera_info``;
outputs ``grasps`` (PoseArray, ranked best first, in the depth image's frame), ``cloud`` (the segmented
points), ``entropy`` (32FC1 entropy map, NaN outside the bin), ``splines`` (MarkerArray line strips).
Every field of ``core.WrinkleParams`` is a Param of the same name (units from the name's suffix).

``SyntheticBinCamera``: a source publishing one rendered synthetic bin scene (``synthetic.py``) as
``depth`` + ``camera_info`` at ``rate_hz``, for demos and shell tests until the simulator's camera lands.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline import msgs
from pipeline.node import Input, Operator, Output, Param

from .core import WrinkleParams, detect_grasps
from .entropy import EntropyParams
from .graph import GraphParams
from .poses import PoseParams
from .segmentation import SegmentationParams

_UNITS = (("_per_m", "1/m"), ("_rad", "rad"), ("_m", "m"), ("_fraction", "fraction"))
_STAGE = {f.name: cls.__name__ for cls in (SegmentationParams, EntropyParams, GraphParams, PoseParams)
          for f in dataclasses.fields(cls)}


def _params_from_core() -> dict[str, Param]:
    """One Param per core parameter: same name, default, type and unit; doc points at its stage."""
    out = {}
    for f in dataclasses.fields(WrinkleParams):
        default = f.default
        unit = next((u for suffix, u in _UNITS if f.name.endswith(suffix)), "")
        where = _STAGE.get(f.name, "WrinkleParams")
        if isinstance(default, tuple):
            out[f.name] = Param(list, [float(x) for x in default], f"see operators.wrinkles {where}", unit=unit)
        else:
            t = int if isinstance(default, int) and not isinstance(default, bool) else type(default)
            out[f.name] = Param(t, t(default), f"see operators.wrinkles {where}", unit=unit)
    return out


class WrinkleGrasps(Operator):
    """Wrinkle-based grasp poses (paper 001, sec. III) from a depth image of a laundry bin."""

    inputs = {"depth": Input("sensor_msgs/msg/Image", queue=1, policy="latest", doc="depth image"),
              "camera_info": Input("sensor_msgs/msg/CameraInfo", queue=1, policy="latest", doc="intrinsics")}
    outputs = {"grasps": Output("geometry_msgs/msg/PoseArray", "grasp poses, best first (x sliding, z approach)"),
               "cloud": Output("sensor_msgs/msg/PointCloud2", "segmented bin-interior points"),
               "entropy": Output("sensor_msgs/msg/Image", "entropy (wrinkledness) map, 32FC1, NaN outside"),
               "splines": Output("visualization_msgs/msg/MarkerArray", "wrinkle splines")}
    params = _params_from_core()

    def setup(self):
        import open3d  # noqa: F401  (seconds to import: pay it at start, not on the first frame)

        values = {}
        for f in dataclasses.fields(WrinkleParams):
            v = getattr(self.params, f.name)
            values[f.name] = tuple(v) if isinstance(f.default, tuple) else v
        self.core_params = WrinkleParams(**values)
        self.K = None

    def on_input(self, name, msg, meta):
        if name == "camera_info":
            self.K = msgs.intrinsics(msg)
            return
        stamp = meta.stamp_ns if meta.stamp_ns is not None else msgs.now_ns()
        frame = msg.header.frame_id or "camera"
        if self.K is None:
            self.set_status("no_camera_info", "waiting for camera_info")
            return
        try:
            depth = msgs.depth_array(msg)
        except ValueError as exc:
            self.set_status("no_valid_depth", str(exc))
            return
        r = detect_grasps(depth, self.K, self.core_params)
        self.publish("grasps", msgs.pose_array(r.poses, stamp, frame))
        self.publish("cloud", msgs.point_cloud(r.cloud_xyz, stamp, frame))
        ent = r.entropy_image if r.entropy_image is not None else np.full(depth.shape, np.nan, np.float32)
        self.publish("entropy", msgs.depth_image(ent, stamp, frame))
        self.publish("splines", msgs.line_strips(r.splines, stamp, frame))
        self.set_status(r.status, f"{r.detail}; {1e3 * r.timings_s.get('total', 0.0):.0f} ms")


class SyntheticBinCamera(Operator):
    """Publishes one synthetic bin scene (``synthetic.render_scene``) as depth + camera_info."""

    outputs = {"depth": Output("sensor_msgs/msg/Image", "32FC1 depth, metres"),
               "camera_info": Output("sensor_msgs/msg/CameraInfo", "intrinsics")}
    params = {"rate_hz": Param(float, 5.0, "publish rate", unit="Hz"),
              "width_px": Param(int, 224, "image width", unit="px"),
              "height_px": Param(int, 171, "image height", unit="px"),
              "seed": Param(int, 0, "scene seed (synthetic.random_scene_params); -1 = the default scene"),
              "count": Param(int, 0, "stop after this many frames (0 = never)")}

    def setup(self):
        from .synthetic import SceneParams, random_scene_params, render_scene

        p = self.params
        sp = (SceneParams(width_px=p.width_px, height_px=p.height_px) if p.seed < 0
              else random_scene_params(p.seed, p.width_px, p.height_px))
        self.scene = render_scene(sp)
        self.n = 0
        self.add_timer(1.0 / p.rate_hz, self.tick)

    def tick(self):
        stamp = msgs.now_ns()
        d = self.scene["depth_m"]
        self.publish("camera_info", msgs.camera_info(self.scene["K"], d.shape[1], d.shape[0], stamp, "camera"))
        self.publish("depth", msgs.depth_image(d, stamp, "camera"))
        self.n += 1
        if self.params.count and self.n >= self.params.count:
            self.request_stop()
