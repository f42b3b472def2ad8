"""graphs/washer.yaml's perception half for real: the simulated world (washer scene, small cloth grid) -> the washer node,
every stream recorded to MCAP and read back with rosbags; and the node's up hint from tf."""

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import yaml
from rosbags.highlevel import AnyReader

from operators.washer.core import world_up_in_camera
from evaluation.washer.evaluate import pose_error, scene_truth
from operators.washer.geometry import WasherGeometry
from operators.washer.node import TfUpHint
from pipeline import msgs
from pipeline.testing import RunningGraph, wait_for

GRAPH = Path(__file__).parents[2] / "graphs" / "washer.yaml"
WASHER_KEYS = ("transform", "difference", "difference_map", "grasps", "status")


def test_tf_up_hint_pairs_each_frame_with_the_nearest_pose():
    h = TfUpHint(max_offset_ns=500_000_000)
    assert h.at(10**9) is None                               # nothing on tf yet
    level = np.eye(4)
    level[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]      # optical frame looking along world x
    tilted = level.copy()
    tilted[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]) @ level[:3, :3]   # rolled 90 deg about x
    h.add(10**9, level)
    h.add(2 * 10**9, tilted)
    assert np.allclose(h.at(10**9 + 10**8), [0, -1, 0])     # image up
    assert np.allclose(h.at(2 * 10**9), world_up_in_camera(tilted))
    assert h.at(4 * 10**9) is None                           # too far from any pose


def _node(g, nid):
    return next(n for n in g["nodes"] if n["id"] == nid)


def test_washer_graph_runs_and_records_pose_difference_and_recovery_poses(tmp_path):
    from sim.geometry import robot_from_sim
    from sim.scenes import make_scene

    g = yaml.safe_load(GRAPH.read_text())
    g["nodes"] = [n for n in g["nodes"] if n["id"] in ("camera", "washer")]   # the perception half, no arm
    cam, washer = _node(g, "camera"), _node(g, "washer")
    cam.pop("inputs", None)
    cache = tmp_path / "sim_cache"
    cam["params"].update(grid=[8, 12], cache_dir=str(cache), rate_hz=2)
    # The world's machine is scene seed's; give the washer node its dimensions, as graphs/washer.yaml does.
    scene = make_scene("washer", cam["params"]["seed"])
    sample = SimpleNamespace(scene=scene)
    machine = scene.params["washer"]
    washer["params"]["machine"] = {k: machine[k] for k in ("door_center_height_m", "door_radius_m")}
    T_robot_sim = robot_from_sim(cam["params"]["sim_origin_m"], cam["params"]["sim_yaw_rad"])
    rec = tmp_path / "washer.mcap"
    with RunningGraph(tmp_path, yaml.safe_dump(g), args=["--record", str(rec)]) as run:
        wait_for(lambda: (run.run_dir / "bus.json").read_text().strip(), 10, what="bus.json written")  # not atomic
        with run.tap("laundry/washer/status", "laundry_msgs/msg/Status") as tap:
            seen = []
            wait_for(lambda: seen.extend(m for _, m, _ in tap.drain()) or
                     sum(s.code == "ok" and "up from tf" in s.detail for s in seen) >= 2, 150,
                     what="two ok frames with the up hint from tf")
        assert run.stop() == 0, run.output

    got: dict = {}
    with AnyReader([rec]) as r:
        for c, _, raw in r.messages():
            got.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))
    for key in ["laundry/camera/depth", "laundry/camera/camera_info", "laundry/tf"] + \
               [f"laundry/washer/{k}" for k in WASHER_KEYS]:
        assert got.get(key), (key, sorted(got))

    T_world_camera = np.linalg.inv(T_robot_sim) @ msgs.transforms(got["laundry/tf"][-1])[("world", "camera")]
    T_true = scene_truth({"scene_params": sample.scene.params}, T_world_camera)
    door = WasherGeometry.from_dict(machine).door_center_m
    for t in got["laundry/washer/transform"]:
        assert t.header.frame_id == "camera" and t.child_frame_id == "washer"
        tr, q = t.transform.translation, t.transform.rotation
        T = np.eye(4)
        T[:3, :3] = msgs.matrix_from_quat([q.x, q.y, q.z, q.w])
        T[:3, 3] = [tr.x, tr.y, tr.z]
        rot_deg, err_m = pose_error(T, T_true, door)
        assert rot_deg < 2.0 and err_m < 0.005, (rot_deg, err_m)
    ok = [s for s in got["laundry/washer/status"] if s.code == "ok"]
    assert ok and all(float(re.search(r"fitness ([0-9.]+)", s.detail).group(1)) >= 0.5 for s in ok)
    stamp = msgs.stamp_ns(ok[-1].header)                    # the outputs of the last ok frame
    frame = {k: next(m for m in got[f"laundry/washer/{k}"] if msgs.stamp_ns(m.header) == stamp)
             for k in ("difference", "difference_map", "grasps")}
    diff = msgs.cloud_xyz(frame["difference"])
    assert len(diff) > 100
    dmap = msgs.depth_array(frame["difference_map"])
    assert dmap.shape == msgs.depth_array(got["laundry/camera/depth"][-1]).shape and np.isfinite(dmap).any()
    poses = msgs.pose_matrices(frame["grasps"])
    assert len(poses) > 0 and frame["grasps"].header.frame_id == "camera"
    # The best recovery pose lies on the segmented cloth.
    assert np.min(np.linalg.norm(diff - poses[0][:3, 3], axis=1)) < 0.02
