"""Shell of the wrinkle-based grasp poses (paper 001 sec. III): decode, call ``core.detect_grasps``, encode.

``WrinkleGrasps``: inputs ``depth`` (Image 32FC1 metres or 16UC1 millimetres) and ``camera_info``;
outputs ``grasps`` (PoseArray, ranked best first, in the depth image's frame), ``cloud`` (the segmented
points), ``entropy`` (32FC1 entropy map, NaN outside the bin), ``splines`` (MarkerArray line strips).
Every field of ``core.WrinkleParams`` is a Param of the same name (units from the name's suffix; the
gripper's fields as ``gripper_<field>``, e.g. ``gripper_opening_m``).

Frames of a static view are fused before the analysis (``operators.depth_fusion``): each depth image
is the per-pixel median of it and the earlier ones since the scene last changed (``fuse_frames`` in
all; 1 = this frame alone, the default); a frame in which more than ``scene_change_share`` of the pixels
moved by more than ``scene_change_m`` (or 4 sqrt(2) times the estimated depth noise) starts anew: the
arm in view, the cloth moved by a grasp. The default is 1 because a fused output depends on which
frames the node saw: a live node drops frames while busy (``latest`` input), a replay at ``--rate 0``
delivers every one, so the outputs of a recording would not come back equal. Set 8 on a static view
when that matters less than the noise (estimated sigma 9.0 -> 4.1 mm on a wide scene, operators/wrinkles/README.md).

A source publishing one rendered synthetic bin scene: ``evaluation.wrinkles.scenes:SyntheticBinCamera``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline import msgs
from pipeline.node import Input, Operator, Output, Param

from ..depth_fusion import StaticViewFusion
from .core import WrinkleParams, detect_grasps
from .entropy import EntropyParams
from .graph import GraphParams
from .poses import PoseParams
from .segmentation import SegmentationParams, depth_noise_m

_UNITS = (("_per_m", "1/m"), ("_rad", "rad"), ("_m", "m"), ("_fraction", "fraction"))
_STAGE = {f.name: cls.__name__ for cls in (SegmentationParams, EntropyParams, GraphParams, PoseParams)
          for f in dataclasses.fields(cls)}


def _core_fields():
    """(param name, default, stage, nested field or None) per core parameter; a dataclass-valued field (the
    gripper) gives one parameter per field of it, named ``<field>_<its field>`` (``gripper_opening_m``)."""
    for f in dataclasses.fields(WrinkleParams):
        where = _STAGE.get(f.name, "WrinkleParams")
        if f.default is dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory()):
            inner = f.default_factory()
            for g in dataclasses.fields(inner):
                yield f"{f.name}_{g.name}", getattr(inner, g.name), f"{where}.{f.name}", (f.name, type(inner), g.name)
        else:
            yield f.name, f.default, where, None


def _params_from_core() -> dict[str, Param]:
    """One Param per core parameter: same name, default, type and unit; doc points at its stage."""
    out = {}
    for name, default, where, _ in _core_fields():
        unit = next((u for suffix, u in _UNITS if name.endswith(suffix)), "")
        if isinstance(default, tuple):
            out[name] = Param(list, [float(x) for x in default], f"see operators.wrinkles {where}", unit=unit)
        else:
            t = int if isinstance(default, int) and not isinstance(default, bool) else type(default)
            out[name] = Param(t, t(default), f"see operators.wrinkles {where}", unit=unit)
    return out


class WrinkleGrasps(Operator):
    """Wrinkle-based grasp poses (paper 001, sec. III) from a depth image of a laundry bin."""

    inputs = {"depth": Input("sensor_msgs/msg/Image", queue=1, policy="latest", doc="depth image",
                             pair_with=("camera_info",), pair_by="latest"),
              "camera_info": Input("sensor_msgs/msg/CameraInfo", queue=1, policy="latest",
                                   doc="intrinsics (handed over with each depth image)")}
    outputs = {"grasps": Output("geometry_msgs/msg/PoseArray", "grasp poses, best first (x sliding, z approach)"),
               "cloud": Output("sensor_msgs/msg/PointCloud2", "segmented bin-interior points"),
               "entropy": Output("sensor_msgs/msg/Image", "entropy (wrinkledness) map, 32FC1, NaN outside"),
               "splines": Output("visualization_msgs/msg/MarkerArray", "wrinkle splines")}
    params = dict(_params_from_core(),
                  fuse_frames=Param(int, 1, "depth frames of a static view fused (per-pixel median) before the "
                                    "analysis: this one and the earlier ones since the scene last changed; "
                                    "1 = this frame alone"),
                  scene_change_m=Param(float, 0.05, "a pixel whose depth moved by more than this (or 4 sqrt(2) "
                                       "times the depth noise) since the previous frame has changed", unit="m"),
                  scene_change_share=Param(float, 0.04, "with more than this share of the valid pixels changed the "
                                           "scene changed (the cloth was moved): earlier frames are not fused"))

    def setup(self):
        import open3d  # noqa: F401  (seconds to import: pay it at start, not on the first frame)

        values, nested = {}, {}
        for name, default, _, inner in _core_fields():
            v = getattr(self.params, name)
            v = tuple(v) if isinstance(default, tuple) else v
            if inner is None:
                values[name] = v
            else:
                nested.setdefault(inner[:2], {})[inner[2]] = v
        for (field_name, cls), kw in nested.items():
            values[field_name] = cls(**kw)
        self.core_params = WrinkleParams(**values)
        self.fusion = StaticViewFusion(self.params.fuse_frames, self.params.scene_change_m,
                                       self.params.scene_change_share)

    def on_input(self, name, msg, meta):
        # name == "depth": its camera_info comes with it (a depth that arrives first waits for it).
        stamp = meta.stamp_ns if meta.stamp_ns is not None else msgs.now_ns()
        frame = msg.header.frame_id or "camera"
        try:
            depth = msgs.depth_array(msg)
        except ValueError as exc:
            self.set_status("no_valid_depth", str(exc))
            return
        fused, used = self.fusion.add(depth, depth_noise_m)   # the noise only when frames are compared
        r = detect_grasps(fused, msgs.intrinsics(meta.paired["camera_info"]), self.core_params)
        self.publish("grasps", msgs.pose_array(r.poses, stamp, frame))
        self.publish("cloud", msgs.point_cloud(r.cloud_xyz, stamp, frame))
        ent = r.entropy_image if r.entropy_image is not None else np.full(depth.shape, np.nan, np.float32)
        self.publish("entropy", msgs.depth_image(ent, stamp, frame))
        self.publish("splines", msgs.line_strips(r.splines, stamp, frame))
        self.set_status(r.status, f"{r.detail}; {used} frame{'s' if used > 1 else ''}; "
                                  f"{1e3 * r.timings_s.get('total', 0.0):.0f} ms")
