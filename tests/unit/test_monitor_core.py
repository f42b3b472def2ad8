"""Monitor core: colour maps, TF tree, keep-latest slots, blueprint order, message -> archetype mapping."""

import time

import numpy as np
import pytest
import rerun as rr

from pipeline import msgs
from pipeline.monitor import blueprint as bp
from pipeline.monitor import fakes
from pipeline.monitor.colormap import VIRIDIS, colorize
from pipeline.monitor.mapping import Mapper, MapperParams, entity
from pipeline.monitor.rrd import archetypes_by_entity
from pipeline.monitor.slots import Slots
from pipeline.monitor.tf import TfTree


def test_colorize_maps_range_to_viridis_and_nan_to_black():
    v = np.array([[0.0, 0.5, 1.0, np.nan]], dtype=np.float32)
    rgb = colorize(v)
    assert rgb.shape == (1, 4, 3) and rgb.dtype == np.uint8
    assert (rgb[0, 0] == VIRIDIS[0]).all() and (rgb[0, 2] == VIRIDIS[255]).all()
    assert (rgb[0, 3] == 0).all()
    assert colorize(np.full((2, 2), np.nan)).sum() == 0


def test_tf_tree_composes_chains_and_inverts():
    tf = TfTree()
    T_wc = fakes.camera_pose(0.8)
    T_ct = np.eye(4)
    T_ct[:3, 3] = [0.1, 0.0, 0.0]
    tf.set("world", "camera", T_wc)
    tf.set("camera", "tool", T_ct)
    assert np.allclose(tf.lookup("world", "tool"), T_wc @ T_ct)
    assert np.allclose(tf.lookup("tool", "world"), np.linalg.inv(T_wc @ T_ct))
    assert np.allclose(tf.lookup("world", "world"), np.eye(4))
    assert tf.lookup("world", "unknown") is None


def test_slots_keep_latest_and_count_skips():
    s = Slots(lambda k: 3 if k.startswith("log") else 1)
    for i in range(5):
        s.put("depth", i)
        s.put("log/x", i)
    assert s.take("depth") == 4 and s.take("depth") is None
    assert s.skipped["depth"] == 4 and s.received["depth"] == 5
    assert [s.take("log/x") for _ in range(3)] == [2, 3, 4]
    assert s.skipped["log/x"] == 2


def test_blueprint_columns_follow_topological_order():
    stages = [
        bp.Stage("hems", {"laundry/camera/depth": fakes.IMG}, {"laundry/hems/grasps": fakes.POSES,
                                                               "laundry/hems/likelihood": fakes.IMG}),
        bp.Stage("select", {"laundry/hems/grasps": fakes.POSES}, {}),
        bp.Stage("camera", {}, {"laundry/camera/depth": fakes.IMG, "laundry/camera/camera_info": fakes.INFO}),
    ]
    order = [s.node for s in bp.topological(stages)]
    assert order == ["camera", "hems", "select"]
    summary = dict(bp.layout_summary(bp.topological(stages)))
    assert summary["camera"] == ["Spatial3DView", "Spatial2DView"]
    assert summary["hems"] == ["Spatial3DView", "Spatial2DView"]
    assert summary["select"] == ["TimeSeriesView"]     # nothing visual: its health
    bp.build(bp.topological(stages))                   # builds without error


