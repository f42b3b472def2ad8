"""``laundry bench transport``: the framework's message path against raw zenoh-python, same run.

For each payload size, two measurements, each between two OS processes on the graph's Zenoh
topology (hub + peers, shared memory on, blocking congestion control):

- throughput: the publisher sends ``count`` messages as fast as it can; the subscriber's rate
  between its first and last message (msg/s, MB/s);
- latency: the publisher sends at ``latency_rate_hz``; each message carries its creation time and
  the subscriber takes ``now - created`` after it has the message in hand (p50, p99).

"framework" = a ``BytesSource`` operator publishing a ``sensor_msgs/Image`` (CDR encode, publish
with attachment) to a ``BenchSink`` operator (receive queue, CDR decode to a numpy view).
"raw" = ``session.put(bytes)`` to a subscriber callback taking ``payload.to_bytes()``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import bus, msgs
from .node import Input, Operator, Output, Param

SIZES = {"1KB": 1_000, "300KB": 307_200, "1.2MB": 1_228_800, "3.7MB": 3_686_400}


class BenchSource(Operator):
    """Publishes 32FC1 images of ``size_bytes``, stamped just before encoding."""

    outputs = {"image": Output("sensor_msgs/msg/Image")}
    params = {"size_bytes": Param(int, 1_228_800, "payload size", unit="bytes"),
              "rate_hz": Param(float, 0.0, "publish rate (0 = as fast as possible)", unit="Hz"),
              "count": Param(int, 1000, "messages to send"),
              "start_delay_s": Param(float, 1.5, "wait for the subscriber to connect", unit="s")}

    def setup(self):
        n = max(1, self.params.size_bytes // 4)
        w = min(n, 640)
        self.arr = np.random.default_rng(0).random((max(1, n // w), w), dtype=np.float32)
        self.n = 0
        self.t_start = time.monotonic() + self.params.start_delay_s
        self.add_timer(1.0 / self.params.rate_hz if self.params.rate_hz > 0 else 1e-4, self.tick)

    def tick(self):
        if time.monotonic() < self.t_start:
            return
        burst = 1 if self.params.rate_hz > 0 else 64
        for _ in range(burst):
            if self.n >= self.params.count:
                self.request_stop()
                return
            self.publish("image", msgs.depth_image(self.arr, time.time_ns(), "camera"))
            self.n += 1


class BenchSink(Operator):
    """Records receive times and latencies; writes them as JSON to ``out`` at stop."""

    inputs = {"image": Input("sensor_msgs/msg/Image", queue=8, policy="block")}
    params = {"out": Param(str, "", "result JSON path"), "count": Param(int, 1000, "messages expected")}

    def setup(self):
        self.t, self.lat = [], []

    def on_input(self, name, msg, meta):
        now = time.time_ns()
        _ = np.asarray(msg.data)            # the decoded payload, as a consumer would touch it
        self.t.append(now)
        self.lat.append((now - msgs.stamp_ns(msg)) / 1e6)
        if len(self.t) >= self.params.count:
            self._write()
            self.request_stop()

    def _write(self):
        Path(self.params.out).write_text(json.dumps({"t": self.t, "lat_ms": self.lat}))

    def stop(self):
        if self.t and not Path(self.params.out).exists():
            self._write()


# --- raw zenoh child processes -------------------------------------------------------------------


def _raw_child(role: str, hub: str, key: str, size: int, rate: float, count: int, out: str) -> None:
    import zenoh

    s = zenoh.open(bus.config(connect=[hub]))
    if role == "sub":
        t, lat = [], []

        def cb(sample):
            data = sample.payload.to_bytes()
            now = time.time_ns()
            t.append(now)
            lat.append((now - int.from_bytes(data[:8], "little")) / 1e6)

        sub = s.declare_subscriber(key, cb)
        Path(out + ".ready").write_text("1")
        t_end = time.monotonic() + 120
        while len(t) < count and time.monotonic() < t_end:
            time.sleep(0.01)
        Path(out).write_text(json.dumps({"t": t[:count], "lat_ms": lat[:count]}))
        sub.undeclare()
    else:
        pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        body = bytearray(np.random.default_rng(0).bytes(size))
        time.sleep(1.5)
        period = 1.0 / rate if rate > 0 else 0.0
        nxt = time.monotonic()
        for i in range(count + 50):   # a few extra in case the first ones raced the subscription
            if period:
                nxt += period
                while time.monotonic() < nxt:
                    time.sleep(max(0.0, nxt - time.monotonic()))
            body[:8] = time.time_ns().to_bytes(8, "little")
            pub.put(bytes(body), attachment=bus.attachment(i, 0, 1))
        time.sleep(0.5)
    s.close()


def _stats(path: Path, size: int) -> dict:
    d = json.loads(path.read_text())
    t, lat = d["t"], d["lat_ms"]
    if len(t) < 2:
        return {"msg_s": 0.0, "MB_s": 0.0, "p50_ms": float("nan"), "p99_ms": float("nan"), "n": len(t)}
    span = (t[-1] - t[0]) / 1e9
    rate = (len(t) - 1) / span if span > 0 else float("inf")
    return {"msg_s": rate, "MB_s": rate * size / 1e6, "p50_ms": float(np.percentile(lat, 50)),
            "p99_ms": float(np.percentile(lat, 99)), "n": len(t)}


def _run_raw(hub: str, size: int, rate: float, count: int, work: Path, tag: str) -> dict:
    out = work / f"raw-{tag}.json"
    key = f"bench/raw/{tag}"
    args = [hub, key, str(size), str(rate), str(count), str(out)]
    sub = subprocess.Popen([sys.executable, "-m", "pipeline.bench_transport", "--child", "sub", *args])
    t_end = time.monotonic() + 30
    while not Path(str(out) + ".ready").exists() and time.monotonic() < t_end:
        time.sleep(0.02)
    pub = subprocess.Popen([sys.executable, "-m", "pipeline.bench_transport", "--child", "pub", *args])
    pub.wait(timeout=300)
    sub.wait(timeout=60)
    return _stats(out, size)


def _run_framework(size: int, rate: float, count: int, work: Path, tag: str) -> dict:
    from .graph import loads
    from .launcher import Launcher

    out = work / f"fw-{tag}.json"
    g = loads(f"""
