"""``laundry bench transport``: the framework's message path against raw zenoh-python, same run.

For each payload size, two measurements, each between two OS processes on the graph's Zenoh
topology (hub + peers, shared memory on, blocking congestion control):

- throughput: the publisher sends ``count`` messages as fast as it can; the subscriber's rate
  between its first and last message (msg/s, MB/s);
- latency: the publisher sends at ``latency_rate_hz``; each message carries its creation time and
  the subscriber takes ``now - created`` after it has the message in hand (p50, p99).

"framework" = a ``BenchSource`` operator publishing a ``sensor_msgs/Image`` (CDR encode, publish
with attachment, ledger) to a ``BenchSink`` operator (receive queue, CDR decode to a numpy view).
"raw" = ``session.put(bytes)`` to a subscriber callback taking ``payload.to_bytes()``. Both sides run
with the C allocator settings the launcher gives every process of a graph (``bus.MALLOC_TUNABLES``,
unless GLIBC_TUNABLES is set), so the ratio is the framework's own cost.

Raw and framework runs alternate (``--repeats``, at least 5 by default), so both see the same
machine; the bench prints the load (``uptime``, CPU count) before and after, each side's spread
(min / median / max over the repeats), the per-repeat ratios, and one verdict line per target.

``python -m pipeline.bench_transport --profile`` times each stage of one message's path instead
(publish: build, encode, attachment, put, bookkeeping; subscribe: callback, payload, attachment,
queue, decode, handler) at 100 Hz, median over a few hundred messages, next to raw Zenoh's put and
receive.
"""

from __future__ import annotations

import contextlib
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
from .load import load_line as _load_line, machine_load
from .node import Input, Operator, Output, Param


@contextlib.contextmanager
def _hub_and_scratch():
    """A loopback Zenoh hub on a free port and a scratch folder, for one bench run: (hub endpoint, folder)."""
    import zenoh

    with tempfile.TemporaryDirectory() as tmp:
        hub_ep = f"tcp/127.0.0.1:{bus.free_port()}"
        hub = zenoh.open(bus.config(listen=[hub_ep]))
        try:
            yield hub_ep, Path(tmp)
        finally:
            hub.close()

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
        tmp = Path(self.params.out + ".tmp")
        tmp.write_text(json.dumps({"t": self.t, "lat_ms": self.lat}))
        tmp.replace(self.params.out)    # whole or absent, whatever thread the handler ran on

    def stop(self):
        if self.t and not Path(self.params.out).exists():
            self._write()


# --- raw zenoh child processes -------------------------------------------------------------------


def _raw_child(role: str, hub: str, key: str, size: int, rate: float, count: int, out: str) -> None:
    import zenoh

    prof = os.environ.get("LAUNDRY_PROFILE_DIR")
    s = zenoh.open(bus.config(connect=[hub]))
    if role == "sub":
        t, lat, probes = [], [], []

        def cb(sample):
            t0 = time.time_ns()
            data = sample.payload.to_bytes()
            now = time.time_ns()
            t.append(now)
            sent = int.from_bytes(data[:8], "little")
            lat.append((now - sent) / 1e6)
            if prof:
                probes.append((sent, t0, now))

        sub = s.declare_subscriber(key, cb)
        Path(out + ".ready").write_text("1")
        t_end = time.monotonic() + 120
        while len(t) < count and time.monotonic() < t_end:
            time.sleep(0.01)
            if t and time.time_ns() - t[-1] > 10e9:   # the publisher is done: take what came
                break
        Path(out).write_text(json.dumps({"t": t[:count], "lat_ms": lat[:count], "probes": probes[:count]}))
        sub.undeclare()
    else:
        pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        body = bytearray(np.random.default_rng(0).bytes(size))
        t_end = time.monotonic() + 30   # like the framework's outputs: wait for Zenoh to match the subscriber
        while not pub.matching_status.matching and time.monotonic() < t_end:
            time.sleep(0.01)
        time.sleep(0.5)
        period = 1.0 / rate if rate > 0 else 0.0
        nxt = time.monotonic()
        probes = []
        for i in range(count + 50):   # a few extra in case the first ones raced the subscription
            if period:
                nxt += period
                while time.monotonic() < nxt:
                    time.sleep(max(0.0, nxt - time.monotonic()))
            t0 = time.time_ns()
            body[:8] = t0.to_bytes(8, "little")
            data = bytes(body)
            t1 = time.time_ns()
            pub.put(data, attachment=bus.attachment(i, 0, 1))
            if prof:
                probes.append((t0, t1, time.time_ns()))
        if prof:
            Path(out + ".pub").write_text(json.dumps(probes))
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