def _all_messages(st):
    w, h = 32, 24
    K = fakes.intrinsics(w, h)
    d = fakes.scene_depth(w, h, 0.0)
    cloud = fakes.backproject(d, K, stride=2)
    mm = np.nan_to_num(d * 1000, nan=0).astype(np.uint16)
    img16 = msgs.make("sensor_msgs/msg/Image", header=msgs.header(st, "camera"), height=h, width=w,
                      encoding="16UC1", step=2 * w, data=mm.view(np.uint8).reshape(-1))
    ks = msgs.make("laundry_msgs/msg/KeyStats", key="laundry/camera/depth", direction="out", rate_hz=10.0,
                   latency_ms=float("nan"))
    return [
        ("laundry/tf", msgs.tf_message([("world", "camera", fakes.camera_pose(), st)])),
        ("laundry/camera/camera_info", msgs.camera_info(K, w, h, st)),
        ("laundry/camera/depth", msgs.depth_image(d, st)),
        ("laundry/sensor/depth16", img16),
        ("laundry/wrinkles/entropy", msgs.depth_image(d * 3, st)),
        ("laundry/hems/mask", msgs.mono8_image((d > 0.75).astype(np.uint8), st)),
        ("laundry/wrinkles/cloud", msgs.point_cloud(cloud, st, "camera")),
        ("laundry/wrinkles/grasps", msgs.pose_array(fakes.grasp_poses(cloud, 4), st, "camera")),
        ("laundry/hems/elements", msgs.pose_array(np.zeros((0, 4, 4)), st, "camera")),
        ("laundry/wrinkles/splines", msgs.line_strips([cloud[:6], cloud[6:12]], st, "camera")),
        ("laundry/driver/joint_states", msgs.joint_state([f"j{i}" for i in range(3)], [0.1, 0.2, 0.3], None, st)),
        ("laundry/controller/task_errors", msgs.make("std_msgs/msg/Float64MultiArray", data=np.array([0.1, 0.2]))),
        ("laundry/_log/camera", msgs.make("rcl_interfaces/msg/Log", stamp=msgs.time_msg(st), level=30, name="camera",
                                          msg="hello")),
        ("laundry/_health/camera", msgs.make("laundry_msgs/msg/Health", stamp=msgs.time_msg(st), node="camera",
                                             status="ok", keys=[ks])),
        ("laundry/hems/status", msgs.status("no_hem_elements", "empty bin", st)),
        ("laundry/driver/gripper_state", msgs.make("std_msgs/msg/Bool", data=True)),
        ("laundry/executive/target", msgs.make("geometry_msgs/msg/PoseStamped", header=msgs.header(st, "camera"),
                                               pose=msgs.pose(np.eye(4)))),
        ("laundry/executive/target_velocity", msgs.make("geometry_msgs/msg/TwistStamped",
                                                        header=msgs.header(st, "world"))),
    ]


EXPECTED = {
    "/laundry/tf/camera": {"Transform3D", "TransformAxes3D"},
    "/laundry/camera/camera_info": {"Pinhole", "Transform3D"},
    "/laundry/camera/depth": {"DepthImage", "Pinhole", "Transform3D"},
    "/laundry/sensor/depth16": {"DepthImage", "Pinhole", "Transform3D"},
    "/laundry/wrinkles/entropy": {"Image", "Pinhole", "Transform3D"},
    "/laundry/hems/mask": {"SegmentationImage", "Pinhole", "Transform3D"},
    "/laundry/wrinkles/cloud": {"Points3D", "Transform3D"},
    "/laundry/wrinkles/grasps": {"Arrows3D", "Transform3D"},
    "/laundry/hems/elements": {"Arrows3D", "Transform3D"},
    "/laundry/wrinkles/splines": {"LineStrips3D", "Transform3D"},
    "/laundry/driver/joint_states/position/j0": {"Scalars"},
    "/laundry/controller/task_errors": {"Scalars", "SeriesLines"},
    "/laundry/_log/camera": {"TextLog"},
    "/laundry/_health/camera/out/camera/depth/rate_hz": {"Scalars"},
    "/laundry/_health/camera/status": {"TextLog"},
    "/laundry/hems/status": {"TextLog"},
    "/laundry/driver/gripper_state": {"Scalars"},
    "/laundry/executive/target": {"Transform3D", "TransformAxes3D"},
    "/laundry/executive/target_velocity/linear": {"Scalars", "SeriesLines"},
}


