"""Shells: ``WasherRecovery`` (depth -> model pose, difference map, recovery grasps; paper 001 sec. IV)
and ``SyntheticWasherCamera`` (a source of rendered washer depth frames for tests and demos)."""

from __future__ import annotations

import time

import numpy as np

from pipeline import msgs
from pipeline.node import Input, Operator, Output, Param

from ..depth_fusion import scene_changed
from .core import WasherRecovery as WasherRecoveryCore
from .core import WasherRecoveryParams, world_up_in_camera
from .difference import DifferenceParams
from .geometry import WasherGeometry, synthetic_scene
from .model import MODEL_PATH, WasherModel, build_model
from .recovery import RecoveryParams


class TfUpHint:
    """The world's up in the camera frame from the world -> camera transforms that came on tf: the one
    whose stamp is nearest the depth frame's, within ``max_offset_ns`` (an eye-in-hand camera moves, so
    a frame is paired with the pose it was taken at: the camera node stamps both alike); ``None`` when
    there is none. The depth image often arrives before its own transform (measured in a 2 Hz run: 22
    of 36 frames), and a slow frame (1-3 s on a loaded machine) leaves the tf queue behind: so the node's
    tf input keeps only the newest transform (queue 1: the runtime serves inputs in turn, the tf delivered
    before a depth frame is then at most a frame or two off) and the default tolerance is 1 s; the up
    hint only has to be right within ``RegistrationParams.max_up_angle_rad`` (20 deg)."""

    def __init__(self, max_offset_ns: int, keep: int = 16):
        self.max_offset_ns, self.keep = max_offset_ns, keep
        self.poses: list[tuple[int, np.ndarray]] = []

    def add(self, stamp_ns: int, T_world_camera: np.ndarray) -> None:
        self.poses = (self.poses + [(stamp_ns, T_world_camera)])[-self.keep:]

    def at(self, stamp_ns: int) -> np.ndarray | None:
        if not self.poses:
            return None
        s, T = min(self.poses, key=lambda p: abs(p[0] - stamp_ns))
        return world_up_in_camera(T) if abs(s - stamp_ns) <= self.max_offset_ns else None


