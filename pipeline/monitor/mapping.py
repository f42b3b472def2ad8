"""The core of the monitor: every message type logged to Rerun as the archetype a user expects.

One ``Mapper`` per recording stream, fed ``(key, typename, msg)`` by the live monitor (from Zenoh)
and by ``laundry view`` (from MCAP), so live and review look the same. Entity paths mirror the Zenoh
keys (``laundry/camera/depth``); the framework's keys (``<ns>/_health/<node>``, ``<ns>/_log/<node>``) too.

Timelines: ``stamp`` is the message's ``header.stamp`` (or ``stamp`` field) - for everything derived
from one camera frame it is that frame's acquisition time, so depth, grasps and clouds of one frame
line up; ``log_time`` is when the message was logged (live: wall clock, set by the SDK; review: the
MCAP log time).

Mapping (type -> archetype):

- ``sensor_msgs/msg/Image`` 32FC1 / 16UC1 whose key's last part names a depth (``depth_key_words``)
  -> ``DepthImage`` (meter 1 / 1000); other 32FC1 images (entropy, likelihood) -> colour-mapped RGB
  ``Image`` (viridis over the frame's finite range, which goes in ``<entity>/range``);
  mono8 masks -> ``SegmentationImage``; rgb8 / bgr8 / rgba8 / mono16 -> ``Image``.
  An image whose ``header.frame_id`` has a ``CameraInfo`` of the same size gets its ``Pinhole``.
- ``sensor_msgs/msg/CameraInfo`` -> ``Pinhole`` (K, resolution, RDF optical frame).
- Any message with a ``header.frame_id`` known to TF gets ``Transform3D(T_world_frame)`` on its
  entity, so its data sit in the world view; the TF tree itself is logged under ``<tf key>/<child>``
  as ``Transform3D`` + ``TransformAxes3D``.
- ``sensor_msgs/msg/PointCloud2`` -> ``Points3D`` (float32, non-finite points dropped).
- ``geometry_msgs/msg/PoseArray`` (ranked grasps, hem elements) -> ``Arrows3D``: per pose the
  approach axis z (an arrow ending at the grasp point, labelled with the rank, 1 = best, in arrays
  of up to ``pose_rank_labels_max`` poses) and the sliding axis x (red, through the point).
- ``visualization_msgs/msg/MarkerArray`` LINE_STRIP / LINE_LIST -> ``LineStrips3D``.
- ``sensor_msgs/msg/JointState`` -> ``Scalars`` per joint under ``<key>/position/<joint>``, and when
  a ``RobotLinks`` hook is given, the links posed by the joint states (``Transform3D`` +
  ``TransformAxes3D`` per link, ``LineStrips3D`` skeleton).
- ``std_msgs/msg/Float64MultiArray`` / ``Float32MultiArray`` (controller task errors),
  ``Float64`` / ``Float32`` / ``Bool`` (gripper) and ``geometry_msgs/msg/TwistStamped``
  (``<key>/linear``, ``<key>/angular``) -> ``Scalars``.
- ``geometry_msgs/msg/PoseStamped`` (a target pose) -> ``Transform3D`` + ``TransformAxes3D`` in its
  frame.
- ``laundry_msgs/msg/Health`` -> ``Scalars`` per key and figure:
  ``<ns>/_health/<node>/<in|out>/<key below ns>/{rate_hz,latency_ms,dropped,missed}``;
  status changes -> ``TextLog`` under ``.../status``.
- ``rcl_interfaces/msg/Log`` -> ``TextLog`` with the level; ``laundry_msgs/msg/Status`` and
  ``std_msgs/msg/String`` -> ``TextLog``.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np
import rerun as rr

from .. import msgs
from .colormap import colorize, score_range
from .tf import TfTree

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
CLOUD = "sensor_msgs/msg/PointCloud2"
POSES = "geometry_msgs/msg/PoseArray"
MARKERS = "visualization_msgs/msg/MarkerArray"
JOINTS = "sensor_msgs/msg/JointState"
TF = "tf2_msgs/msg/TFMessage"
HEALTH = "laundry_msgs/msg/Health"
LOG = "rcl_interfaces/msg/Log"
STATUS = "laundry_msgs/msg/Status"
STRING = "std_msgs/msg/String"
ARRAYS = ("std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray")
FLOATS = ("std_msgs/msg/Float64", "std_msgs/msg/Float32", "std_msgs/msg/Bool")
POSE = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/TwistStamped"

# Where each type shows up (used by the blueprint).
SPATIAL_TYPES = (CLOUD, POSES, MARKERS, TF, CAMERA_INFO, POSE)
SERIES_TYPES = (JOINTS, TWIST) + ARRAYS + FLOATS
TEXT_TYPES = (LOG, STATUS, STRING)

MONITOR_CHUNK = "_monitor"   # the monitor's own entities: <ns>/_monitor/... (like the framework's _health)

_LOG_LEVELS = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "CRITICAL"}
# Health / status codes that mean trouble (the operators' vocabulary: no_camera_info, bad_frame,
# no_bin, over_wall, poor_fit, empty_bin, error, ...) are shown as WARN; any other code is a state
# (ok, starting, ready, an executive phase such as pre_grasp or lift) and is INFO.
_TROUBLE = re.compile(r"^(no_|bad_|error|fail|poor_|over_|implausible|stale|timeout|empty|not_)")


def status_level(code: str) -> str:
    """TextLog level of a node's status code: WARN for trouble (``_TROUBLE``), else INFO."""
    return "WARN" if _TROUBLE.match(code or "") else "INFO"
