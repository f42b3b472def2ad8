"""WasherRecovery in a real graph: real processes over real Zenoh, fed by a synthetic washer camera."""

import numpy as np

from pipeline import msgs
from pipeline.testing import RunningGraph, wait_for

GRAPH = """\
name: washer-test
nodes:
  - id: camera
    operator: operators.washer.node:SyntheticWasherCamera
    params: {{rate_hz: 2, seed: 5, with_cloth: {cloth}, blank: {blank}}}
  - id: washer
    operator: operators.washer.node:WasherRecovery
    params: {{min_fused_frames: {fused}}}
    inputs: {{depth: camera/depth, camera_info: camera/camera_info}}
"""


def collect(run, key, typename, n, timeout=90):
    wait_for(lambda: (run.run_dir / "bus.json").read_text().strip(), 10, what="bus.json written")  # not atomic
    out = []
    with run.tap(key, typename) as tap:
        wait_for(lambda: out.extend(m for _, m, _ in tap.drain()) or len(out) >= n, timeout, what=f"{n} on {key}")
    return out


def test_graph_publishes_pose_difference_and_ranked_grasps(tmp_path):
    with RunningGraph(tmp_path, GRAPH.format(cloth="true", blank="false", fused=1)) as run:
        wait_for(lambda: (run.run_dir / "bus.json").read_text().strip(), 10, what="bus.json written")  # not atomic
        with run.tap("laundry/washer/grasps", "geometry_msgs/msg/PoseArray") as g, \
                run.tap("laundry/washer/transform", "geometry_msgs/msg/TransformStamped") as tf, \
                run.tap("laundry/washer/difference", "sensor_msgs/msg/PointCloud2") as dif:
            st = collect(run, "laundry/washer/status", "laundry_msgs/msg/Status", 3)
            grasps = [m for _, m, _ in g.drain()] or [g.next(timeout=30)[1]]
            t = tf.next(timeout=30)[1]
            d = dif.next(timeout=30)[1]
        assert run.stop() == 0
    # A depth frame that arrives before the first camera_info waits for it (paired inputs): every frame is ok.
    assert all(s.code == "ok" for s in st), \
        [(s.code, s.detail) for s in st]
    P = msgs.pose_matrices(grasps[-1])
    assert len(P) > 0 and grasps[-1].header.frame_id == "camera"
    assert t.header.frame_id == "camera" and t.child_frame_id == "washer"
    assert 0.4 < t.transform.translation.z < 1.2           # the machine is in front of the camera
    assert len(msgs.cloud_xyz(d)) > 100
    assert st[-1].header.stamp.sec > 0                      # the camera frame's stamp is carried through


def test_graph_reports_no_cloth_and_bad_depth_without_crashing(tmp_path):
    with RunningGraph(tmp_path, GRAPH.format(cloth="false", blank="false", fused=1)) as run:
        st = collect(run, "laundry/washer/status", "laundry_msgs/msg/Status", 2)
        assert run.stop() == 0
    assert {s.code for s in st} == {"no_misplaced_cloth"}, [(s.code, s.detail) for s in st]
    (tmp_path / "b").mkdir()
    with RunningGraph(tmp_path / "b", GRAPH.format(cloth="true", blank="true", fused=1)) as run:
        st = collect(run, "laundry/washer/status", "laundry_msgs/msg/Status", 3)
        assert run.stop() == 0
    assert {s.code for s in st} == {"no_valid_depth"}
    assert "restarting" not in run.output


def test_grasps_held_back_until_enough_frames_of_the_view_are_fused(tmp_path):
    import re

    with RunningGraph(tmp_path, GRAPH.format(cloth="true", blank="false", fused=3)) as run:
        wait_for(lambda: (run.run_dir / "bus.json").read_text().strip(), 10, what="bus.json written")  # not atomic
        seen, grasps = [], []
        with run.tap("laundry/washer/status", "laundry_msgs/msg/Status") as st, \
                run.tap("laundry/washer/grasps", "geometry_msgs/msg/PoseArray") as g:
            wait_for(lambda: seen.extend(m for _, m, _ in st.drain()) or sum(s.code == "ok" for s in seen) >= 2, 120,
                     what="two ok frames")
            grasps = [m for _, m, _ in g.drain()]
        assert run.stop() == 0
    codes = [s.code for s in seen]
    before = codes[:codes.index("ok")]          # the first frames of the view (the tap may miss the very first)
    assert before and set(before) == {"fusing"} and len(before) <= 2, [(s.code, s.detail) for s in seen]
    assert all(re.search(r"[12] of 3 frames fused, grasps held back", s.detail) for s in seen if s.code == "fusing")
    assert all(int(re.search(r"(\d+) frames fused", s.detail).group(1)) >= 3 for s in seen if s.code == "ok")
    by_stamp = {msgs.stamp_ns(m.header): len(m.poses) for m in grasps}
    for s in seen:                      # a held-back frame's grasps are empty, an ok frame's are not
        n = by_stamp.get(msgs.stamp_ns(s.header))
        assert n is None or (n == 0) == (s.code == "fusing")
