"""A node that publishes a received message again: unchanged ones go out as the bytes they came
in, changed ones are encoded again (real processes over real Zenoh)."""

import time

import numpy as np
import pytest

from pipeline import msgs
from pipeline.testing import RunningGraph, wait_for


def _image(frame_id="camera"):
    arr = np.random.default_rng(0).random((120, 640), dtype=np.float32)
    return msgs.decode(bytes(msgs.encode(msgs.depth_image(arr, time.time_ns(), frame_id))), "sensor_msgs/msg/Image")


def test_parts_see_every_reassigned_field():
    m = _image()
    before = msgs.parts(m)
    assert msgs.same_parts(before, msgs.parts(m))
    m.header.frame_id = "other"
    assert not msgs.same_parts(before, msgs.parts(m))
    m2 = _image()
    before = msgs.parts(m2)
    m2.header.stamp.sec += 1
    assert not msgs.same_parts(before, msgs.parts(m2))
    # a decoded array is a read-only view of the received bytes: its contents cannot change
    assert not m2.data.flags.writeable


def test_parts_give_up_on_writeable_arrays_and_big_trees():
    built = msgs.depth_image(np.zeros((4, 4), np.float32), 0)
    assert msgs.parts(built) is None           # a writeable array could change in place
    poses = msgs.pose_array(np.tile(np.eye(4), (50, 1, 1)), 0, "world")
    assert msgs.parts(poses) is None           # more objects than the limit: encode instead


@pytest.mark.parametrize("shm_min_bytes", ["0", "65536"])   # explicit shared memory off / on
def test_relay_forwards_unchanged_bytes_and_encodes_changed_messages(tmp_path, shm_min_bytes):
    g = """\
name: fwd
nodes:
  - id: src
    operator: pipeline.examples:BytesSource
    params: {size_bytes: 307200, rate_hz: 20}
  - id: relay
    operator: pipeline.examples:Relabel
    inputs: {image: src/image}
    params: {every: 2, frame_id: relabelled}
"""
    with RunningGraph(tmp_path, g, env={"LAUNDRY_SHM_MIN_BYTES": shm_min_bytes}) as run:
        src = run.tap("laundry/src/image")
        out = run.tap("laundry/relay/image")
        wait_for(lambda: out.q.qsize() >= 12, 30, what="12 relayed images")
        time.sleep(0.3)
        sent = {}
        for _, data, _att in src.drain():
            sent[msgs.stamp_ns(msgs.decode(data, "sensor_msgs/msg/Image"))] = data
        got = [(d, msgs.decode(d, "sensor_msgs/msg/Image")) for _, d, _ in out.drain()]
    frames = [m.header.frame_id for _, m in got]
    assert "relabelled" in frames and "camera" in frames     # the changed ones carry the change
    checked = 0
    for data, m in got:
        ref = sent.get(msgs.stamp_ns(m))
        if ref is None:
            continue
        checked += 1
        if m.header.frame_id == "camera":
            assert data == ref                               # unchanged: the very bytes sent
        else:
            assert np.array_equal(np.asarray(m.data), np.asarray(msgs.decode(ref, "sensor_msgs/msg/Image").data))
    assert checked >= 6