_MARKER_LINE_STRIP, _MARKER_LINE_LIST, _MARKER_DELETEALL = 4, 5, 3


@dataclass
class MapperParams:
    """How the monitor maps messages. Units in names."""

    world_frame: str = "world"
    depth_key_words: tuple[str, ...] = ("depth",)   # a 32FC1/16UC1 image is a depth when its key's last
    #                                                 part contains one of these; else a score map
    pose_axis_length_m: float = 0.05                # length of the arrows drawn per grasp pose
    pose_arrow_radius_m: float = 0.002
    pose_rank_labels_max: int = 10                  # arrays of more poses (hem elements) get no rank labels
    tf_axis_length_m: float = 0.1
    point_radius_m: float = 0.002


class RobotLinks(Protocol):
    """Hook for drawing the robot: joint names + positions -> {link name: T_world_link}, and the
    (parent link, child link) pairs to draw as a skeleton. ``pipeline.monitor.robot`` provides one
    over Pinocchio and a URDF; ``robot/`` may provide another."""

    def link_poses(self, names: list[str], positions: np.ndarray) -> dict[str, np.ndarray]: ...

    def skeleton(self) -> list[tuple[str, str]]: ...


def entity(key: str) -> str:
    """Entity path of a Zenoh key: the same parts, each escaped for Rerun where needed (``@x`` -> ``\\@x``)."""
    return "/" + "/".join(rr.escape_entity_path_part(p) for p in key.strip("/").split("/") if p)


def _transform(T: np.ndarray) -> rr.Transform3D:
    q = msgs.quat_from_matrix(T[:3, :3])
    return rr.Transform3D(translation=T[:3, 3], quaternion=rr.Quaternion(xyzw=q))


@dataclass
class MapperStats:
    logged: dict[str, int] = field(default_factory=dict)        # archetype -> count
    unsupported: dict[str, int] = field(default_factory=dict)   # "key (type)" -> count

    def note(self, what: str) -> None:
        self.logged[what] = self.logged.get(what, 0) + 1


