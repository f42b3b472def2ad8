"""The recording core without Zenoh: writer, gaps, split, stamps, recovery, info, compare."""

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader

from pipeline import msgs
from pipeline.recording.compare import Tolerance, compare
from pipeline.recording.fileinfo import BadRecording, read_info, recover
from pipeline.recording.writer import RecordingError, RecordingWriter, WriterParams, select_topics, stamp_reader

T0 = 1_700_000_000_000_000_000


def f64(x):
    return msgs.encode(msgs.make("std_msgs/msg/Float64", data=float(x)))


def image(seed, stamp, shape=(48, 64)):
    arr = np.random.default_rng(seed).random(shape, dtype=np.float32)
    return msgs.encode(msgs.depth_image(arr, stamp, "camera"))


def write_some(path, n=50, params=None, skip=(), clock=None):
    kw = {"clock": clock} if clock else {}
    w = RecordingWriter(path, params or WriterParams(), {"graph_yaml": "name: t\n"}, count_leading_gaps=True, **kw)
    for i in range(1, n + 1):
        t = T0 + i * 10_000_000
        if i not in skip:
            w.write("laundry/cam/depth", "sensor_msgs/msg/Image", image(i, t + 1), t, (i, t, 7))
        w.write("laundry/src/value", "std_msgs/msg/Float64", f64(i), t + 5, (i, t, 9))
    return w, w.close()


