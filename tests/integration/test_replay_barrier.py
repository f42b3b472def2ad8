"""Replay into perception graphs: real node processes over real Zenoh, recordings written as MCAP by
the project's writer and read back with rosbags.

- paired inputs: a one-frame recording, its keys in every order, gives that frame's output from
  every perception node (wrinkles, hems, washer);
- ``--rate 0``: every frame of a 16-frame recording is answered, though the wrinkle node's inputs
  keep only the latest message (queue 1): the replayer waits for each message to be handled.
"""

import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from pipeline import msgs
from pipeline.recording.writer import RecordingWriter

ROOT = Path(__file__).resolve().parents[2]
PY = [sys.executable, "-m", "pipeline"]
SAMPLE = ROOT / "recordings" / "sample-bin.mcap"
KEYS = {"depth": ("laundry/camera/depth", "sensor_msgs/msg/Image"),
        "camera_info": ("laundry/camera/camera_info", "sensor_msgs/msg/CameraInfo"),
        "tf": ("laundry/tf", "tf2_msgs/msg/TFMessage")}
T0 = 1_800_000_000_000_000_000

CAMERA = """\
name: perception
nodes:
  - id: camera
    operator: operators.camera:Camera
  - id: wrinkles
    operator: operators.wrinkles.node:WrinkleGrasps
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
    params: {seed_resolution_m: 0.02}
"""
ALL = CAMERA + """\
  - id: hems
    operator: operators.hems.node:HemGrasps
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
  - id: washer
    operator: operators.washer.node:WasherRecovery
    inputs: {depth: camera/depth, camera_info: camera/camera_info, tf: /laundry/tf}
"""


def env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p))


def sample_frames():
    """The sample recording's camera frames: {name: decoded message} per frame."""
    frames = {}
    with open(SAMPLE, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=True):
            name = next((n for n, (k, _) in KEYS.items() if k == ch.topic), None)
            if name:
                frames.setdefault(m.log_time, {})[name] = msgs.decode(m.data, KEYS[name][1])
    return [frames[t] for t in sorted(frames)]


def restamp(msg, stamp):
    if hasattr(msg, "transforms"):
        for ts in msg.transforms:
            ts.header.stamp = msgs.time_msg(stamp)
    else:
        msg.header.stamp = msgs.time_msg(stamp)
    return msg


def write_recording(path, n_frames, order):
    """``n_frames`` camera frames, frame i stamped ``T0 + i * 0.2 s``, each frame's keys written in
    ``order`` 1 ms apart; returns the stamps."""
    frames = sample_frames()
    w = RecordingWriter(path)
    stamps = []
    for i in range(n_frames):
        st = T0 + i * 200_000_000
        stamps.append(st)
        for j, name in enumerate(order):
            key, typename = KEYS[name]
            data = msgs.encode(restamp(frames[i % len(frames)][name], st), typename)
            w.write(key, typename, bytes(data), st + j * 1_000_000, (i + 1, st, 7))
    w.close()
    return stamps


def read_back(path):
    """[(topic, header stamp)] in log-time order, read with rosbags (an independent reader)."""
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([Path(path)]) as r:
        for conn, _t, raw in r.messages():
            if "/_" in conn.topic:           # the framework's own keys (health, logs, acks)
                continue
            m = r.deserialize(raw, conn.msgtype)
            h = m.transforms[0].header if conn.topic == "laundry/tf" else getattr(m, "header", None)
            out.append((conn.topic, h.stamp.sec * 1_000_000_000 + h.stamp.nanosec if h else None))
    return out


def replay(tmp_path, rec, graph_text, *args, timeout=600):
    g = tmp_path / "graph.yaml"
    g.write_text(graph_text)
    out = subprocess.run(PY + ["replay", str(rec), "--graph", str(g), "--run-dir", str(tmp_path / "run"), *args],
                         capture_output=True, text=True, timeout=timeout, cwd=tmp_path, env=env())
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-4000:]
    return out.stdout, read_back(tmp_path / "run" / "replay.mcap")


@pytest.mark.parametrize("order", list(itertools.permutations(["depth", "camera_info", "tf"])),
                         ids="-".join)
def test_one_frame_in_any_key_order_is_answered(tmp_path, order):
    rec = tmp_path / "one.mcap"
    (stamp,) = write_recording(rec, 1, order)
    assert [t for t, _ in read_back(rec)] == [KEYS[n][0] for n in order]
    stdout, new = replay(tmp_path, rec, CAMERA, "--rate", "0")
    assert "stands in for camera; live nodes: wrinkles" in stdout
    assert [st for t, st in new if t == "laundry/wrinkles/grasps"] == [stamp], stdout[-3000:]


def test_one_frame_depth_first_is_answered_by_every_perception_node(tmp_path):
    """The order that lost the frame before: depth first, its camera_info after it."""
    rec = tmp_path / "one.mcap"
    (stamp,) = write_recording(rec, 1, ("depth", "tf", "camera_info"))
    stdout, new = replay(tmp_path, rec, ALL, "--rate", "0")
    assert "stands in for camera; live nodes: wrinkles, hems, washer" in stdout
    for key in ("laundry/wrinkles/grasps", "laundry/hems/grasps", "laundry/washer/status"):
        assert [st for t, st in new if t == key] == [stamp], (key, stdout[-3000:])


def test_rate_0_answers_every_frame_whatever_the_input_queue(tmp_path):
    rec = tmp_path / "sixteen.mcap"
    stamps = write_recording(rec, 16, ("depth", "camera_info", "tf"))
    assert len(read_back(rec)) == 48
    stdout, new = replay(tmp_path, rec, CAMERA, "--rate", "0")
    assert "each message handled by the live nodes before the next" in stdout
    assert "replayed 48 messages" in stdout and "every one handled" in stdout, stdout[-3000:]
    assert [st for t, st in new if t == "laundry/wrinkles/grasps"] == stamps
