"""`laundry run`: real node processes talking over real Zenoh on loopback."""

import json
import os
import signal
import time

import pytest

from pipeline import bus, msgs
from pipeline.testing import RunningGraph, node_pids, wait_for


def graph(tmp_path, scale_extra="", sink_restart="on-failure"):
    sink = tmp_path / "sink.jsonl"
    return sink, f"""\
name: t
nodes:
  - id: src
    operator: pipeline.examples:Counter
    params: {{rate_hz: 50}}
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {{x: src/value}}
    restart: {{policy: on-failure, max_restarts: 3, backoff_s: 0.2}}
{scale_extra}
  - id: sink
    operator: pipeline.examples:Sink
    inputs: {{x: scale/y}}
    params: {{path: "{sink}"}}
    restart: {sink_restart}
"""


def rows(path):
    if not path.exists():
        return []
    return [json.loads(l) for l in path.read_text().splitlines() if l.strip()]


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie of ours still answers kill(0): look at its state.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_three_nodes_data_flows_end_to_end(tmp_path):
    sink, g = graph(tmp_path)
    with RunningGraph(tmp_path, g) as run:
        wait_for(lambda: len(rows(sink)) >= 20, 30, what="20 values at the sink")
        # Values are the counter doubled by scale: even, increasing, sequence numbers consecutive.
        r = rows(sink)
        vals = [x["value"] for x in r]
        assert all(v % 2 == 0 for v in vals)
        assert vals == sorted(vals)
        seqs = [x["seq"] for x in r]
        # nothing lost, from the first message on: publishers wait for their consumers to be seen
        assert seqs == list(range(1, 1 + len(seqs)))
        assert vals[0] == 0.0
        assert run.stop() == 0
    assert (tmp_path / "run" / "logs" / "scale.log").read_text().count("running (pid") == 1
    # A graceful stop goes source first and lets each node drain: every value src put reached the sink.
    from pipeline.chaos import read_ledger

    (_start, _epoch, published), = read_ledger(tmp_path / "run" / "ledger")[("src", "value")]
    assert len(rows(sink)) == published


def test_sigkill_of_a_node_restarts_it_and_data_flows_again(tmp_path):
    sink, g = graph(tmp_path)
    with RunningGraph(tmp_path, g) as run:
        wait_for(lambda: len(rows(sink)) >= 5, 30, what="first values")
        pid = node_pids(run, "scale")
        os.kill(pid, signal.SIGKILL)
        run.wait_output("restarting 'scale'")
        wait_for(lambda: node_pids(run, "scale") != pid, 30, what="new scale pid")
        n = len(rows(sink))
        wait_for(lambda: len(rows(sink)) >= n + 10, 30, what="values after the restart")
        code = run.stop()
    assert "node 'scale' exited with status -9" in run.output
    assert code == 1  # a node failed during the run


def test_sigint_stops_everything_within_5s_and_leaves_no_process(tmp_path):
    sink, g = graph(tmp_path)
    with RunningGraph(tmp_path, g) as run:
        wait_for(lambda: len(rows(sink)) >= 5, 30, what="first values")
        pids = [node_pids(run, n) for n in ("src", "scale", "sink")]
        t0 = time.monotonic()
        code = run.stop(signal.SIGINT)
        elapsed = time.monotonic() - t0
    assert code == 0, run.output
    assert elapsed < 5.0
    assert not any(alive(p) for p in pids)


def test_garbage_payload_is_counted_and_survived(tmp_path):
    sink, g = graph(tmp_path)
    with RunningGraph(tmp_path, g) as run:
        wait_for(lambda: len(rows(sink)) >= 5, 30, what="first values")
        s = run.session()
        with run.tap("laundry/_health/scale", "laundry_msgs/msg/Health") as tap:
            def bad_count():
                # A fresh session needs a moment to learn routes: keep sending until counted.
                s.put("laundry/src/value", b"\x00\x01garbage", encoding=bus.encoding("std_msgs/msg/Float64"))
                _, h, _ = tap.next(timeout=5)
                return [k.decode_errors for k in h.keys if k.key == "laundry/src/value"][0] >= 3
            wait_for(bad_count, 20, what="decode errors in health")
        n = len(rows(sink))
        wait_for(lambda: len(rows(sink)) >= n + 10, 30, what="values after the garbage")
        assert run.stop() == 0
    log = (tmp_path / "run" / "logs" / "scale.log").read_text()
    assert log.count("does not decode as std_msgs/msg/Float64") == 1  # logged once per key


def test_handler_exception_is_reported_with_traceback_and_restarted(tmp_path):
    sink, g = graph(tmp_path, scale_extra="    params: {fail_at: 10.0}")
    with RunningGraph(tmp_path, g) as run:
        run.wait_output("restarting 'scale'")
        wait_for(lambda: node_pids(run, "scale") is not None and run.output.count("[scale] INFO running") >= 2, 30,
                 what="scale restarted")
        run.stop()
    assert "Traceback (most recent call last)" in run.output
    assert "RuntimeError: fail_at value 10.0 reached" in run.output


def test_max_restarts_then_gives_up_and_exit_code_says_so(tmp_path):
    g = """\
name: t
nodes:
  - id: src
    operator: pipeline.examples:Counter
    params: {rate_hz: 100}
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {x: src/value}
    params: {fail_at: 0.0}
    restart: {policy: on-failure, max_restarts: 1, backoff_s: 0.1}
"""
    with RunningGraph(tmp_path, g, args=["--duration", "8"]) as run:
        code = run.proc.wait(timeout=30)
    assert code == 1
    assert "reached max_restarts=1" in run.output