def _run_raw(hub: str, size: int, rate: float, count: int, work: Path, tag: str) -> Path:
    out = work / f"raw-{tag}.json"
    key = f"bench/raw/{tag}"
    args = [hub, key, str(size), str(rate), str(count), str(out)]
    env = bus.process_env(dict(os.environ))   # the allocator the graph's processes get (bus.MALLOC_TUNABLES)
    sub = subprocess.Popen([sys.executable, "-m", "pipeline.bench_transport", "--child", "sub", *args], env=env)
    t_end = time.monotonic() + 30
    while not Path(str(out) + ".ready").exists() and time.monotonic() < t_end:
        time.sleep(0.02)
    pub = subprocess.Popen([sys.executable, "-m", "pipeline.bench_transport", "--child", "pub", *args], env=env)
    pub.wait(timeout=300)
    try:
        sub.wait(timeout=150)
    except subprocess.TimeoutExpired:
        sub.kill()
        sub.wait()
    if not out.exists():
        out.write_text(json.dumps({"t": [], "lat_ms": [], "probes": []}))
    return out


def _run_framework(size: int, rate: float, count: int, work: Path, tag: str) -> Path:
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
    return out


# Targets: payload -> (min throughput ratio, max p50 delta ms or None)
TARGETS = {"1.2MB": (0.8, 0.3), "3.7MB": (0.8, 0.3), "300KB": (0.6, None), "1KB": (0.3, None)}
COUNTS = {"1KB": 20000, "300KB": 600, "1.2MB": 400, "3.7MB": 200}
DEFAULT_REPEATS = 5


def _spread(xs: list[float]) -> dict:
    return {"min": min(xs), "median": statistics.median(xs), "max": max(xs)}


COMMON = ("repeats",)


def add_arguments(parser) -> None:
    parser.add_argument("--sizes", nargs="*", choices=list(SIZES), default=None,
                        help="payload sizes to run (default: all)")
    parser.add_argument("--profile", action="store_true",
                        help="time each stage of one message's path at 100 Hz instead (median µs per stage)")
    parser.set_defaults(repeats=DEFAULT_REPEATS)


