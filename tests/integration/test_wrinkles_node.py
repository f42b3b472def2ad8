"""The WrinkleGrasps shell through real Zenoh between real processes."""

import os
from pathlib import Path

import numpy as np

from operators.wrinkles.core import WrinkleParams
from operators.wrinkles.node import WrinkleGrasps
from pipeline import msgs
from pipeline.testing import RunningGraph

GRAPH = """\
name: wrinkles_test
nodes:
  - id: camera
    operator: evaluation.wrinkles.scenes:SyntheticBinCamera
    params: {rate_hz: 4, seed: -1}
  - id: wrinkles
    operator: operators.wrinkles.node:WrinkleGrasps
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
    params: {seed_resolution_m: 0.02, selection: height}
"""


def test_every_core_param_is_a_node_param():
    import dataclasses

    from geometry.gripper import ParallelGripper

    names = {f.name for f in dataclasses.fields(WrinkleParams) if f.name != "gripper"}
    names |= {f"gripper_{f.name}" for f in dataclasses.fields(ParallelGripper)}   # the gripper's fields, flattened
    names |= {"fuse_frames", "scene_change_m", "scene_change_share"}   # the node's own: frame fusion before the core
    assert names == set(WrinkleGrasps.params)
    assert WrinkleGrasps.params["gripper_opening_m"].unit == "m"
    assert WrinkleGrasps.params["seed_resolution_m"].unit == "m"
    assert WrinkleGrasps.params["max_turn_rad"].unit == "rad"


def test_graph_publishes_ranked_grasps(tmp_path):
    # the node processes must import this checkout's operators package (cwd is tmp_path)
    root = str(Path(__file__).resolve().parents[2])
    env = {"PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)}
    with RunningGraph(tmp_path, GRAPH, env=env) as run:
        with run.tap("laundry/wrinkles/grasps", "geometry_msgs/msg/PoseArray") as grasps, \
                run.tap("laundry/wrinkles/entropy", "sensor_msgs/msg/Image") as entropy, \
                run.tap("laundry/wrinkles/splines", "visualization_msgs/msg/MarkerArray") as splines:
            _, pa, _ = grasps.next(timeout=60)
            _, ent, _ = entropy.next(timeout=30)
            _, ma, _ = splines.next(timeout=30)
    T = msgs.pose_matrices(pa)
    assert pa.header.frame_id == "camera" and len(T) >= 4
    assert np.allclose(T[:, :3, 2] @ [0, 0, 1], 1.0, atol=0.05)      # approach: down into the bin
    assert np.all(np.diff(T[:, 2, 3]) >= -1e-9)     # selection: height (the paper) -> highest (closest to camera) first
    e = msgs.float_array(ent)
    assert e.shape == (171, 224) and np.nanmax(e) > 0.1
    assert len(msgs.strips_from_markers(ma)) >= 2


def test_project_camera_files_source_drives_wrinkles(tmp_path):
    """The project's camera operator (files source, sim-format npz) feeding WrinkleGrasps."""
    from evaluation.wrinkles.scenes import SceneParams, render_scene

    frames = tmp_path / "frames"
    frames.mkdir()
    np.savez_compressed(frames / "scene_00000.npz", **render_scene(SceneParams(seed=4)))
    graph = f"""\
name: wrinkles_files
nodes:
  - id: camera
    operator: operators.camera:Camera
    params: {{source: files, path: "{frames}", rate_hz: 4}}
  - id: wrinkles
    operator: operators.wrinkles.node:WrinkleGrasps
    inputs: {{depth: camera/depth, camera_info: camera/camera_info}}
"""
    root = str(Path(__file__).resolve().parents[2])
    env = {"PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)}
    with RunningGraph(tmp_path, graph, env=env) as run:
        with run.tap("laundry/wrinkles/grasps", "geometry_msgs/msg/PoseArray") as grasps:
            _, pa, _ = grasps.next(timeout=60)
    assert len(pa.poses) >= 4
