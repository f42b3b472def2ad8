"""One graph across two hosts: network namespaces joined by a veth pair on this machine."""

import json
import os
import shutil
import subprocess
import sys
import time
import uuid

import pytest

from pipeline.testing import wait_for

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                                reason="network namespaces need root and iproute2 (CI runs as root)")


def sh(*args):
    subprocess.run(args, check=True, capture_output=True)


@pytest.fixture
def two_hosts():
    tag = uuid.uuid4().hex[:6]
    a, b = f"lpa{tag}", f"lpb{tag}"
    va, vb = f"va{tag}", f"vb{tag}"
    net = f"10.231.{int(tag[:2], 16) % 250}"
    sh("ip", "netns", "add", a)
    sh("ip", "netns", "add", b)
    try:
        sh("ip", "link", "add", va, "type", "veth", "peer", "name", vb)
        sh("ip", "link", "set", va, "netns", a)
        sh("ip", "link", "set", vb, "netns", b)
        for ns, dev, ip in ((a, va, f"{net}.1"), (b, vb, f"{net}.2")):
            sh("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        yield {"a": (a, va, f"{net}.1"), "b": (b, vb, f"{net}.2")}
    finally:
        subprocess.run(["ip", "netns", "del", a], capture_output=True)
        subprocess.run(["ip", "netns", "del", b], capture_output=True)


class HostRun:
    def __init__(self, ns, graph, host, tmp_path, extra=()):
        self.lines = []
        self.proc = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "pipeline", "run", str(graph),
                                      "--host", host, "--run-dir", str(tmp_path / f"run-{host}"), "--rerun", "off", *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
        import threading

        threading.Thread(target=lambda: [self.lines.append(l.rstrip()) for l in self.proc.stdout], daemon=True).start()

    @property
    def output(self):
        return "\n".join(self.lines)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(2)
        return self.proc.wait(timeout=20)


def rows(path):
    return [json.loads(l) for l in path.read_text().splitlines()] if path.exists() else []


@pytest.mark.parametrize("proto", ["tcp", "tls"])
def test_graph_spans_two_hosts_and_survives_a_cut_link(two_hosts, tmp_path, proto):
    (ns_a, dev_a, ip_a), (ns_b, _dev_b, ip_b) = two_hosts["a"], two_hosts["b"]
    sink = tmp_path / "sink.jsonl"
    graph = tmp_path / "g.yaml"
    security = ""
    if proto == "tls":
        security = ("security:\n  tls: {ca: certs/ca.pem, cert: 'certs/{host}.pem', key: 'certs/{host}.key'}\n"
                    "  access_control: true\n")
    graph.write_text(f"""\
name: two-hosts
hosts:
  a: {{endpoint: "{proto}/{ip_a}:7447"}}
  b: {{endpoint: "{proto}/{ip_b}:7447"}}
{security}nodes:
  - id: src
    host: a
    operator: pipeline.examples:Counter
    params: {{rate_hz: 50}}
  - id: scale
    host: b
    operator: pipeline.examples:Scale
    inputs: {{x: src/value}}
  - id: sink
    host: a
    operator: pipeline.examples:Sink
    inputs: {{x: scale/y}}
    params: {{path: "{sink}"}}
""")
    if proto == "tls":
        subprocess.run([sys.executable, "-m", "pipeline", "certs", str(graph), "-o", str(tmp_path / "certs")],
                       check=True, capture_output=True)
    ra = HostRun(ns_a, graph, "a", tmp_path)
    rb = HostRun(ns_b, graph, "b", tmp_path)
    try:
        # a -> b -> a: data crosses the link both ways.
        wait_for(lambda: len(rows(sink)) >= 20, 40, what="values through both hosts")
        assert all(r["value"] % 2 == 0 for r in rows(sink))
        assert "[src]" in ra.output and "[scale]" not in ra.output and "[scale]" in rb.output
        # laundry ps on host a lists the nodes of both hosts
        ps = subprocess.run(["ip", "netns", "exec", ns_a, sys.executable, "-m", "pipeline", "ps", "--run",
                             str(tmp_path / "run-a"), "--wait", "3"], capture_output=True, text=True, timeout=30)
        table = {l.split()[0]: l.split()[1] for l in ps.stdout.splitlines()[1:] if l and not l.startswith(" ")}
        assert table.get("src") == "a" and table.get("sink") == "a" and table.get("scale") == "b", ps.stdout

        sh("ip", "-n", ns_a, "link", "set", dev_a, "down")
        t_cut = time.monotonic()
        wait_for(lambda: "lost node 'scale'" in ra.output, 15, what="host a noticing the cut")
        noticed_s = time.monotonic() - t_cut
        assert noticed_s < 2 * 2.0 + 2.0, noticed_s     # about the inter-host lease (2 s)
        n_cut = len(rows(sink))
        time.sleep(1.0)
        assert len(rows(sink)) <= n_cut + 2             # nothing crosses a cut link

        sh("ip", "-n", ns_a, "link", "set", dev_a, "up")
        wait_for(lambda: len(rows(sink)) >= n_cut + 20, 60, what="data flowing again after the link returns")
    finally:
        ca, cb = ra.stop(), rb.stop()
    assert "node 'scale' of another host is live" in ra.output
    assert ca == 0 and cb == 0, ra.output + "\n----\n" + rb.output


def test_cut_link_stops_the_arm_and_the_recorder_keeps_recording(two_hosts, tmp_path):
    """Controller on host a, driver on host b: when the link goes, the driver's watchdog stops the
    arm; the recorder on host b keeps what it still receives; all resumes with the link."""
    from mcap.reader import make_reader

    from pipeline import msgs

    (ns_a, dev_a, ip_a), (ns_b, _dev_b, ip_b) = two_hosts["a"], two_hosts["b"]
    graph = tmp_path / "g.yaml"
    graph.write_text(f"""\
name: arm-two-hosts
hosts:
  a: {{endpoint: "tcp/{ip_a}:7447"}}
  b: {{endpoint: "tcp/{ip_b}:7447"}}
nodes:
  - {{id: target, host: a, operator: "robot.nodes:TargetCircle", params: {{radius_m: 0.08, period_s: 3.0}}}}
  - id: controller
    host: a
    operator: robot.nodes:Controller
    inputs: {{joint_states: driver/joint_states, target: target/target}}
  - id: driver
    host: b
    operator: robot.nodes:Driver
    inputs: {{command: controller/command}}
""")
    rec = tmp_path / "b.mcap"
    ra = HostRun(ns_a, graph, "a", tmp_path)
    rb = HostRun(ns_b, graph, "b", tmp_path, extra=["--record", str(rec)])
    try:
        wait_for(lambda: "node 'controller' of another host is live" in rb.output, 60, what="controller seen from b")
        time.sleep(4.0)                                   # the arm follows the circle
        sh("ip", "-n", ns_a, "link", "set", dev_a, "down")
        t_cut = time.time_ns()
        wait_for(lambda: "lost node 'controller'" in rb.output, 15, what="host b noticing the cut")
        time.sleep(2.0)
        sh("ip", "-n", ns_a, "link", "set", dev_a, "up")
        t_up = time.time_ns()
        wait_for(lambda: rb.output.count("node 'controller' of another host is live") >= 2, 60, what="link back")
        time.sleep(3.0)
    finally:
        ca, cb = ra.stop(), rb.stop()
    assert ca == 0 and cb == 0, ra.output + "\n----\n" + rb.output
    speeds = []   # (stamp, max |qdot|) of the driver's joint states, as recorded on host b
    with open(rec, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(topics=["laundry/driver/joint_states"]):
            js = msgs.decode(m.data, "sensor_msgs/msg/JointState")
            speeds.append((m.log_time, float(abs(js.velocity).max())))
    before = [v for t, v in speeds if t_cut - 2e9 < t < t_cut]
    cut = [v for t, v in speeds if t_cut + 0.5e9 < t < t_up]
    after = [v for t, v in speeds if t > t_up]
    assert before and max(before) > 0.01                 # the arm was moving
    assert len(cut) > 50 and max(cut) == 0.0             # watchdog: stopped, and still recorded during the cut
    assert after and max(after) > 0.01                   # and moving again once the link is back