def run(args=None) -> dict:
    if args is not None and getattr(args, "profile", False):
        return profile(getattr(args, "sizes", None))
    sizes = list(SIZES.items())
    if args is not None and getattr(args, "sizes", None):
        sizes = [(k, SIZES[k]) for k in args.sizes]
    repeats = (getattr(args, "repeats", None) if args is not None else None) or DEFAULT_REPEATS
    load_before = machine_load()
    print(_load_line("before", load_before), flush=True)
    results = {}
    with _hub_and_scratch() as (hub_ep, work):
        for label, size in sizes:
            count = COUNTS.get(label, 400)
            rows = {"framework": [], "raw": []}
            for r in range(repeats):     # interleaved, so both see the same machine load
                for kind in ("raw", "framework"):
                    tag = f"{label}-{kind}-{r}"
                    if kind == "raw":
                        thr = _stats(_run_raw(hub_ep, size, 0.0, count, work, tag + "-thr"), size)
                        lat = _stats(_run_raw(hub_ep, size, 100.0, 200, work, tag + "-lat"), size)
                    else:
                        thr = _stats(_run_framework(size, 0.0, count, work, tag + "-thr"), size)
                        lat = _stats(_run_framework(size, 100.0, 200, work, tag + "-lat"), size)
                    rows[kind].append({"msg_s": thr["msg_s"], "MB_s": thr["MB_s"],
                                       "p50_ms": lat["p50_ms"], "p99_ms": lat["p99_ms"]})
                print(f"  {label} repeat {r + 1}/{repeats}: raw {rows['raw'][-1]['msg_s']:.0f} msg/s, "
                      f"framework {rows['framework'][-1]['msg_s']:.0f} msg/s, load {os.getloadavg()[0]:.2f}",
                      flush=True)
            med = {k: {m: statistics.median(x[m] for x in v) for m in v[0]} for k, v in rows.items()}
            med["spread"] = {k: {"msg_s": _spread([x["msg_s"] for x in v]),
                                 "p50_ms": _spread([x["p50_ms"] for x in v])} for k, v in rows.items()}
            pair = [f["msg_s"] / r_["msg_s"] for f, r_ in zip(rows["framework"], rows["raw"]) if r_["msg_s"] > 0]
            med["ratio_per_repeat"] = pair
            med["ratio_throughput"] = med["framework"]["msg_s"] / med["raw"]["msg_s"]
            med["delta_p50_ms"] = med["framework"]["p50_ms"] - med["raw"]["p50_ms"]
            results[label] = med
    load_after = machine_load()

    summary = {"repeats": repeats, "load_before": load_before, "load_after": load_after,
               "results": results, "targets": {}}
    for label, (min_ratio, max_dp50) in TARGETS.items():
        med = results.get(label)
        if med is None:
            continue
        summary["targets"][label] = bool(med["ratio_throughput"] >= min_ratio
                                         and (max_dp50 is None or med["delta_p50_ms"] <= max_dp50))
    if "1.2MB" in summary["targets"]:
        summary["target_met"] = summary["targets"]["1.2MB"]
    return summary


def format_table(summary: dict) -> str:
    """The table (each side's median and min / median / max over the repeats), the load after, and
    one verdict line per target."""
    if summary.get("profile"):      # --profile printed its own tables
        return ""
    results = summary["results"]
    lines = [f"{'payload':<8} {'path':<10} {'msg/s':>10} {'MB/s':>9} {'p50 ms':>8} {'p99 ms':>8}   "
             f"{'msg/s min / median / max':>28}"]
    for label, med in results.items():
        for kind in ("raw", "framework"):
            m, sp = med[kind], med["spread"][kind]["msg_s"]
            lines.append(f"{label:<8} {kind:<10} {m['msg_s']:>10.0f} {m['MB_s']:>9.1f} {m['p50_ms']:>8.3f} "
                         f"{m['p99_ms']:>8.3f}   {sp['min']:>8.0f} / {sp['median']:>8.0f} / {sp['max']:>8.0f}")
        pr = med["ratio_per_repeat"] or [float("nan")]
        lines.append(f"{'':<8} {'ratio':<10} {med['ratio_throughput']:>9.2f}x {'':>9} {med['delta_p50_ms']:>+8.3f}   "
                     f"per repeat {min(pr):.2f} / {statistics.median(pr):.2f} / {max(pr):.2f}")
    lines.append(_load_line("after", summary["load_after"]))
    for label, (min_ratio, max_dp50) in TARGETS.items():
        if label not in summary["targets"]:
            continue
        med = results[label]
        want = f">= {min_ratio}x raw throughput" + (f", <= +{max_dp50} ms p50" if max_dp50 is not None else "")
        got = f"{med['ratio_throughput']:.2f}x" + (f", {med['delta_p50_ms']:+.2f} ms" if max_dp50 is not None else "")
        lines.append(f"target at {label} ({want}): {'met' if summary['targets'][label] else 'NOT met'} ({got})")
    return "\n".join(lines)


# --- where the time goes: one message's path, stage by stage -----------------------------------------

PUB_STAGES = ("build message", "encode (CDR)", "attachment", "put", "tap + ledger + counters")
SUB_STAGES = ("transit (put -> callback)", "payload to_bytes", "attachment parse", "enqueue (lock, notify)",
              "queue wait (-> worker)", "decode (CDR, numpy views)", "handler")


