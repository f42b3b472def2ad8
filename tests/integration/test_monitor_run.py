"""The monitor over real Zenoh: ``laundry run --rerun save``, ``laundry monitor``, ``laundry view``."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from pipeline import graph, msgs
from pipeline.monitor import fakes
from pipeline.monitor.launch import default_mode, monitor_extra
from pipeline.monitor.rrd import archetypes_by_entity, has_blueprint
from pipeline.testing import RunningGraph, wait_for

# Declared out of data-flow order on purpose: the blueprint sorts stages topologically.
GRAPH = """\
name: fake
rerun: {max_rate_hz: 20}
nodes:
  - id: wrinkles
    operator: pipeline.monitor.fakes:FakeWrinkles
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
  - id: hems
    operator: pipeline.monitor.fakes:FakeHems
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
  - id: camera
    operator: pipeline.monitor.fakes:FakeCamera
    params: {width: 32, height: 24, rate_hz: 8}
  - id: driver
    operator: pipeline.monitor.fakes:FakeDriver
    params: {rate_hz: 10}
"""

STAGE_ENTITIES = {
    "/laundry/camera/depth": "DepthImage",
    "/laundry/camera/camera_info": "Pinhole",
    "/laundry/tf/camera": "Transform3D",
    "/laundry/wrinkles/grasps": "Arrows3D",
    "/laundry/wrinkles/cloud": "Points3D",
    "/laundry/wrinkles/entropy": "Image",
    "/laundry/wrinkles/splines": "LineStrips3D",
    "/laundry/hems/grasps": "Arrows3D",
    "/laundry/hems/elements": "Arrows3D",
    "/laundry/hems/likelihood": "Image",
    "/laundry/hems/mask": "SegmentationImage",
    "/laundry/driver/joint_states/position/panda_joint1": "Scalars",
    "/laundry/driver/task_errors": "Scalars",
    "/laundry/_monitor/skipped": "Scalars",
}
LAST_KEYS = ["laundry/hems/grasps", "laundry/wrinkles/splines", "laundry/driver/task_errors"]


def wait_for_traffic(run, keys=LAST_KEYS, n=3, health_nodes=("camera", "hems", "wrinkles", "driver")):
    taps = [run.tap(k) for k in keys]
    health = run.tap("laundry/_health/*")
    try:
        counts = {k: 0 for k in keys}
        seen = set()

        def enough():
            for k, t in zip(keys, taps):
                counts[k] += len(t.drain())
            seen.update(key.rsplit("/", 1)[-1] for key, _m, _a in health.drain())
            return all(c >= n for c in counts.values()) and set(health_nodes) <= seen
        wait_for(enough, 90, interval=0.2, what=f"traffic on {keys} and health of {health_nodes}")
    finally:
        for t in taps + [health]:
            t.close()


def check_stages(found, logs=True, monitor=True):
    for path, arch in STAGE_ENTITIES.items():
        if not monitor and "_monitor" in path:
            continue
        assert arch in found.get(path, set()), f"{path}: want {arch}, found {found.get(path)}"
    for node in ("camera", "hems", "wrinkles", "driver"):
        assert any(p.startswith(f"/laundry/_health/{node}/") and "Scalars" in a for p, a in found.items()), node
    if logs:   # nodes log their start-up line, before a monitor that attaches later is there
        assert any(p.startswith("/laundry/_log/") and "TextLog" in a for p, a in found.items())


def test_rerun_save_run_logs_every_stage_with_its_archetype(tmp_path):
    rrd = tmp_path / "live.rrd"
    with RunningGraph(tmp_path, GRAPH, args=["--rerun", "save", str(rrd)]) as run:
        wait_for_traffic(run)
        assert run.stop(timeout=60) == 0, run.output
    assert "MONITOR_REPORT" in run.output, run.output
    check_stages(archetypes_by_entity(rrd))
    assert has_blueprint(rrd)
    report = json.loads((tmp_path / "run" / "monitor-report.json").read_text())
    assert report["logged"] > 0 and report["received"] >= report["logged"]
    assert report["skipped"] == sum(v["skipped"] for v in report["keys"].values())
    assert not report["log_errors"]
    stages = json.loads((tmp_path / "run" / "monitor-stages.json").read_text())
    assert [s["node"] for s in stages][:3] == ["camera", "wrinkles", "hems"]


def test_laundry_monitor_attaches_to_a_running_graph(tmp_path):
    rrd = tmp_path / "attached.rrd"
    with RunningGraph(tmp_path, GRAPH) as run:
        mon = subprocess.Popen([sys.executable, "-m", "pipeline", "monitor", "--run", str(run.run_dir),
                                "--rerun", "save", str(rrd)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, cwd=tmp_path)
        try:
            wait_for(lambda: rrd.exists() or mon.poll() is not None, 60, what="monitor started")
            time.sleep(0.5)
            wait_for_traffic(run)
            # The monitor's work (the Rerun SDK's threads, the logging thread) runs at the lowest
            # priority; its main thread (waits for the stop) and Zenoh's receive threads do not.
            nice = {}
            for t in os.listdir(f"/proc/{mon.pid}/task"):
                comm = Path(f"/proc/{mon.pid}/task/{t}/comm").read_text().strip()
                nice.setdefault(comm, set()).add(os.getpriority(os.PRIO_PROCESS, int(t)))
            assert os.getpriority(os.PRIO_PROCESS, mon.pid) == 0, nice
            assert nice["ChunkBatcher::c"] == {19} and nice["RecordingStream"] == {19}, nice
            assert 19 in nice["python"], nice                  # the logging thread
        finally:
            mon.send_signal(subprocess.signal.SIGINT)
            out = mon.communicate(timeout=30)[0]
    assert mon.returncode == 0, out
    assert "4 stages in the blueprint" in out, out
    check_stages(archetypes_by_entity(rrd), logs=False)


def _write_mcap(path: Path, n_frames: int = 4, graph_yaml: str = "") -> int:
    """A small ros2-profile MCAP of the fake stages (as the recorder writes: topic = key, schema = type)."""
    w, h = 32, 24
    K = fakes.intrinsics(w, h)
    t0 = 1_700_000_000_000_000_000
    count = 0
    with open(path, "wb") as f:
        wr = Writer(f, compression=CompressionType.NONE, chunk_size=4096)
        wr.start(profile="ros2", library="test")
        if graph_yaml:
            wr.add_metadata("laundry.recording", {"namespace": "laundry", "graph_yaml": graph_yaml})
        schemas, channels = {}, {}

        def put(topic, msg, t):
            nonlocal count
            typename = msg.__msgtype__
            if typename not in schemas:
                schemas[typename] = wr.register_schema(typename, "ros2msg", msgs.msgdef(typename).encode())
            if topic not in channels:
                channels[topic] = wr.register_channel(topic, "cdr", schemas[typename])
            wr.add_message(channels[topic], log_time=t + 1000, publish_time=t, data=bytes(msgs.encode(msg)))
            count += 1

        for i in range(n_frames):
            st = t0 + i * 100_000_000
            d = fakes.scene_depth(w, h, i * 0.1)
            cloud = fakes.backproject(d, K, stride=2)
            put("laundry/tf", msgs.tf_message([("world", "camera", fakes.camera_pose(), st)]), st)
            put("laundry/camera/camera_info", msgs.camera_info(K, w, h, st), st)
            put("laundry/camera/depth", msgs.depth_image(d, st), st)
            put("laundry/wrinkles/cloud", msgs.point_cloud(cloud, st, "camera"), st)
            put("laundry/wrinkles/grasps", msgs.pose_array(fakes.grasp_poses(cloud, 3), st, "camera"), st)
            put("laundry/hems/likelihood", msgs.depth_image(d * 0.5, st), st)
            put("laundry/driver/joint_states", msgs.joint_state(["a", "b"], [0.1 * i, 0.2], None, st), st)
            put("laundry/_log/camera", msgs.make("rcl_interfaces/msg/Log", stamp=msgs.time_msg(st), level=20,
                                                 name="camera", msg=f"frame {i}"), st)
        wr.finish()
    return count


def test_laundry_view_converts_a_recording(tmp_path):
    src = tmp_path / "rec.mcap"
    n = _write_mcap(src, graph_yaml=GRAPH)
    out = tmp_path / "rec.rrd"
    r = subprocess.run([sys.executable, "-m", "pipeline", "view", str(src), "--save", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"{n} messages, {n} logged" in r.stdout, r.stdout
    assert "4 stages: camera, wrinkles, hems, driver" in r.stdout, r.stdout   # from the stored graph
    found = archetypes_by_entity(out)
    for path, arch in {"/laundry/camera/depth": "DepthImage", "/laundry/camera/camera_info": "Pinhole",
                       "/laundry/wrinkles/cloud": "Points3D", "/laundry/wrinkles/grasps": "Arrows3D",
                       "/laundry/hems/likelihood": "Image", "/laundry/tf/camera": "Transform3D",
                       "/laundry/driver/joint_states/position/a": "Scalars", "/laundry/_log/camera": "TextLog"}.items():
        assert arch in found.get(path, set()), f"{path}: {found.get(path)}"
    assert has_blueprint(out)


def test_view_of_a_truncated_recording_keeps_complete_chunks(tmp_path):
    """A writer killed mid-file leaves no summary: the complete chunks still convert."""
    import rerun as rr

    from pipeline.monitor.view import convert

    src = tmp_path / "rec.mcap"
    _write_mcap(src, n_frames=8)
    data = src.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    rec = rr.RecordingStream("laundry-test")
    rec.save(tmp_path / "cut.rrd")
    try:
        res = convert(cut, rec)
    except Exception as exc:   # the reader raises at the torn chunk; what came before is logged
        pytest.fail(f"convert raised {exc!r}")
    finally:
        rec.disconnect()
    assert res.logged > 0 and res.namespace == "laundry" and res.truncated
    assert "DepthImage" in archetypes_by_entity(tmp_path / "cut.rrd")["/laundry/camera/depth"]


def test_launch_hook_modes(tmp_path, monkeypatch):
    g = graph.loads(GRAPH)
    assert monitor_extra(g, "off", None, tmp_path) is None
    x = monitor_extra(g, "save", None, tmp_path)
    assert x.name == "monitor" and x.ready_file == tmp_path / "monitor.ready"
    assert str(tmp_path / "monitor.rrd") in x.argv
    assert json.loads(x.argv[x.argv.index("--params") + 1])["max_rate_hz"] == 20
    with pytest.raises(SystemExit):
        monitor_extra(g, "bogus", None, tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert default_mode(tmp_path) == ("save", str(tmp_path / "monitor.rrd"))
    assert default_mode(tmp_path, tmp_path / "r.mcap") == ("save", str(tmp_path / "r.rrd"))
    monkeypatch.setenv("DISPLAY", ":0")
    assert default_mode(tmp_path) == ("spawn", None)


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp{,6}) listening on ``port``."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.rsplit(":", 1)
            if int(p, 16) == port and state == "0A":
                out.append(addr)
    return out


def test_serve_mode_binds_loopback_only_and_stops_with_the_run(tmp_path):
    from pipeline import bus

    port = bus.free_port()
    with RunningGraph(tmp_path, GRAPH, args=["--rerun", "serve", str(port)]) as run:
        run.wait_output(f"serving on rerun+http://127.0.0.1:{port}/proxy", 60)
        wait_for_traffic(run, n=1)
        assert _listening(port) == ["0100007F"]        # 127.0.0.1, nothing else
        assert run.stop(timeout=60) == 0, run.output
    wait_for(lambda: not _listening(port), 30, what="the rerun server to stop with the run")


def test_a_recording_of_the_recorder_views_like_the_live_run(tmp_path):
    """``--record`` and ``--rerun save`` in one run; ``laundry view`` of the MCAP gives the same
    archetypes on the same entities as the live monitor did."""
    pytest.importorskip("pipeline.recording.launch")
    live, rec = tmp_path / "live.rrd", tmp_path / "rec.mcap"
    with RunningGraph(tmp_path, GRAPH, args=["--rerun", "save", str(live), "--record", str(rec)]) as run:
        wait_for_traffic(run)
        assert run.stop(timeout=60) == 0, run.output
    # The monitor watched the viewer taps; the recorder (subscribed to laundry/**) never saw one.
    from rosbags.highlevel import AnyReader
    with AnyReader([rec]) as reader:
        topics = {c.topic for c in reader.connections}
    assert "laundry/camera/depth" in topics and not any("_tap" in t for t in topics), topics
    out = tmp_path / "review.rrd"
    r = subprocess.run([sys.executable, "-m", "pipeline", "view", str(rec), "--save", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 stages: camera, wrinkles, hems, driver" in r.stdout, r.stdout
    live_found, review_found = archetypes_by_entity(live), archetypes_by_entity(out)
    check_stages(review_found, monitor=False)
    for path in STAGE_ENTITIES:
        if "_monitor" not in path:
            assert live_found[path] == review_found[path], path


def test_spawn_mode_opens_a_native_viewer_on_loopback(tmp_path):
    """``--rerun spawn PORT`` on a real X display (Xvfb, software rendering): the native viewer
    starts, listens on 127.0.0.1 only, receives the run, and stays open after the run stops."""
    import os
    import shutil
    import signal

    from pipeline import bus

    if not shutil.which("Xvfb"):
        pytest.skip("Xvfb not installed (make setup installs it)")
    display = f":{100 + os.getpid() % 400}"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port = bus.free_port()
    viewer_pid = None
    try:
        wait_for(lambda: Path(f"/tmp/.X11-unix/X{display[1:]}").exists(), 20, what="Xvfb")
        env = {"DISPLAY": display, "XDG_RUNTIME_DIR": str(tmp_path)}
        with RunningGraph(tmp_path, GRAPH, args=["--rerun", "spawn", str(port)], env=env) as run:
            run.wait_output("started a Rerun viewer (pid", 90)
            viewer_pid = int(run.output.split("started a Rerun viewer (pid ")[1].split(")")[0])
            wait_for_traffic(run, n=1)
            assert _listening(port) == ["0100007F"]        # 127.0.0.1, nothing else
            assert run.stop(timeout=60) == 0, run.output
        report = json.loads((run.run_dir / "monitor-report.json").read_text())
        assert report["logged"] > 0 and report["log_errors"] == 0, report
        os.kill(viewer_pid, 0)                             # the viewer outlives the run
        assert os.getpriority(os.PRIO_PROCESS, viewer_pid) == 0   # the user's window: normal priority
    finally:
        if viewer_pid:
            try:
                os.kill(viewer_pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        xvfb.terminate()
        xvfb.wait(10)