class Mapper:
    """Logs decoded messages into one ``rr.RecordingStream``.

    ``log(key, typename, msg, log_time_ns=None)`` returns the name of the main archetype it logged
    (``"DepthImage"``, ``"Points3D"`` ...) or None for a type it does not map. When ``log_time_ns``
    is given, the SDK's own log time must be disabled (``rr.set_log_time_enabled(False)``) and the
    given time goes on the ``log_time`` timeline (review of recordings).
    """

    def __init__(self, rec: rr.RecordingStream, namespace: str = "laundry", params: MapperParams | None = None,
                 robot: RobotLinks | None = None):
        self.rec = rec
        self.ns = namespace
        self.p = params or MapperParams()
        self.robot = robot
        self.tf = TfTree()
        self.camera_info: dict[str, Any] = {}      # frame_id -> latest CameraInfo
        self.health_status: dict[str, tuple[str, str]] = {}
        self.series_named: set[str] = set()
        self.stats = MapperStats()
        self.handlers: dict[str, Callable[[str, Any], str | None]] = {
            IMAGE: self._image, CAMERA_INFO: self._camera_info, CLOUD: self._cloud, POSES: self._poses,
            MARKERS: self._markers, JOINTS: self._joints, TF: self._tf, HEALTH: self._health, LOG: self._log,
            STATUS: self._status, STRING: self._string, POSE: self._pose, TWIST: self._twist,
        }
        for t in ARRAYS:
            self.handlers[t] = self._array
        for t in FLOATS:
            self.handlers[t] = self._float

    # --- entry point ---------------------------------------------------------------------------
    def log(self, key: str, typename: str, msg: Any, log_time_ns: int | None = None,
            recv_ns: int | None = None) -> str | None:
        h = self.handlers.get(typename)
        if h is None:
            k = f"{key} ({typename})"
            self.stats.unsupported[k] = self.stats.unsupported.get(k, 0) + 1
            return None
        # A message without a stamp (Float64MultiArray, MarkerArray without markers) goes on the
        # stamp timeline at its log / receive time, so the default timeline shows everything.
        st = _stamp_of(msg) or log_time_ns or recv_ns or time.time_ns()
        self.set_stamp(st)
        if log_time_ns is not None:
            self.rec.set_time("log_time", timestamp=np.datetime64(int(log_time_ns), "ns"))
        what = h(key, msg)
        if what:
            self.stats.note(what)
        return what

    def set_stamp(self, stamp_ns: int) -> None:
        self.rec.set_time("stamp", timestamp=np.datetime64(int(stamp_ns), "ns"))

    # --- helpers -------------------------------------------------------------------------------
    def frame_pose(self, frame_id: str) -> np.ndarray | None:
        return self.tf.lookup(self.p.world_frame, frame_id)

    def _placement(self, frame_id: str) -> list:
        """[Transform3D(T_world_frame)] that puts an entity in its frame when TF knows the frame, else []."""
        T = self.frame_pose(frame_id)
        return [_transform(T)] if T is not None else []

    def _place(self, path: str, frame_id: str) -> None:
        parts = self._placement(frame_id)
        if parts:
            self.rec.log(path, *parts)

    def _pinhole(self, info) -> rr.Pinhole:
        return rr.Pinhole(image_from_camera=msgs.intrinsics(info), resolution=[int(info.width), int(info.height)],
                          camera_xyz=rr.ViewCoordinates.RDF)

    def is_depth_key(self, key: str) -> bool:
        last = key.rstrip("/").rsplit("/", 1)[-1].lower()
        return any(w in last for w in self.p.depth_key_words)

    # --- handlers ------------------------------------------------------------------------------
    def _image(self, key: str, img) -> str | None:
        path = entity(key)
        frame = img.header.frame_id
        h, w = int(img.height), int(img.width)
        enc = img.encoding
        info = self.camera_info.get(frame)
        parts: list = []
        T = self.frame_pose(frame)
        if T is not None:
            parts.append(_transform(T))
        if info is not None and (int(info.width), int(info.height)) == (w, h):
            parts.append(self._pinhole(info))
        what = "Image"
        if enc in ("32FC1", "16UC1") and self.is_depth_key(key):
            arr, meter = (_rows(img, 4, "f4"), 1.0) if enc == "32FC1" else (_rows(img, 2, "u2"), 1000.0)
            parts.append(rr.DepthImage(arr, meter=meter, depth_range=_depth_range(arr, meter)))
            what = "DepthImage"
        elif enc == "32FC1":
            vals = _rows(img, 4, "f4")
            lo, hi = score_range(vals)
            parts.append(rr.Image(colorize(vals, (lo, hi)), color_model="RGB"))
            self.rec.log(path + "/range", rr.TextDocument(f"viridis over [{lo:.4g}, {hi:.4g}]"))
        elif enc == "mono8":
            parts.append(rr.SegmentationImage(_rows(img, 1, "u1")))
            what = "SegmentationImage"
        elif enc in ("rgb8", "bgr8"):
            parts.append(rr.Image(_rows(img, 1, "u1", channels=3), color_model="RGB" if enc == "rgb8" else "BGR"))
        elif enc in ("rgba8", "bgra8"):
            parts.append(rr.Image(_rows(img, 1, "u1", channels=4), color_model="RGBA" if enc == "rgba8" else "BGRA"))
        elif enc in ("mono16", "16UC1"):
            parts.append(rr.Image(_rows(img, 2, "u2"), color_model="L"))
        else:
            k = f"{key} (Image {enc})"
            self.stats.unsupported[k] = self.stats.unsupported.get(k, 0) + 1
            return None
        self.rec.log(path, *parts)
        return what

    def _camera_info(self, key: str, info) -> str:
        frame = info.header.frame_id
        self.camera_info[frame] = info
        path = entity(key)
        self.rec.log(path, *self._placement(frame), self._pinhole(info))
        return "Pinhole"

    def _cloud(self, key: str, pc2) -> str:
        path = entity(key)
        place = self._placement(pc2.header.frame_id)
        xyz = msgs.cloud_xyz(pc2)
        finite = np.isfinite(xyz).all(axis=1)
        if not finite.all():
            xyz = xyz[finite]
        self.rec.log(path, *place, rr.Points3D(xyz, radii=self.p.point_radius_m))
        return "Points3D"

    def _poses(self, key: str, pa) -> str:
        path = entity(key)
        self._place(path, pa.header.frame_id)
        T = msgs.pose_matrices(pa)
        n = len(T)
        L = self.p.pose_axis_length_m
        if n == 0:
            self.rec.log(path, rr.Arrows3D(vectors=np.zeros((0, 3), np.float32)))
            return "Arrows3D"
        p, x, z = T[:, :3, 3], T[:, :3, 0], T[:, :3, 2]
        origins = np.concatenate([p - L * z, p - 0.5 * L * x]).astype(np.float32)
        vectors = np.concatenate([L * z, L * x]).astype(np.float32)
        # Rank colour: best green, fading to grey; sliding axes red.
        t = np.linspace(0.0, 1.0, n)[:, None] if n > 1 else np.zeros((1, 1))
        approach = ((1 - t) * np.array([40, 220, 60]) + t * np.array([150, 150, 150])).astype(np.uint8)
        sliding = np.tile(np.array([[230, 40, 40]], np.uint8), (n, 1))
        ranked = n <= self.p.pose_rank_labels_max
        labels = [str(i + 1) for i in range(n)] + [""] * n if ranked else None
        self.rec.log(path, rr.Arrows3D(origins=origins, vectors=vectors, colors=np.concatenate([approach, sliding]),
                                       labels=labels, radii=self.p.pose_arrow_radius_m, show_labels=ranked))
        return "Arrows3D"

    def _markers(self, key: str, ma) -> str | None:
        path = entity(key)
        strips, colors, radii = [], [], []
        frame = None
        for m in ma.markers:
            if int(m.action) == _MARKER_DELETEALL:
                strips, colors, radii = [], [], []
                continue
            if int(m.type) not in (_MARKER_LINE_STRIP, _MARKER_LINE_LIST) or not m.points:
                continue
            frame = frame if frame is not None else m.header.frame_id
            pts = np.array([[q.x, q.y, q.z] for q in m.points], dtype=np.float64)
            Tm = msgs.pose_matrix(m.pose)
            pts = pts @ Tm[:3, :3].T + Tm[:3, 3]
            c = m.color
            rgba = np.clip(np.array([c.r, c.g, c.b, c.a if c.a > 0 else 1.0]) * 255, 0, 255).astype(np.uint8)
            pieces = [pts] if int(m.type) == _MARKER_LINE_STRIP else [pts[i:i + 2] for i in range(0, len(pts) - 1, 2)]
            for piece in pieces:
                strips.append(piece.astype(np.float32))
                colors.append(rgba)
                radii.append(max(float(m.scale.x), 1e-4) / 2)
        if frame is not None:
            self._place(path, frame)
        self.rec.log(path, rr.LineStrips3D(strips, colors=np.array(colors, np.uint8).reshape(-1, 4), radii=radii))
        return "LineStrips3D"

    def _joints(self, key: str, js) -> str:
        path = entity(key)
        pos = np.asarray(js.position, dtype=np.float64)
        names = list(js.name)
        for name, q in zip(names, pos):
            self.rec.log(f"{path}/position/{rr.escape_entity_path_part(name)}", rr.Scalars([float(q)]))
        if self.robot is not None and names:
            poses = self.robot.link_poses(names, pos)
            for link, T in poses.items():
                lp = f"{path}/links/{rr.escape_entity_path_part(link)}"
                self.rec.log(lp, _transform(T), rr.TransformAxes3D(self.p.tf_axis_length_m / 2))
            bones = [np.stack([poses[a][:3, 3], poses[b][:3, 3]]).astype(np.float32)
                     for a, b in self.robot.skeleton() if a in poses and b in poses]
            self.rec.log(f"{path}/skeleton", rr.LineStrips3D(bones, radii=0.01, colors=[180, 180, 200]))
        return "Scalars"

    def _tf(self, key: str, tfm) -> str:
        path = entity(key)
        for (parent, child), T in msgs.transforms(tfm).items():
            self.tf.set(parent, child, T)
        for frame in sorted(self.tf.frames()):
            if frame == self.p.world_frame:
                continue
            T = self.frame_pose(frame)
            if T is not None:
                self.rec.log(f"{path}/{rr.escape_entity_path_part(frame)}", _transform(T),
                             rr.TransformAxes3D(self.p.tf_axis_length_m))
        return "Transform3D"

    def _array(self, key: str, arr) -> str:
        path = entity(key)
        data = np.asarray(arr.data, dtype=np.float64).reshape(-1)
        if path not in self.series_named and data.size:
            labels = [d.label for d in arr.layout.dim] if arr.layout.dim else []
            names = labels if len(labels) == data.size else [str(i) for i in range(data.size)]
            self.rec.log(path, rr.SeriesLines(names=names), static=True)
            self.series_named.add(path)
        self.rec.log(path, rr.Scalars(data))
        return "Scalars"

    def _float(self, key: str, m) -> str:
        self.rec.log(entity(key), rr.Scalars([float(m.data)]))
        return "Scalars"

    def _pose(self, key: str, ps) -> str:
        path = entity(key)
        T_frame = self.frame_pose(ps.header.frame_id)
        T = (T_frame if T_frame is not None else np.eye(4)) @ msgs.pose_matrix(ps.pose)
        self.rec.log(path, _transform(T), rr.TransformAxes3D(self.p.tf_axis_length_m))
        return "Transform3D"

    def _twist(self, key: str, ts) -> str:
        path = entity(key)
        if path not in self.series_named:
            for part in ("linear", "angular"):
                self.rec.log(f"{path}/{part}", rr.SeriesLines(names=["x", "y", "z"]), static=True)
            self.series_named.add(path)
        for part in ("linear", "angular"):
            v = getattr(ts.twist, part)
            self.rec.log(f"{path}/{part}", rr.Scalars([float(v.x), float(v.y), float(v.z)]))
        return "Scalars"

    def _health(self, key: str, h) -> str:
        base = entity(key)
        prefix = self.ns + "/"
        for k in h.keys:
            tail = k.key[len(prefix):] if k.key.startswith(prefix) else k.key
            kp = f"{base}/{rr.escape_entity_path_part(k.direction)}/{entity(tail).lstrip('/')}"
            self.rec.log(f"{kp}/rate_hz", rr.Scalars([float(k.rate_hz)]))
            if not math.isnan(k.latency_ms):
                self.rec.log(f"{kp}/latency_ms", rr.Scalars([float(k.latency_ms)]))
            self.rec.log(f"{kp}/dropped", rr.Scalars([float(k.dropped)]))
            self.rec.log(f"{kp}/missed", rr.Scalars([float(k.missed)]))
        status = (h.status, h.detail)
        if self.health_status.get(key) != status:
            self.health_status[key] = status
            level = status_level(h.status)
            self.rec.log(f"{base}/status", rr.TextLog(f"{h.node}: {h.status}" + (f" ({h.detail})" if h.detail else ""),
                                                      level=level))
        return "Scalars"

    def _log(self, key: str, m) -> str:
        level = _LOG_LEVELS.get(int(m.level), "INFO")
        self.rec.log(entity(key), rr.TextLog(f"[{m.name}] {m.msg}", level=level))
        return "TextLog"

    def _status(self, key: str, m) -> str:
        level = status_level(m.code)
        self.rec.log(entity(key), rr.TextLog(m.code + (f": {m.detail}" if m.detail else ""), level=level))
        return "TextLog"

    def _string(self, key: str, m) -> str:
        self.rec.log(entity(key), rr.TextLog(m.data))
        return "TextLog"