class WasherRecovery(Operator):
    """Washing-machine recovery (paper 001 sec. IV): registers the machine model to each depth frame,
    computes the difference map and the recovery grasp poses. ``status`` carries the core's status
    (``ok``, ``no_misplaced_cloth``, ``poor_fit``, ``no_valid_depth``, ... see ``core``) every frame, or
    ``fusing``: cloth found, but fewer than ``min_fused_frames`` frames of the static view fused yet for the
    pinch replay, so the frame's grasps are held back (an empty PoseArray; at most ``min_fused_frames``
    frames in a row): with the arm in the loop the first frame after the cloth moved would otherwise be
    grasped from, on one frame's range noise."""

    inputs = {"depth": Input("sensor_msgs/msg/Image", queue=1, policy="latest",
                             pair_with=("camera_info",), pair_by="latest"),
              "camera_info": Input("sensor_msgs/msg/CameraInfo", queue=1, policy="latest",
                                   doc="intrinsics (handed over with each depth image)"),
              "tf": Input("tf2_msgs/msg/TFMessage", queue=1, policy="latest",
                          doc="world -> camera (optional): the world's up for registration")}
    outputs = {"transform": Output("geometry_msgs/msg/TransformStamped",
                                   "pose of the washer model in the camera frame (only when registration succeeds)"),
               "difference": Output("sensor_msgs/msg/PointCloud2", "segmented difference map P_D (camera frame)"),
               "difference_map": Output("sensor_msgs/msg/Image", "32FC1 difference per pixel (m), NaN = not judged"),
               "grasps": Output("geometry_msgs/msg/PoseArray", "recovery grasps, best first (param selection)"),
               "status": Output("laundry_msgs/msg/Status", "outcome of each frame")}
    params = {"model_path": Param(str, "", "washer model npz (empty: the stored nominal model)"),
              "machine": Param(dict, {}, "dimensions of the machine (fields of geometry.WasherGeometry, e.g. "
                               "door_center_height_m, door_radius_m): P_O is built for it at start (about 1 s); "
                               "empty: model_path"),
              "min_difference_m": Param(float, DifferenceParams.min_difference_m,
                                        "difference-map threshold (sec. IV-B)", unit="m"),
              "selection": Param(str, RecoveryParams.selection, "recovery ranking: fold (farthest from the drum "
                                 "centre among poses with an estimated fold, default) or distance (the paper's "
                                 "farthest first); see recovery.py", choices=("fold", "distance")),
              "fuse_frames": Param(int, RecoveryParams.fuse_frames, "frames of a static view (this one and the "
                                   "previous ones whose machine pose agrees within 5 mm / 1 deg) fused, per-pixel "
                                   "median, for the recovery's pinch replay (recovery.py, step 3); 1 = this frame only"),
              "min_fused_frames": Param(int, 1, "grasps are published once this many frames of the static view "
                                        "are fused (after a scene change the first frames hold theirs back, "
                                        "status fusing; at most this many frames in a row); 1 = every frame's"),
              "track": Param(bool, True, "start ICP from the previous frame's pose; global search when it fails"),
              "up_hint": Param(list, [0.0, -1.0, 0.0], "the world's up in the camera frame (x, y, z), used "
                               "while no world -> camera transform near the frame's stamp came on tf"),
              "camera_frame": Param(str, "camera", "child frame of the world -> camera transform on tf"),
              "max_tf_offset_s": Param(float, 1.0, "a tf is used for a depth frame when their stamps differ "
                                       "by at most this", unit="s"),
              "scene_change_m": Param(float, 0.05, "a pixel whose depth moved by more than this since the "
                                      "previous frame has changed", unit="m"),
              "scene_change_share": Param(float, 0.04, "with more than this share of the valid pixels changed "
                                          "the scene changed (the cloth was moved): the earlier frames are not "
                                          "fused with this one")}

    def setup(self):
        if self.params.machine:
            model = build_model(WasherGeometry.from_dict(self.params.machine))
        else:
            model = WasherModel.load(self.params.model_path or MODEL_PATH)
        p = WasherRecoveryParams()
        p.difference.min_difference_m = self.params.min_difference_m
        p.recovery.selection = self.params.selection
        p.recovery.fuse_frames = self.params.fuse_frames
        self.core = WasherRecoveryCore(model, p)
        self.last_T_washer_camera = None
        self.up_hint = np.asarray(self.params.up_hint, dtype=np.float64)
        self.tf_up = TfUpHint(int(self.params.max_tf_offset_s * 1e9))
        self.depth_history: list = []      # (T_camera_washer, depth) of the previous frames
        self.held_back = 0                 # frames in a row whose grasps were held back (min_fused_frames)

    def on_input(self, name, msg, meta):
        # "depth" comes with its camera_info (a depth that arrives first waits for it); "tf" on its own.
        if name == "tf":
            key = ("world", self.params.camera_frame)
            for ts in msg.transforms:
                if (ts.header.frame_id, ts.child_frame_id) == key:
                    self.tf_up.add(msgs.stamp_ns(ts.header), msgs.transforms(msg)[key])
            return
        stamp = meta.stamp_ns if meta.stamp_ns is not None else time.time_ns()
        frame = msg.header.frame_id or "camera"
        try:
            depth = msgs.depth_array(msg)
            init = self.last_T_washer_camera if self.params.track else None
            up = self.tf_up.at(stamp)
            up_source = "up from tf" if up is not None else "up from param (no world -> camera on tf near the frame)"
            if self.depth_history and self._changed(self.depth_history[-1][1], depth):
                self.depth_history = []      # the camera stayed, the cloth moved: fuse nothing from before
            res = self.core.process(depth, msgs.intrinsics(meta.paired["camera_info"]), self.up_hint if up is None else up, init,
                                    depth_history=self.depth_history)
        except Exception as exc:  # bad frame: report, keep running
            self.log.exception("frame failed")
            self._status("error", f"{type(exc).__name__}: {exc}", stamp, frame)
            return
        reg = res.registration
        self.last_T_washer_camera = reg.T_washer_camera.copy() if reg is not None and reg.ok else None
        keep = max(self.params.fuse_frames - 1, 0)
        self.depth_history = (self.depth_history + [(res.T_camera_washer, depth)])[-keep:] if keep else []
        if res.T_camera_washer is not None:
            self.publish("transform", msgs.transform_stamped(frame, "washer", res.T_camera_washer, stamp))
        pts = res.difference.points if res.difference is not None else np.zeros((0, 3))
        self.publish("difference", msgs.point_cloud(pts, stamp, frame))
        if res.difference is not None:
            self.publish("difference_map", msgs.depth_image(res.difference.difference_m, stamp, frame))
        need = self.params.min_fused_frames
        if res.status == "ok" and res.frames_used < need and self.held_back < need:
            self.held_back += 1             # too few frames of this view fused yet: no grasps from this one
            self.publish("grasps", msgs.pose_array(np.zeros((0, 4, 4)), stamp, frame))
            self._status("fusing", f"{res.frames_used} of {need} frames fused, grasps held back; {res.detail}; "
                         f"{up_source}", stamp, frame)
            return
        self.held_back = 0
        self.publish("grasps", msgs.pose_array(res.poses, stamp, frame))
        fused = f"; {res.frames_used} frames fused" if res.status == "ok" else ""
        self._status(res.status, f"{res.detail}{fused}; {up_source}", stamp, frame)

    def _changed(self, before: np.ndarray, depth: np.ndarray) -> bool:
        """More than ``scene_change_share`` of the pixels valid in both frames moved by more than
        ``scene_change_m`` (the fusion of a static view assumes the machine pose is enough to tell; with
        a static camera the cloth can move between frames: an arm pulled it out). Measured on the simulated
        washer (picoflexx noise): 1.8 % of the pixels move by more than 5 cm between frames of a static
        scene, 6.5-7.6 % once the hand towel hangs another way."""
        return scene_changed(before, depth, self.params.scene_change_m, self.params.scene_change_share)

    def _status(self, code, detail, stamp, frame):
        self.publish("status", msgs.status(code, detail, stamp, frame))
        self.set_status(code, detail)