def _profile_framework(size: int, count: int, work: Path, tag: str) -> dict:
    pdir = work / f"prof-{tag}"
    pdir.mkdir()
    os.environ["LAUNDRY_PROFILE_DIR"] = str(pdir)
    try:
        _run_framework(size, 100.0, count, work, tag)
    finally:
        del os.environ["LAUNDRY_PROFILE_DIR"]
    src = json.loads((pdir / "src.json").read_text())
    sink = json.loads((pdir / "sink.json").read_text())
    pub = {p[0]: p for p in src["publish"]}
    cb = {(c[0], c[1]): c for c in sink["callback"]}
    stages: dict[str, list[float]] = {k: [] for k in PUB_STAGES + SUB_STAGES + ("total",)}
    for epoch, seq, st, d0, d1, d2 in sink["deliver"]:
        p, c = pub.get(seq), cb.get((epoch, seq))
        if p is None or c is None or epoch != src["epoch"]:
            continue
        _, t0, t1, t2, t3, t4 = p
        _, _, c0, c1, c2, c3 = c
        vals = (t0 - st, t1 - t0, t2 - t1, t3 - t2, t4 - t3,
                c0 - t2, c1 - c0, c2 - c1, c3 - c2, d0 - c3, d1 - d0, d2 - d1, d2 - st)
        for k, v in zip(PUB_STAGES + SUB_STAGES + ("total",), vals):
            stages[k].append(v / 1e3)
    return {k: statistics.median(v) if v else float("nan") for k, v in stages.items()}


def _profile_raw(hub: str, size: int, count: int, work: Path, tag: str) -> dict:
    os.environ["LAUNDRY_PROFILE_DIR"] = str(work)
    try:
        out = _run_raw(hub, size, 100.0, count, work, tag)
    finally:
        del os.environ["LAUNDRY_PROFILE_DIR"]
    pub = {p[0]: p for p in json.loads(Path(str(out) + ".pub").read_text())}
    st: dict[str, list[float]] = {"copy to bytes": [], "put": [], "transit (put -> callback)": [],
                                  "payload to_bytes": [], "total": []}
    for sent, c0, c1 in json.loads(out.read_text())["probes"]:
        p = pub.get(sent)
        if p is None:
            continue
        t0, t1, t2 = p
        for k, v in zip(st, (t1 - t0, t2 - t1, c0 - t1, c1 - c0, c1 - t0)):
            st[k].append(v / 1e3)
    return {k: statistics.median(v) if v else float("nan") for k, v in st.items()}


def profile(sizes=None, count: int = 300) -> dict:
    """Median µs per stage of one message's path at 100 Hz, framework and raw, per payload size."""
    labels = sizes or list(SIZES)
    load_before = machine_load()
    print(_load_line("before", load_before), flush=True)
    res = {}
    with _hub_and_scratch() as (hub_ep, work):
        for label in labels:
            res[label] = {"framework": _profile_framework(SIZES[label], count, work, f"{label}-fw"),
                          "raw": _profile_raw(hub_ep, SIZES[label], count, work, f"{label}-raw")}
    print(f"median µs per message at 100 Hz ({count} messages), framework path:")
    print(f"{'stage':<30}" + "".join(f"{label:>10}" for label in labels))
    for k in PUB_STAGES + SUB_STAGES + ("total",):
        print(f"{k:<30}" + "".join(f"{res[label]['framework'][k]:>10.1f}" for label in labels))
    print("raw zenoh-python, same run:")
    for k in res[labels[0]]["raw"]:
        print(f"{k:<30}" + "".join(f"{res[label]['raw'][k]:>10.1f}" for label in labels))
    print(_load_line("after", machine_load()))
    return {"profile": True, "load_before": load_before, "results": res}


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        role, hub, key, size, rate, count, out = sys.argv[2:9]
        _raw_child(role, hub, key, int(size), float(rate), int(count), out)
        sys.exit(0)
    from .measure import execute

    raise SystemExit(execute("bench", "transport", sys.modules[__name__], sys.argv[1:]))