def _depth_range(arr: np.ndarray, meter: float) -> tuple[float, float]:
    """Colour range of a depth image in its stored units: the finite, non-zero values of every 4th
    pixel (Rerun's default range starts at 0, which paints a table-top scene one colour)."""
    sub = arr[::4, ::4].astype(np.float32, copy=False)
    sub = sub[np.isfinite(sub) & (sub > 0)]
    if sub.size == 0:
        return (0.0, meter)
    lo, hi = float(sub.min()), float(sub.max())
    return (lo, hi) if hi > lo else (lo, lo + 0.01 * meter)


def _stamp_of(msg: Any) -> int | None:
    """``header.stamp`` (or a top-level ``stamp``) in ns; None when absent or zero. TF messages take
    the first transform's stamp, marker arrays the first marker's."""
    if hasattr(msg, "markers") and msg.markers:
        msg = msg.markers[0]
    h = getattr(msg, "header", None)
    st = getattr(h, "stamp", None) if h is not None else getattr(msg, "stamp", None)
    if st is None and hasattr(msg, "transforms") and msg.transforms:
        st = msg.transforms[0].header.stamp
    if st is None or not hasattr(st, "sec"):
        return None
    ns = msgs.time_ns(st)
    return ns or None


def _rows(img, bytes_per_channel: int, dtype: str, channels: int = 1) -> np.ndarray:
    """(H, W[, C]) array of an Image's data honouring ``step`` and endianness; a view when possible."""
    h, w, step = int(img.height), int(img.width), int(img.step)
    row = w * channels * bytes_per_channel
    data = np.asarray(img.data, dtype=np.uint8)
    if step < row or data.size < h * step:
        raise ValueError(f"image {w}x{h} {img.encoding}: step {step}, {data.size} bytes is too short")
    rows = data[: h * step].reshape(h, step)[:, :row]
    order = ">" if img.is_bigendian and bytes_per_channel > 1 else "<"
    arr = np.ascontiguousarray(rows).view(order + dtype if bytes_per_channel > 1 else "u1")
    shape = (h, w) if channels == 1 else (h, w, channels)
    arr = arr.reshape(shape)
    return arr.astype(arr.dtype.newbyteorder("="), copy=False) if order == ">" else arr
