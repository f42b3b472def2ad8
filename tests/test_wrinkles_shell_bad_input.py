"""WrinkleGrasps shell on bad input, in process (a recording stand-in for the runtime): every frame
publishes a PoseArray (empty when there is nothing to grasp) and a clear status, never raises."""

import numpy as np
import pytest

from pipeline import msgs
from pipeline.node import Meta
from operators.wrinkles.node import WrinkleGrasps
from evaluation.wrinkles.scenes import SceneParams, render_scene


class Recorder:
    def __init__(self):
        self.published, self.statuses = [], []

    def publish(self, output, msg):
        self.published.append((output, msg))

    def set_status(self, code, detail=""):
        self.statuses.append((code, detail))

    def add_timer(self, period_s, callback):
        pass

    def request_stop(self):
        pass


@pytest.fixture(scope="module")
def scenes():
    return {"empty_bin": render_scene(SceneParams(ridges=[], cloth_extent_m=(0.0, 0.0))),
            "cloth_over_wall": render_scene(SceneParams(drape_width_m=0.15))}


def _run(depth_msg, K, frames=3):
    rec = Recorder()
    node = WrinkleGrasps("wrinkles", {}, rec)
    node.setup()
    h, w = 171, 224
    node.on_input("camera_info", msgs.camera_info(K, w, h, 1, "camera"), Meta("c", 0, 1, 1))
    for i in range(frames):
        node.on_input("depth", depth_msg, Meta("d", i, 1 + i, 1 + i))
    grasps = [m for o, m in rec.published if o == "grasps"]
    return rec, grasps


@pytest.mark.parametrize("case,status", [("empty_bin", "empty_bin"), ("nan", "no_valid_depth"),
                                         ("zeros_mm", "no_valid_depth"), ("no_bin", "no_bin"),
                                         ("cloth_over_wall", "cloth_over_wall")])
def test_bad_input_gives_status_and_pose_array(scenes, case, status):
    K = scenes["empty_bin"]["K"]
    if case in scenes:
        msg = msgs.depth_image(scenes[case]["depth_m"], 1, "camera")
    elif case == "nan":
        msg = msgs.depth_image(np.full((171, 224), np.nan, np.float32), 1, "camera")
    elif case == "zeros_mm":     # 16UC1, 0 = no data everywhere
        msg = msgs.make("sensor_msgs/msg/Image", header=msgs.header(1, "camera"), height=171, width=224,
                        encoding="16UC1", is_bigendian=0, step=448, data=np.zeros(171 * 448, np.uint8))
    else:                        # a wall (or the floor) filling the view: no bin
        msg = msgs.depth_image(np.full((171, 224), 0.8, np.float32), 1, "camera")
    rec, grasps = _run(msg, K)
    assert len(grasps) == 3 and len(rec.statuses) == 3, rec.statuses
    codes = {c for c, _ in rec.statuses}
    assert codes == {status}, rec.statuses
    assert all(d for _, d in rec.statuses)                    # a reason, not just a code
    n = [len(msgs.pose_matrices(g)) for g in grasps]
    if status == "cloth_over_wall":
        assert min(n) > 0                                      # still graspable, and says so
    else:
        assert max(n) == 0


def test_depth_before_camera_info_waits():
    rec = Recorder()
    node = WrinkleGrasps("wrinkles", {}, rec)
    node.setup()
    node.on_input("depth", msgs.depth_image(np.full((4, 4), 0.8, np.float32), 1, "camera"), Meta("d", 0, 1, 1))
    assert rec.statuses == [("no_camera_info", "waiting for camera_info")] and not rec.published
