"""Recording real runs (real node processes, real Zenoh), reading them back with other tools,
killing the recorder, full disks, replay timing and replay --graph --compare."""

import json
import os
import resource
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import NonSeekingReader, make_reader

from pipeline import bus, msgs
from pipeline.recording.fileinfo import read_info, recover
from pipeline.testing import RunningGraph, Tap, wait_for

PY = [sys.executable, "-m", "pipeline"]
RERUN = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")

GRAPH = """\
name: rec
nodes:
  - id: src
    operator: pipeline.examples:Counter
    params: {{rate_hz: {rate}}}
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {{x: src/value}}
  - id: img
    operator: pipeline.examples:BytesSource
    params: {{size_bytes: {img_bytes}, rate_hz: 30}}
{extra}"""


def graph(rate=50, img_bytes=65536, extra=""):
    return GRAPH.format(rate=rate, img_bytes=img_bytes, extra=extra)


def sink_node(path):
    return f"  - id: sink\n    operator: pipeline.examples:Sink\n    inputs: {{x: scale/y}}\n    params: {{path: \"{path}\"}}\n"


def rows(path):
    return [json.loads(l) for l in path.read_text().splitlines() if l.strip()] if path.exists() else []


def by_topic(path):
    out = {}
    with open(path, "rb") as f:
        for sch, ch, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((m, sch.name))
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A real run of Counter (50 Hz) -> Scale plus a 64 KB image source (30 Hz), recorded for
    at least 150 values (3 s of stream)."""
    tmp = tmp_path_factory.mktemp("recorded")
    rec = tmp / "rec.mcap"
    with RunningGraph(tmp, graph(), args=["--record", str(rec)]) as run:
        with run.tap("laundry/scale/y") as tap:
            wait_for(lambda: tap.q.qsize() >= 150, 60, what="150 values")
        code = run.stop()
    assert code == 0, run.output
    return rec, run


def test_recording_is_complete_and_readable_by_rosbags_rerun_and_mcap(recorded, tmp_path):
    rec, run = recorded
    assert "0 missed" in run.output, run.output
    data = by_topic(rec)
    for key in ("laundry/src/value", "laundry/scale/y", "laundry/img/image", "laundry/_health/src", "laundry/_log/src"):
        assert key in data, sorted(data)
    # Nothing lost: every publisher's sequence numbers 1..N, all there.
    for key in ("laundry/src/value", "laundry/scale/y", "laundry/img/image"):
        seqs = [m.sequence for m, _ in data[key]]
        assert seqs == list(range(1, len(seqs) + 1)), key
    src = [msgs.decode(m.data, "std_msgs/msg/Float64").data for m, _ in data["laundry/src/value"]]
    y = [msgs.decode(m.data, "std_msgs/msg/Float64").data for m, _ in data["laundry/scale/y"]]
    # Scale may miss the counter's first values while routes are set up at start-up (the recorder,
    # started first, does not): its outputs are a contiguous run of the doubled counter.
    assert len(src) >= 150 and len(y) >= len(src) - 10
    k = src.index(y[0] / 2)
    assert y == [2 * v for v in src[k:k + len(y)]]
    img_m, img_t = data["laundry/img/image"][0]
    assert img_t == "sensor_msgs/msg/Image" and img_m.publish_time == msgs.stamp_ns(msgs.decode(img_m.data, img_t))

    # Well-formed MCAP: summary statistics agree with the content, every chunk indexed.
    with open(rec, "rb") as f:
        s = make_reader(f).get_summary()
    assert s.statistics.message_count == sum(len(v) for v in data.values())
    counts = {s.channels[c].topic: n for c, n in s.statistics.channel_message_counts.items()}
    assert counts == {k: len(v) for k, v in data.items()}
    assert s.statistics.chunk_count == len(s.chunk_indexes) > 0
    info = read_info(rec)
    assert info.metadata["laundry.recording"]["graph_yaml"].startswith("name: rec")
    assert all(c.missed == 0 for c in info.channels.values())

    # rosbags (independent reader): every channel, every message, equal bytes, decodes.
    from rosbags.highlevel import AnyReader

    got = {}
    with AnyReader([rec]) as r:
        for conn, _t, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            got.setdefault(conn.topic, []).append(bytes(raw))
    assert set(got) == set(data)
    for key, lst in data.items():
        assert got[key] == [m.data for m, _ in sorted(lst, key=lambda x: x[0].log_time)], key

    # Rerun: structural check and conversion.
    chk = subprocess.run([RERUN, "mcap", "check", str(rec)], capture_output=True, text=True, timeout=60)
    assert chk.returncode == 0, chk.stdout + chk.stderr
    rrd = tmp_path / "rec.rrd"
    conv = subprocess.run([RERUN, "mcap", "convert", str(rec), "-o", str(rrd)], capture_output=True, text=True,
                          timeout=120)
    assert conv.returncode == 0 and rrd.stat().st_size > 1000, conv.stderr

    out = subprocess.run(PY + ["info", str(rec)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "laundry/img/image" in out.stdout and "sensor_msgs/msg/Image" in out.stdout
    assert "missed messages (publisher sequence gaps): 0" in out.stdout and "graph:" in out.stdout


def _hub():
    port = bus.free_port()
    import zenoh

    ep = f"tcp/127.0.0.1:{port}"
    return zenoh.open(bus.config(listen=[ep])), ep


class TimedTap(Tap):
    def _cb(self, sample):
        self.q.put((time.monotonic(), sample.payload.to_bytes(), bus.parse_attachment(sample.attachment),
                    str(sample.encoding)))


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_replay_timing_within_5_percent(recorded, rate):
    rec, _ = recorded
    data = by_topic(rec)["laundry/src/value"]
    span = (data[-1][0].log_time - data[0][0].log_time) / 1e9
    rec_intervals = [(b[0].log_time - a[0].log_time) / 1e9 for a, b in zip(data, data[1:])]
    hub, ep = _hub()
    try:
        tap = TimedTap(hub, "laundry/src/value", None)
        out = subprocess.run(PY + ["replay", str(rec), "--connect", ep, "--topics", "src/value$", "--rate", str(rate)],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stdout + out.stderr
        wait_for(lambda: tap.q.qsize() >= len(data), 10, what="every replayed message")
        got = tap.drain()
    finally:
        hub.close()
    assert len(got) == len(data)
    assert [g[1] for g in got] == [m.data for m, _ in data]                    # same bytes, same order
    assert [g[2][0] for g in got] == list(range(1, len(data) + 1))           # fresh sequence numbers
    assert got[0][3] == "application/cdr;std_msgs/msg/Float64"
    total = got[-1][0] - got[0][0]
    assert abs(total - span / rate) < 0.05 * span / rate, (total, span / rate)
    med = statistics.median(b[0] - a[0] for a, b in zip(got, got[1:]))
    assert abs(med - statistics.median(rec_intervals) / rate) < 0.05 * statistics.median(rec_intervals) / rate


def test_replay_graph_compare_reports_equality(recorded, tmp_path):
    rec, _ = recorded
    g = tmp_path / "g.yaml"
    g.write_text(graph())
    out = subprocess.run(PY + ["replay", str(rec), "--graph", str(g), "--compare",
                               "--run-dir", str(tmp_path / "run"), "--rate", "2"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "stands in for img, src; live nodes: scale" in out.stdout
    line = [l for l in out.stdout.splitlines() if l.startswith("laundry/scale/y")][0]
    assert line.split()[-1] == "equal", out.stdout
    assert "all outputs equal the recording" in out.stdout
    # Every recorded output was produced again (the new run may have a few more: see compare.py).
    assert line.split()[-3] == "0"          # missing
    assert read_info(tmp_path / "run" / "replay.mcap").channels["laundry/scale/y"].count >= \
        read_info(rec).channels["laundry/scale/y"].count


def test_sigkill_of_the_recorder_then_recover_keeps_all_but_the_last_second(tmp_path):
    with RunningGraph(tmp_path, graph(rate=100), args=["--record"]) as run:   # default path, under cwd
        ready = run.run_dir / "recorder.ready"
        wait_for(lambda: ready.exists() and ready.read_text(), 30, what="recorder ready")
        pid = int(ready.read_text())
        with TimedTap(run.session(), "laundry/src/value", None) as tap:
            wait_for(lambda: tap.q.qsize() >= 250, 30, what="2.5 s of traffic")
            os.kill(pid, signal.SIGKILL)
            t_kill = time.monotonic()
            seen = tap.drain()
        t_stop = time.monotonic()
        try:
            run.stop(timeout=40)
        except subprocess.TimeoutExpired:
            raise AssertionError("the run did not stop:\n" + run.output) from None
        assert time.monotonic() - t_stop < 40, run.output
        print("STOP TOOK", time.monotonic() - t_stop)
    (rec,) = (tmp_path / "recordings").glob("rec-*.mcap")
    old = [a[0] for t, _, a, _ in seen if t < t_kill - 1.0]
    assert len(old) >= 100
    out = subprocess.run(PY + ["recover", str(rec), "-o", str(tmp_path / "fixed.mcap")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("recovered "), out.stdout + out.stderr
    kept = [m.sequence for m, _ in by_topic(tmp_path / "fixed.mcap")["laundry/src/value"]]
    assert kept == list(range(1, len(kept) + 1))
    assert set(old) <= set(kept), (max(old), max(kept))
    assert f"recovered {sum(len(v) for v in by_topic(tmp_path / 'fixed.mcap').values())} messages" in out.stdout


def test_unwritable_path_stops_the_recorder_not_the_graph(tmp_path):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    sink = tmp_path / "sink.jsonl"
    g = graph(extra=sink_node(sink)) + f"record: {{path: \"{blocker / 'rec.mcap'}\", compression: zstd}}\n"
    with RunningGraph(tmp_path, g) as run:         # the graph's record: section starts the recorder
        wait_for(lambda: len(rows(sink)) >= 20, 30, what="values despite the recorder failing")
        code = run.stop()
    assert "error: cannot create recording" in run.output
    assert "recorder did not become ready" in run.output
    assert code == 1


def test_full_disk_stops_the_recorder_cleanly_and_the_graph_keeps_running(tmp_path):
    """A file-size limit on the run (RLIMIT_FSIZE, as a full disk would) hits the recording."""
    rec = tmp_path / "rec.mcap"
    sink = tmp_path / "sink.jsonl"
    g = tmp_path / "g.yaml"
    g.write_text(graph(img_bytes=200_000, extra=sink_node(sink)))
    limit = 4_000_000

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        os.setsid()

    proc = subprocess.Popen(PY + ["run", str(g), "--run-dir", str(tmp_path / "run"), "--record", str(rec),
                                  "--rerun", "off"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
                            preexec_fn=limited)
    lines = []
    import threading

    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        wait_for(lambda: any("cannot write recording" in l for l in lines), 40, what="the recorder's error")
        n = len(rows(sink))
        wait_for(lambda: len(rows(sink)) >= n + 30, 30, what="values after the recorder stopped")
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    text = "".join(lines)
    assert "File too large" in text, text
    assert rec.stat().st_size <= limit
    with open(rec, "rb") as f:            # a valid MCAP up to the failure: reads to its footer
        n_msgs = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False))
    assert n_msgs > 0
    assert recover(rec, tmp_path / "fixed.mcap").messages == n_msgs
    if "(closed with its index)" in text:        # room was left for the summary: every reader opens it
        info = read_info(rec)
        assert info.indexed and info.messages == n_msgs and "laundry.error" in info.metadata
        chk = subprocess.run([RERUN, "mcap", "check", str(rec)], capture_output=True, text=True, timeout=60)
        assert chk.returncode == 0, chk.stdout + chk.stderr
    else:
        assert "valid MCAP without index" in text


def test_standalone_record_attaches_to_a_running_graph_with_include(tmp_path):
    with RunningGraph(tmp_path, graph()) as run:
        with run.tap("laundry/src/value") as tap:   # attach to a graph that is already flowing
            tap.next(timeout=30)
        out = tmp_path / "att.mcap"
        p = subprocess.Popen(PY + ["record", "--run", str(run.run_dir), "-o", str(out), "--include", ".*/src/value"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        wait_for(lambda: out.exists() and out.stat().st_size > 200, 30, what="recording file created")
        size0 = out.stat().st_size                   # header and metadata
        wait_for(lambda: out.stat().st_size > size0 + 200, 30, what="a first chunk of messages")
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        text = p.communicate(timeout=30)[0]
        run.stop()
    assert p.returncode == 0, text
    info = read_info(out)
    assert info.indexed and set(info.channels) == {"laundry/src/value"}
    assert info.channels["laundry/src/value"].count >= 20 and info.channels["laundry/src/value"].missed == 0


def test_every_verb_has_help(capsys):
    import argparse

    from pipeline.recording.cli import register

    parser = argparse.ArgumentParser(prog="laundry")
    register(parser.add_subparsers(dest="verb"))
    for verb in ("record", "info", "replay", "recover"):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args([verb, "--help"])
        assert exc.value.code == 0
        assert f"usage: laundry {verb}" in capsys.readouterr().out, verb


def test_replay_window_remap_and_loop(recorded):
    rec, _ = recorded
    data = by_topic(rec)["laundry/src/value"]
    t0 = read_info(rec).start_ns
    window = [m.data for m, _ in data if t0 + 1e9 <= m.log_time < t0 + 2e9]
    hub, ep = _hub()
    try:
        tap = TimedTap(hub, "laundry/cam2/value", None)
        other = TimedTap(hub, "laundry/src/value", None)
        out = subprocess.run(PY + ["replay", str(rec), "--connect", ep, "--topics", "src/value$", "--rate", "0",
                                   "--start", "1", "--end", "2", "--remap", "laundry/src:=laundry/cam2"],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stdout + out.stderr
        wait_for(lambda: tap.q.qsize() >= len(window), 10, what="the window's messages")
        time.sleep(0.2)
        assert [g[1] for g in tap.drain()] == window and not other.drain()
        # --loop: starts again at the end, sequence numbers keep counting.
        p = subprocess.Popen(PY + ["replay", str(rec), "--connect", ep, "--topics", "src/value$", "--rate", "0",
                                   "--end", "1", "--loop"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        first = [m.data for m, _ in data if m.log_time < t0 + 1e9]
        wait_for(lambda: other.q.qsize() >= 2 * len(first) + 1, 60, what="two passes")
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=30)
        got = other.drain()
        assert [g[1] for g in got[: 2 * len(first)]] == first + first
        assert [g[2][0] for g in got[: 2 * len(first)]] == list(range(1, 2 * len(first) + 1))
    finally:
        hub.close()