def test_node_hanging_in_setup_does_not_hang_the_rest(tmp_path):
    sink, g = graph(tmp_path)
    g += "  - id: stuck\n    operator: pipeline.examples:Hang\n"
    with RunningGraph(tmp_path, g) as run:
        wait_for(lambda: len(rows(sink)) >= 10, 30, what="values despite a hanging node")
        t0 = time.monotonic()
        run.stop()
        assert time.monotonic() - t0 < 8.0


def test_ps_lists_live_nodes_with_rates(tmp_path):
    import subprocess, sys

    sink, g = graph(tmp_path)
    with RunningGraph(tmp_path, g) as run:
        wait_for(lambda: len(rows(sink)) >= 60, 30, what="a second of traffic")
        out = subprocess.run([sys.executable, "-m", "pipeline", "ps", "--run", str(run.run_dir), "--wait", "3"],
                             capture_output=True, text=True, timeout=30)
        run.stop()
    assert out.returncode == 0, out.stdout + out.stderr
    for node in ("src", "scale", "sink"):
        assert node in out.stdout
    line = [l for l in out.stdout.splitlines() if "laundry/scale/y" in l and " out " in l][0]
    rate = float(line.split()[-5])
    assert 20 < rate < 80, out.stdout


def test_nothing_listens_beyond_loopback(tmp_path):
    import shutil
    import subprocess

    if shutil.which("ss") is None:
        pytest.fail("ss (iproute2) is needed: `make setup` installs it")
    sink, g = graph(tmp_path)
    with RunningGraph(tmp_path, g) as run:
        wait_for(lambda: len(rows(sink)) >= 5, 30, what="first values")
        pids = {run.bus_info["pid"]} | {node_pids(run, n) for n in ("src", "scale", "sink")}
        out = subprocess.run(["ss", "-lntup"], capture_output=True, text=True, check=True).stdout
        run.stop()
    ours = [l for l in out.splitlines() if any(f"pid={p}," in l for p in pids)]
    assert len(ours) >= 4, out   # the hub and one listener per node
    for line in ours:
        local = line.split()[4]
        assert local.startswith("127.0.0.1:") or local.startswith("[::1]:"), line


def test_slow_node_on_keep_latest_input_counts_drops(tmp_path):
    g = """\
name: t
nodes:
  - id: src
    operator: pipeline.examples:Counter
    params: {rate_hz: 100}
  - id: slow
    operator: pipeline.examples:Slow
    inputs: {x: src/value}
    params: {delay_s: 0.05}
"""
    with RunningGraph(tmp_path, g) as run:
        with run.tap("laundry/_health/slow", "laundry_msgs/msg/Health") as tap:
            def dropped():
                _, h, _ = tap.next(timeout=5)
                k = [k for k in h.keys if k.key == "laundry/src/value"][0]
                return k.dropped >= 20 and k.rate_hz > 30 and k
            k = wait_for(dropped, 20, what="drops in health")
        with run.tap("laundry/slow/y", "std_msgs/msg/Float64") as out:
            vals = [out.next(timeout=5)[1].data for _ in range(5)]
        run.stop()
    # keep-latest: the slow node sees fresh values, skipping the ones it had no time for
    assert all(b - a > 1 for a, b in zip(vals, vals[1:])), vals


def test_ps_shows_restarts_after_a_crash(tmp_path):
    import subprocess, sys

    sink, g = graph(tmp_path)
    with RunningGraph(tmp_path, g) as run:
        wait_for(lambda: len(rows(sink)) >= 5, 30, what="first values")
        os.kill(node_pids(run, "scale"), signal.SIGKILL)
        run.wait_output("restarting 'scale'")
        wait_for(lambda: run.output.count("[scale] INFO running") >= 2, 30, what="scale restarted")
        def restarts_shown():
            out = subprocess.run([sys.executable, "-m", "pipeline", "ps", "--run", str(run.run_dir), "--wait", "2"],
                                 capture_output=True, text=True, timeout=30).stdout
            line = [l for l in out.splitlines() if l.startswith("scale ")]
            return line and line[0].split()[3] == "1"
        wait_for(restarts_shown, 30, what="restarts=1 in ps")
        run.stop()


@pytest.mark.parametrize("access_control", [False, True])
def test_access_control_refuses_foreign_keys(tmp_path, access_control):
    g = f"""\
name: t
security: {{access_control: {str(access_control).lower()}}}
nodes:
  - id: victim
    operator: pipeline.examples:Counter
    params: {{rate_hz: 20}}
  - id: intruder
    operator: pipeline.examples:Trespasser
    params: {{foreign_key: laundry/victim/value}}
"""
    with RunningGraph(tmp_path, g) as run:
        with run.tap("laundry/victim/value", "std_msgs/msg/Float64") as tap, \
             run.tap("laundry/intruder/value", "std_msgs/msg/Float64") as own:
            own.next(timeout=20)                 # the intruder's own output flows either way
            values = [tap.next(timeout=10)[1].data for _ in range(40)]
        run.stop()
    forged = [v for v in values if v == -1.0]
    if access_control:
        assert not forged                        # Zenoh denied the foreign key in the intruder's session
    else:
        assert forged                            # without access control the forgery goes through
    assert run.output.count("refused: node 'intruder' may not publish 'not_mine'") == 1
