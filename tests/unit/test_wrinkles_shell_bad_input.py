"""WrinkleGrasps shell on bad input, in process (a recording stand-in for the runtime): every frame
publishes a PoseArray (empty when there is nothing to grasp) and a clear status, never raises."""

import numpy as np
import pytest

from pipeline import msgs
from pipeline.node import Meta
from pipeline.pairing import Pairer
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


def _feed(node, pairer, name, msg, meta):
    """What the runtime does with a decoded message: pairing, then the handler."""
    for n, m, mt in pairer.offer(name, msg, meta):
        node.on_input(n, m, mt)


def _run(depth_msg, K, frames=3):
    rec = Recorder()
    node = WrinkleGrasps("wrinkles", {}, rec)
    node.setup()
    pairer = Pairer(WrinkleGrasps.inputs)
    h, w = 171, 224
    _feed(node, pairer, "camera_info", msgs.camera_info(K, w, h, 1, "camera"), Meta("c", 0, 1, 1))
    for i in range(frames):
        _feed(node, pairer, "depth", depth_msg, Meta("d", i, 1 + i, 1 + i))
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


def test_depth_before_camera_info_waits_for_it(scenes):
    """A depth frame that arrives before any camera_info is held, and answered once it comes."""
    rec = Recorder()
    node = WrinkleGrasps("wrinkles", {}, rec)
    node.setup()
    pairer = Pairer(WrinkleGrasps.inputs)
    sc = scenes["cloth_over_wall"]
    _feed(node, pairer, "depth", msgs.depth_image(sc["depth_m"], 7, "camera"), Meta("d", 1, 7, 7))
    assert not rec.published and not rec.statuses
    _feed(node, pairer, "camera_info", msgs.camera_info(sc["K"], 224, 171, 7, "camera"), Meta("c", 1, 7, 7))
    grasps = [m for o, m in rec.published if o == "grasps"]
    assert len(grasps) == 1 and msgs.stamp_ns(grasps[0]) == 7 and len(grasps[0].poses) > 0


def test_static_frames_are_fused_until_the_scene_changes(scenes):
    """Frames of a static view are fused (param fuse_frames, per-pixel median); a moved scene starts anew."""
    sc = scenes["cloth_over_wall"]
    rec = Recorder()
    node = WrinkleGrasps("wrinkles", {"fuse_frames": 3}, rec)
    node.setup()
    pairer = Pairer(WrinkleGrasps.inputs)
    _feed(node, pairer, "camera_info", msgs.camera_info(sc["K"], 224, 171, 1, "camera"), Meta("c", 0, 1, 1))
    rng = np.random.default_rng(0)
    frames = [sc["depth_m"] + rng.normal(0.0, 0.006, sc["depth_m"].shape).astype(np.float32) for _ in range(4)]
    moved = sc["depth_m"].copy()
    moved[:, :100] -= 0.2                       # something 20 cm nearer over half the view
    for i, d in enumerate(frames + [moved]):
        _feed(node, pairer, "depth", msgs.depth_image(d, 2 + i, "camera"), Meta("d", i, 2 + i, 2 + i))
    used = [d.split("; ")[-2] for _, d in rec.statuses]
    assert used == ["1 frame", "2 frames", "3 frames", "3 frames", "1 frame"], rec.statuses