def test_every_type_maps_to_its_archetype(tmp_path):
    rec = rr.RecordingStream("laundry-test")
    rec.save(tmp_path / "t.rrd")
    m = Mapper(rec, "laundry", MapperParams(depth_key_words=("depth",)))
    st = time.time_ns()
    got = {k: m.log(k, msg.__msgtype__, msg) for k, msg in _all_messages(st)}
    assert got["laundry/camera/depth"] == "DepthImage"
    assert got["laundry/wrinkles/entropy"] == "Image"     # a score map, not a depth
    assert m.log("laundry/x/y", "std_msgs/msg/Empty", msgs.make("std_msgs/msg/Empty")) is None
    rec.flush()
    rec.disconnect()
    found = archetypes_by_entity(tmp_path / "t.rrd")
    for path, want in EXPECTED.items():
        assert want <= found.get(path, set()), f"{path}: {found.get(path)}"


def test_entity_paths_mirror_keys_with_escapes():
    assert entity("laundry/camera/depth") == "/laundry/camera/depth"
    assert entity("laundry/_health/camera") == "/laundry/_health/camera"
    assert entity("laundry/@x/y") == "/laundry/\\@x/y"


def test_grasps_are_placed_in_world_through_tf(tmp_path):
    rec = rr.RecordingStream("laundry-test")
    rec.save(tmp_path / "t.rrd")
    m = Mapper(rec)
    st = time.time_ns()
    m.log("laundry/tf", "tf2_msgs/msg/TFMessage", msgs.tf_message([("world", "camera", fakes.camera_pose(0.8), st)]))
    assert np.allclose(m.frame_pose("camera"), fakes.camera_pose(0.8))
    assert m.frame_pose("nowhere") is None
    rec.disconnect()


def test_monitor_subscribes_taps_not_streams():
    from pipeline.monitor.datapath import Monitor, MonitorParams

    rec = rr.RecordingStream("laundry-test")
    types = {"laundry/src/image": fakes.IMG, "laundry/relay/image": fakes.IMG, "laundry/tf": "tf2_msgs/msg/TFMessage"}
    # Streams only through their viewer taps (outside laundry/**, so a recorder never sees them).
    assert Monitor(rec, "laundry", MonitorParams(), types).subscription_keys() == [
        "_tap/laundry/**", "laundry/_health/*", "laundry/_log/*"]
    m = Monitor(rec, "laundry", MonitorParams.from_mapping({"exclude": ["/src/"]}), types)
    assert m.subscription_keys() == ["_tap/laundry/relay/image", "_tap/laundry/tf", "laundry/_health/*",
                                     "laundry/_log/*"]
    assert m.excluded("laundry/src/image") and not m.excluded("laundry/relay/image")


def test_status_levels_warn_on_trouble_only():
    from pipeline.monitor.mapping import status_level

    for code in ("ok", "starting", "ready", "pre_grasp", "lift", "done", "stats"):
        assert status_level(code) == "INFO", code
    for code in ("no_camera_info", "bad_frame", "no_bin", "over_wall", "poor_fit", "empty_bin", "error"):
        assert status_level(code) == "WARN", code


def test_the_rate_gives_way_to_a_busy_machine_and_comes_back():
    from pipeline.monitor.governor import BUSY_FREE_FRACTION, BusyGovernor, next_rate_scale

    scale, seen = 1.0, []
    for free in [0.5] * 3 + [0.05] * 8 + [0.5] * 8:
        scale = next_rate_scale(scale, free, min_scale=1 / 30)
        seen.append(scale)
    assert seen[:3] == [1.0, 1.0, 1.0]
    assert seen[3] == 0.5 and seen[10] == 1 / 30           # halves each period, floor at 1 Hz of 30
    assert seen[-1] == 1.0 and seen[11] == 2 / 30            # doubles back once the machine is free
    assert next_rate_scale(1.0, BUSY_FREE_FRACTION, 0.1) == 1.0
    # the real /proc/stat of this machine: a scale in range, updated at most every period
    g = BusyGovernor(30.0)
    t = time.monotonic()
    s1 = g.update(t + 1.0)
    assert 1 / 30 <= s1 <= 1.0
    assert g.update(t + 1.01) == s1
    assert BusyGovernor(0.0).min_scale == 1.0
