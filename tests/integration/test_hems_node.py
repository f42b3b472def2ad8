"""The HemGrasps shell over real Zenoh between real processes."""

import numpy as np
import pytest

from operators.hems import core
from operators.hems.database import save_database, train
from evaluation.hems.scenes import make_towel_scene, save_scenes
from pipeline import bus, msgs
from pipeline.testing import RunningGraph, wait_for

GRAPH = """\
name: hems
nodes:
  - id: hems
    operator: operators.hems.node:HemGrasps
    params: {{database: {db}, transfer: "{transfer}"}}
    inputs: {{depth: /laundry/test/depth, camera_info: /laundry/test/camera_info}}
"""


def put(session, key, msg, typename):
    session.put(key, bytes(msgs.encode(msg, typename)), encoding=bus.encoding(typename))


@pytest.mark.parametrize("transfer", ["", "local"])
def test_hem_grasps_over_zenoh(tmp_path, transfer):
    save_scenes(tmp_path / "scenes", range(6))
    db_path = tmp_path / "hems_db.npz"
    save_database(train(tmp_path / "scenes", core.HemParams(n_clusters=20, coarse_clusters=5,
                                                             max_pairs_for_clustering=2000)), db_path)
    scene = make_towel_scene(77)
    H, W = scene["depth_m"].shape
    with RunningGraph(tmp_path, GRAPH.format(db=db_path, transfer=transfer)) as run:
        s = run.session()
        with run.tap("laundry/hems/grasps", "geometry_msgs/msg/PoseArray") as grasps, \
                run.tap("laundry/hems/likelihood", "sensor_msgs/msg/Image") as like, \
                run.tap("laundry/hems/elements", "geometry_msgs/msg/PoseArray") as elements, \
                run.tap("laundry/hems/match", "std_msgs/msg/String") as match:
            stamp = 123_456_789

            def answered():
                put(s, "laundry/test/camera_info", msgs.camera_info(scene["K"], W, H, stamp), "sensor_msgs/msg/CameraInfo")
                put(s, "laundry/test/depth", msgs.depth_image(scene["depth_m"], stamp), "sensor_msgs/msg/Image")
                return not grasps.q.empty()

            wait_for(answered, 90, interval=1.0, what="grasps from the hems node")
            _, pa, _ = grasps.next(timeout=10)
            assert msgs.stamp_ns(pa) == stamp and pa.header.frame_id == "camera"
            G = msgs.pose_matrices(pa)
            assert G.shape == (5, 4, 4)
            _, img, _ = like.next(timeout=10)
            L = msgs.float_array(img)
            assert L.shape == (H, W) and 0 <= L.min() and L.max() <= 1
            _, el, _ = elements.next(timeout=10)
            assert len(el.poses) > 50
            _, m, _ = match.next(timeout=10)
            assert m.data.startswith("scene_")
        assert run.stop() == 0