class SyntheticWasherCamera(Operator):
    """Publishes rendered depth frames of the machine (``geometry.synthetic_scene``: random view offset,
    ToF-like noise), with or without a cloth hanging out of the door, and the camera info."""

    outputs = {"depth": Output("sensor_msgs/msg/Image"), "camera_info": Output("sensor_msgs/msg/CameraInfo")}
    params = {"rate_hz": Param(float, 2.0, "frame rate", unit="Hz"),
              "seed": Param(int, 0, "scene seed (frames cycle through seed, seed+1, ...)"),
              "scenes": Param(int, 1, "number of distinct scenes to cycle through"),
              "with_cloth": Param(bool, True, "a cloth hangs out of the door"),
              "blank": Param(bool, False, "publish all-NaN depth instead (bad-input tests)"),
              "count": Param(int, 0, "stop after this many frames (0 = never)")}

    def setup(self):
        self.frames = [synthetic_scene(self.params.seed + i, self.params.with_cloth) for i in range(self.params.scenes)]
        self.n = 0
        self.add_timer(1.0 / self.params.rate_hz, self.tick)

    def tick(self):
        s = self.frames[self.n % len(self.frames)]
        stamp = time.time_ns()
        h, w = s.depth_m.shape
        depth = np.full_like(s.depth_m, np.nan) if self.params.blank else s.depth_m
        self.publish("camera_info", msgs.camera_info(s.K, w, h, stamp, "camera"))
        self.publish("depth", msgs.depth_image(depth, stamp, "camera"))
        self.n += 1
        if self.params.count and self.n >= self.params.count:
            self.request_stop()