def test_file_layout_schemas_times_stats(tmp_path):
    path = tmp_path / "a.mcap"
    w, files = write_some(path, skip=(3, 4))
    with open(path, "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        assert s.statistics.message_count == 98
        assert {c.topic: c.message_encoding for c in s.channels.values()} == {
            "laundry/cam/depth": "cdr", "laundry/src/value": "cdr"}
        sch = {x.name: x for x in s.schemas.values()}
        assert sch["sensor_msgs/msg/Image"].encoding == "ros2msg"
        assert sch["sensor_msgs/msg/Image"].data.decode() == msgs.msgdef("sensor_msgs/msg/Image")
        assert s.chunk_indexes and all(ci.message_index_offsets for ci in s.chunk_indexes)
        for _, ch, m in r.iter_messages():
            if ch.topic == "laundry/cam/depth":
                assert m.publish_time == m.log_time + 1          # header.stamp
            else:
                assert m.publish_time == m.log_time               # no header: receive time
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert meta["laundry.recording"]["graph_yaml"] == "name: t\n"
    stats = json.loads(meta["laundry.stats"]["laundry/cam/depth"])
    assert (stats["received"], stats["missed"]) == (48, 2)
    assert json.loads(meta["laundry.stats"]["laundry/src/value"])["missed"] == 0


def test_gaps_per_publisher_epoch_and_leading():
    from pipeline.recording.writer import ChannelStats

    c = ChannelStats("k", "t")
    for seq, epoch in [(1, 1), (2, 1), (5, 1), (1, 2), (2, 2), (6, 1)]:   # epoch 2: a restarted publisher
        c.note(10, (seq, 0, epoch), count_leading=True)
    assert (c.received, c.missed, c.publishers) == (6, 2, 2)
    late = ChannelStats("k", "t")
    late.note(10, (100, 0, 3), count_leading=False)   # attached to a running graph
    late.note(10, (101, 0, 3), count_leading=False)
    assert late.missed == 0
    lead = ChannelStats("k", "t")
    lead.note(10, (4, 0, 3), count_leading=True)
    assert lead.missed == 3


def test_stamp_reader_finds_header_and_stamp_fields():
    st = 1_234_567_890_123
    assert stamp_reader("sensor_msgs/msg/Image")(image(0, st)) == st
    log = msgs.encode(msgs.make("rcl_interfaces/msg/Log", stamp=msgs.time_msg(st), msg="x"))
    assert stamp_reader("rcl_interfaces/msg/Log")(log) == st
    assert stamp_reader("std_msgs/msg/Float64")(f64(1)) is None


def test_select_topics():
    ok = select_topics(["laundry/cam/.*", "laundry/_health/.*"], [".*/_health/scale"])
    assert ok("laundry/cam/depth") and ok("laundry/_health/cam")
    assert not ok("laundry/_health/scale") and not ok("laundry/src/value")
    assert select_topics([], [])("anything")


def test_split_by_size_and_duration(tmp_path):
    w, files = write_some(tmp_path / "s.mcap", n=60, params=WriterParams(split_size_mb=0.1))
    assert len(files) >= 3 and all(f.path.name.startswith("s_") for f in files)
    total = 0
    for f in files:
        info = read_info(f.path)
        assert info.indexed
        total += info.messages
        assert f.bytes < 0.1e6 + 20_000
    assert total == 120
    t = [0.0]

    def clock():
        t[0] += 0.05     # 20 writes per simulated second
        return t[0]

    w, files = write_some(tmp_path / "d.mcap", n=40, params=WriterParams(split_duration_s=1.0), clock=clock)
    assert len(files) >= 3
    assert sum(read_info(f.path).messages for f in files) == 80


def test_flush_period_closes_chunks(tmp_path):
    t = [0.0]

    def clock():
        t[0] += 0.1
        return t[0]

    w = RecordingWriter(tmp_path / "f.mcap", WriterParams(flush_period_s=0.5), clock=clock)
    for i in range(1, 21):
        w.write("laundry/src/value", "std_msgs/msg/Float64", f64(i), T0 + i, (i, 0, 1))
    # Without a close: what is on disk now is readable chunk by chunk.
    n = 0
    with open(tmp_path / "f.mcap", "rb") as f:
        with pytest.raises(EndOfFile):          # no end yet
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += 1
    assert n >= 15
    w.close()


def test_recover_truncated_file_keeps_every_complete_chunk(tmp_path):
    path = tmp_path / "full.mcap"
    write_some(path, n=200, params=WriterParams(chunk_size_bytes=50_000))
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    info = read_info(cut)
    assert not info.indexed and info.messages > 0
    r = recover(cut, tmp_path / "rec.mcap")
    assert r.messages == info.messages and r.stopped
    back = read_info(tmp_path / "rec.mcap")
    assert back.indexed and back.messages == r.messages
    # Kept messages are a prefix of the original, bytes equal.
    with open(path, "rb") as f:
        orig = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    with open(tmp_path / "rec.mcap", "rb") as f:
        kept = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert kept == orig[: len(kept)]
    assert back.metadata["laundry.recording"]["graph_yaml"] == "name: t\n"
    assert back.metadata["laundry.recovery"]["messages_kept"] == str(r.messages)


def test_corrupt_files_give_clear_errors(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(os.urandom(2000))
    with pytest.raises(BadRecording, match="not an MCAP file"):
        read_info(junk)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(b"\x89MCAP0\r\n" + os.urandom(3000))
    with pytest.raises(BadRecording, match="damaged"):
        read_info(damaged)
    with pytest.raises(BadRecording):
        read_info(tmp_path / "missing.mcap")
    for args in (["info", str(junk)], ["replay", str(damaged), "--connect", "tcp/127.0.0.1:9"],
                 ["recover", str(junk), "-o", str(tmp_path / "x.mcap")]):
        out = subprocess.run([sys.executable, "-m", "pipeline"] + args, capture_output=True, text=True, timeout=60)
        assert out.returncode == 2, out.stderr
        assert out.stderr.startswith("error: ") and "Traceback" not in out.stderr


def test_write_error_leaves_a_valid_file(tmp_path):
    """A file-size limit (like a full disk) stops the writer with a clear error; the file stays valid."""
    path = tmp_path / "limited.mcap"
    code = f"""
import resource, signal, sys
sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))
from tests.integration.test_recording_core import write_some
from pipeline.recording.writer import RecordingError, WriterParams
try:
    write_some({str(path)!r}, n=400, params=WriterParams(chunk_size_bytes=50_000))
except RecordingError as exc:
    print("ERROR", exc)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "ERROR cannot write recording" in out.stdout and "File too large" in out.stdout, out.stdout + out.stderr
    assert path.stat().st_size <= 300_000
    with open(path, "rb") as f:   # a complete MCAP: magic, records, data end, footer, magic
        n = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False))
    kept = int(out.stdout.split("keeps the ")[1].split()[0])
    assert n == kept > 0
    if "(closed with its index)" in out.stdout:
        assert read_info(path).indexed and read_info(path).messages == n
    assert recover(path, tmp_path / "r.mcap").messages == n


def test_unwritable_path_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RecordingError, match="cannot create recording"):
        RecordingWriter(blocker / "rec.mcap")


def test_compare_exact_close_and_different(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for path, eps, last in ((a, 0.0, 1.0), (b, 1e-9, 2.0)):
        w = RecordingWriter(path)
        for i in range(5):
            w.write("k/x", "std_msgs/msg/Float64", f64(i + (eps if i == 2 else 0.0) + (last if i == 4 else 0)),
                    T0 + i)
            w.write("k/img", "sensor_msgs/msg/Image", image(i, T0 + i), T0 + i)
        w.close()
    rows = {r.key: r for r in compare(a, b, ["k/x", "k/img"], Tolerance())}
    assert rows["k/img"].status == "equal" and rows["k/img"].equal == 5
    x = rows["k/x"]
    assert (x.equal, x.close, x.n_different, x.status) == (3, 1, 1, "differs")
    assert "message 4: msg.data: 5.0 != 6.0" in x.differences[0]


def test_pairing_by_stamp_and_by_best_shift():
    from pipeline.recording.compare import pair_messages

    a = [f64(v) for v in range(3, 20)]             # the recorded node missed inputs 0..2 and 20..21
    b = [f64(v) for v in range(0, 22)]
    pairs, missing, extra, how = pair_messages(a, b, "std_msgs/msg/Float64")
    assert (missing, extra) == (0, 5) and all(a[i] == b[j] for i, j in pairs) and how.startswith("order")
    a2 = a[:5] + a[6:]                            # and one dropped in the middle (keep-latest input)
    pairs, missing, extra, _ = pair_messages(a2, b, "std_msgs/msg/Float64")
    assert (missing, extra) == (0, 6) and all(a2[i] == b[j] for i, j in pairs)
    imgs = [image(i, T0 + i) for i in range(6)]
    pairs, missing, extra, how = pair_messages(imgs[2:5], imgs[::-1], "sensor_msgs/msg/Image")
    assert how == "header.stamp" and (missing, extra) == (0, 3)
    assert all(imgs[2:5][i] == imgs[::-1][j] for i, j in pairs)
    pairs, missing, extra, _ = pair_messages(imgs, imgs[:4], "sensor_msgs/msg/Image")
    assert (missing, extra) == (2, 0)


def test_index_in_place_gives_a_cut_file_its_summary(tmp_path):
    from pipeline.recording.fileinfo import index_in_place

    path = tmp_path / "full.mcap"
    write_some(path, n=200, params=WriterParams(chunk_size_bytes=50_000))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    before = read_info(cut)
    assert not before.indexed
    assert index_in_place(cut) == before.messages
    after = read_info(cut)
    assert after.indexed and after.messages == before.messages and after.chunks == before.chunks
    with open(cut, "rb") as f:
        r = make_reader(f, validate_crcs=True)
        assert sum(1 for _ in r.iter_messages()) == before.messages
        assert r.get_summary().statistics.message_count == before.messages


def test_plan_graph_replay_replaces_sources_and_runs_the_rest_live():
    from pipeline.graph import loads
    from pipeline.recording.cli import plan_graph_replay
    from pipeline.recording.replay import ReplayParams

    g = loads("""\
name: t
nodes:
  - id: src
    operator: pipeline.examples:Counter
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {x: src/value}
  - id: ext
    operator: pipeline.examples:Scale
    inputs: {x: /laundry/outside/x}
""")
    rec = {"laundry/src/value", "laundry/scale/y", "laundry/ext/y", "laundry/_health/src"}
    skip, replayed, regenerated = plan_graph_replay(g, rec, ReplayParams())
    assert skip == {"src", "ext"}          # ext: its input is neither recorded nor produced by the graph
    assert replayed == ["laundry/ext/y", "laundry/src/value"]
    assert regenerated == ["laundry/scale/y"]
    assert plan_graph_replay(g, rec, ReplayParams(), {"scale"})[0] == {"src", "scale", "ext"}
    # --replace stands in even for what the recording lacks: those keys stay silent.
    assert plan_graph_replay(g, {"laundry/src/value"}, ReplayParams(), {"scale"})[0] == {"src", "scale"}


SIM_LOOP = """\
name: loop
nodes:
  - id: camera
    operator: sim.world_node:SimWorld
    inputs: {ee_pose: arm/ee_pose}
  - id: wrinkles
    operator: operators.wrinkles.node:WrinkleGrasps
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
  - id: arm
    operator: robot.nodes:Driver
    inputs: {command: /laundry/cmd}
"""


def test_plan_replay_stands_in_for_a_source_that_listens_and_never_published_is_not_missing():
    """The simulated world's inputs (the arm) are optional: it is a source; an output its recorded
    health says it never published is not missing; one it published but the selection lacks is."""
    from pipeline.graph import loads
    from pipeline.recording.cli import plan_replay
    from pipeline.recording.replay import ReplayParams

    g = loads(SIM_LOOP)
    cam = ["laundry/camera/depth", "laundry/camera/camera_info", "laundry/tf", "laundry/camera/world_state"]
    whole = set(cam) | {"laundry/wrinkles/grasps", "laundry/arm/ee_pose", "laundry/_health/camera"}
    counts = {k: 10 for k in cam} | {"laundry/camera/grasp_outcome": 0}
    plan = plan_replay(g, whole, ReplayParams(), published=counts)
    assert plan.skip == {"camera", "arm"} and not plan.lacking        # arm: its input nothing feeds
    assert plan.replayed == sorted(cam + ["laundry/arm/ee_pose"])
    assert plan.regenerated == ["laundry/wrinkles/grasps"]
    # A recording without the node's health (sim record, a sensor, another tool): it holds what was sent.
    assert plan_replay(g, set(cam[:3]), ReplayParams()).skip == {"camera"}
    # Published (health says 10) but not selected: the recording cannot stand in for the camera.
    plan = plan_replay(g, whole - {"laundry/camera/world_state"}, ReplayParams(), published=counts)
    assert plan.lacking == {"camera": ["laundry/camera/world_state"]} and "camera" not in plan.skip
    plan = plan_replay(g, whole - {"laundry/camera/world_state"}, ReplayParams(), {"camera"}, published=counts)
    assert "camera" in plan.skip and plan.silent["camera"] == ["laundry/camera/world_state",
                                                               "laundry/camera/grasp_outcome"]