name: bench-{tag}
namespace: bench
nodes:
  - id: src
    operator: pipeline.bench_transport:BenchSource
    params: {{size_bytes: {size}, rate_hz: {rate}, count: {count + 50}}}
    restart: never
  - id: sink
    operator: pipeline.bench_transport:BenchSink
    inputs: {{image: src/image}}
    params: {{out: "{out}", count: {count}}}
    restart: never
""", f"bench-{tag}")
    Launcher(g, run_dir=work / f"run-{tag}", echo=lambda line: None).run(duration_s=300, install_signals=False)
    return _stats(out, size)


COMMON = ("repeats",)


def add_arguments(parser) -> None:
    parser.add_argument("--sizes", nargs="*", choices=list(SIZES), default=None,
                        help="payload sizes to run (default: all)")


def run(args=None) -> dict:
    sizes = list(SIZES.items())
    if args is not None and getattr(args, "sizes", None):
        sizes = [(k, SIZES[k]) for k in args.sizes]
    repeats = getattr(args, "repeats", 3) if args is not None else 3
    import zenoh

    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        hub_port = bus.free_port()
        hub_ep = f"tcp/127.0.0.1:{hub_port}"
        hub = zenoh.open(bus.config(listen=[hub_ep]))
        try:
            for label, size in sizes:
                count = 4000 if size < 10_000 else (400 if size < 2_000_000 else 200)
                rows = {"framework": [], "raw": []}
                for r in range(repeats):     # interleaved, so both see the same machine load
                    for kind in ("raw", "framework"):
                        tag = f"{label}-{kind}-{r}"
                        thr = (_run_raw(hub_ep, size, 0.0, count, work, tag + "-thr") if kind == "raw"
                               else _run_framework(size, 0.0, count, work, tag + "-thr"))
                        lat = (_run_raw(hub_ep, size, 100.0, 200, work, tag + "-lat") if kind == "raw"
                               else _run_framework(size, 100.0, 200, work, tag + "-lat"))
                        rows[kind].append({"msg_s": thr["msg_s"], "MB_s": thr["MB_s"],
                                           "p50_ms": lat["p50_ms"], "p99_ms": lat["p99_ms"]})
                med = {k: {m: statistics.median(x[m] for x in v) for m in v[0]} for k, v in rows.items()}
                med["ratio_throughput"] = med["framework"]["msg_s"] / med["raw"]["msg_s"]
                med["delta_p50_ms"] = med["framework"]["p50_ms"] - med["raw"]["p50_ms"]
                results[label] = med
        finally:
            hub.close()

    target = results.get("1.2MB")
    summary = {"bench": "transport", "repeats": repeats, "results": results}
    if target:
        summary["target_met"] = bool(target["ratio_throughput"] >= 0.8 and target["delta_p50_ms"] <= 0.3)
    return summary


def format_table(summary: dict) -> str:
    lines = [f"{'payload':<8} {'path':<10} {'msg/s':>10} {'MB/s':>9} {'p50 ms':>8} {'p99 ms':>8}"]
    for label, med in summary["results"].items():
        for kind in ("raw", "framework"):
            m = med[kind]
            lines.append(f"{label:<8} {kind:<10} {m['msg_s']:>10.0f} {m['MB_s']:>9.1f} {m['p50_ms']:>8.3f} {m['p99_ms']:>8.3f}")
        lines.append(f"{'':<8} {'ratio':<10} {med['ratio_throughput']:>10.2f}x {'':>9} {med['delta_p50_ms']:>+8.3f}")
    if "target_met" in summary:
        lines.append(f"target at 1.2MB (>= 0.8x raw throughput, <= +0.3 ms p50): "
                     f"{'met' if summary['target_met'] else 'NOT met'}")
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        role, hub, key, size, rate, count, out = sys.argv[2:9]
        _raw_child(role, hub, key, int(size), float(rate), int(count), out)
        sys.exit(0)
    from .measure import execute

    raise SystemExit(execute("bench", "transport", sys.modules[__name__], sys.argv[1:]))
