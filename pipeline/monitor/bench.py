"""``laundry bench monitor``: the pipeline's throughput with and without the Rerun monitor, in one run.

Graph: ``BytesSource`` (640x480 32FC1 depth, 1.2 MB) -> ``ImageRelay`` (a stand-in perception
stage) -> ``RateSink`` (reports its count and median latency every 0.25 s). One ``laundry run`` of
that graph per scenario; while it runs, the monitor is attached and detached in turns (off, on,
off, ..., off; ``phase_s`` each; ``save`` mode to a scratch .rrd, as ``laundry monitor`` attaches).
The sink's rate in each phase (from 1 s after the phase starts, so the monitor's start-up is not
counted) gives, per "on" phase, a ratio against the mean of the "off" phases on either side; the
median of those paired ratios is the figure, robust to the drift of a shared machine (two separate
runs of one configuration differed by 3x here). Scenarios: the source as fast as it can (the
publisher is the bottleneck, so this shows what one more subscriber of a 1.2 MB stream costs it)
and at a camera's 30 Hz (what a real graph sees). Two more runs at full speed attach, instead of the
monitor, a subscriber to the same taps that does nothing with them, and a Zenoh session that joins
the graph without subscribing (``null_subscriber``): they split what one more peer and the taps'
transport cost the graph from what the monitor's decoding and logging cost. Prints tables
and a JSON line.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GRAPH = """\
name: bench-monitor
rerun: {{depth_key_words: [image], max_rate_hz: {max_rate_hz}}}
nodes:
  - id: src
    operator: pipeline.examples:BytesSource
    params: {{size_bytes: {size_bytes}, rate_hz: {rate_hz}}}
  - id: relay
    operator: pipeline.monitor.fakes:ImageRelay
    inputs: {{image: src/image}}
  - id: sink
    operator: pipeline.monitor.fakes:RateSink
    inputs: {{image: relay/image}}
    params: {{path: "{sink}", report_s: 0.25}}
"""


def window_rate(rows: list[dict], t0: float, t1: float) -> float:
    """Sink msg/s between wall times t0 and t1 (from its periodic count reports)."""
    w = [r for r in rows if t0 <= r["t"] <= t1]
    if len(w) < 2 or w[-1]["t"] <= w[0]["t"]:
        return float("nan")
    return (w[-1]["count"] - w[0]["count"]) / (w[-1]["t"] - w[0]["t"])


def _read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def window_latency(rows: list[dict], t0: float, t1: float) -> float:
    vals = [r["latency_ms"] for r in rows if t0 <= r["t"] <= t1 and r.get("latency_ms") is not None]
    return statistics.median(vals) if vals else float("nan")


def run_phases(work: Path, cycles: int, phase_s: float, size_bytes: int, max_rate_hz: float,
               rate_hz: float = 0.0, exclude: tuple[str, ...] = (), attach: str = "monitor") -> dict:
    """``attach``: ``monitor`` (the Rerun monitor, save mode), ``null`` (``null_subscriber``) or
    ``session`` (``null_subscriber`` without subscriptions)."""
    from ..testing import wait_for
    from .launch import monitor_argv
    from .datapath import MonitorParams

    sink = work / "sink.jsonl"
    gpath = work / "graph.yaml"
    gpath.write_text(GRAPH.format(size_bytes=size_bytes, sink=sink, max_rate_hz=max_rate_hz, rate_hz=rate_hz))
    run_dir = work / "run"
    graph = subprocess.Popen([sys.executable, "-m", "pipeline", "run", str(gpath), "--run-dir", str(run_dir)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=work, start_new_session=True)
    phases: list[tuple[bool, float, float]] = []
    reports = []
    try:
        wait_for(lambda: (run_dir / "bus.json").exists(), 60, what="bus.json")
        endpoint = json.loads((run_dir / "bus.json").read_text())["endpoint"]
        wait_for(lambda: any(r["count"] > 20 for r in _read_rows(sink)), 90, what="traffic at the sink")
        params = MonitorParams(max_rate_hz=max_rate_hz, depth_key_words=("image",), exclude=exclude)
        stages_file = work / "stages.json"
        stages_file.write_text(json.dumps([{"node": n, "inputs": {}, "outputs": {f"laundry/{n}/image": "sensor_msgs/msg/Image"}}
                                           for n in ("src", "relay")]))
        for i in range(2 * cycles + 1):
            on = i % 2 == 1
            if not on:
                t0 = time.time()
                time.sleep(phase_s)
                phases.append((False, t0 + 1.0, time.time()))
                continue
            ready = work / f"ready-{i}"
            report = work / f"report-{i}.json"
            if attach in ("null", "session"):
                argv = [sys.executable, "-m", "pipeline.monitor.bench", "--null-subscriber", endpoint,
                        "--ready-file", str(ready)] + (["--no-subscriptions"] if attach == "session" else [])
            else:
                argv = monitor_argv("laundry", "save", str(work / f"m{i}.rrd"), stages_file, params, ready_file=ready,
                                    report_file=report, connect=endpoint)
            mon = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=work)
            wait_for(lambda: ready.exists() or mon.poll() is not None, 60, what="monitor ready")
            t0 = time.time()
            time.sleep(phase_s)
            phases.append((True, t0 + 1.0, time.time()))
            mon.send_signal(signal.SIGTERM)
            mon.wait(timeout=60)
            (work / f"m{i}.rrd").unlink(missing_ok=True)
            if report.exists():
                reports.append(json.loads(report.read_text()))
    finally:
        if graph.poll() is None:
            graph.send_signal(signal.SIGINT)
            try:
                graph.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(graph.pid, signal.SIGKILL)
    rows = _read_rows(sink)
    rates = [(on, window_rate(rows, t0, t1)) for on, t0, t1 in phases]
    latencies = [(on, window_latency(rows, t0, t1)) for on, t0, t1 in phases]
    paired = []
    for i in range(1, len(rates) - 1, 2):
        before, during, after = rates[i - 1][1], rates[i][1], rates[i + 1][1]
        paired.append(during / ((before + after) / 2))
    return {"rates": rates, "latencies": latencies, "paired_ratios": paired, "reports": reports}


def mapping_costs(repeats: int = 30) -> dict[str, float]:
    """Median ms per ``Mapper.log`` call (decode excluded) per message kind at camera size (640x480,
    ~19k-point cloud, 20 grasps), into a recording with no sink attached (the SDK still encodes and
    batches; what a sink costs on top runs on the SDK's own threads)."""
    import numpy as np
    import rerun as rr

    from .. import msgs
    from . import fakes
    from .mapping import Mapper

    rec = rr.RecordingStream("laundry-bench", recording_id="bench")
    rec.memory_recording()
    m = Mapper(rec)
    w, h = 640, 480
    K = fakes.intrinsics(w, h)
    st = time.time_ns()
    d = fakes.scene_depth(w, h, 0.0)
    cloud = fakes.backproject(d, K, stride=4)
    m.log("laundry/tf", "tf2_msgs/msg/TFMessage", msgs.tf_message([("world", "camera", fakes.camera_pose(), st)]))
    m.log("laundry/camera/camera_info", fakes.INFO, msgs.camera_info(K, w, h, st))
    cases = {
        "depth 640x480 32FC1 -> DepthImage": ("laundry/camera/depth", msgs.depth_image(d, st)),
        "entropy 640x480 32FC1 -> colour-mapped Image": ("laundry/wrinkles/entropy", msgs.depth_image(d, st)),
        "mask 640x480 mono8 -> SegmentationImage": ("laundry/hems/mask", msgs.mono8_image((d > 0.75).astype(np.uint8), st)),
        f"cloud {len(cloud)} pts -> Points3D": ("laundry/wrinkles/cloud", msgs.point_cloud(cloud, st, "camera")),
        "grasps 20 poses -> Arrows3D": ("laundry/wrinkles/grasps", msgs.pose_array(fakes.grasp_poses(cloud, 20), st, "camera")),
        "splines 10 x 50 pts -> LineStrips3D": ("laundry/wrinkles/splines",
                                                 msgs.line_strips([cloud[i * 50:(i + 1) * 50] for i in range(10)], st, "camera")),
    }
    out = {}
    for name, (key, msg) in cases.items():
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            m.log(key, msg.__msgtype__, msg)
            times.append((time.perf_counter() - t) * 1e3)
        out[name] = round(statistics.median(times), 3)
    rec.disconnect()
    return out


def null_subscriber(endpoint: str, ready_file: str, namespace: str = "laundry", subscribe: bool = True) -> None:
    """Subscribe to what the monitor subscribes to (the namespace's taps, health and logs) and drop
    every sample (``subscribe`` False: only a Zenoh session joined to the graph); runs until SIGTERM
    / SIGINT."""
    import threading

    import zenoh

    from .. import bus

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    session = zenoh.open(bus.config(connect=[endpoint], listen=["tcp/127.0.0.1:0"]))
    keys = [bus.tap_key(f"{namespace}/**"), bus.health_key(namespace, "*"), bus.log_key(namespace, "*")]
    keys = keys if subscribe else []
    subs = [session.declare_subscriber(k, lambda sample: None) for k in keys]
    Path(ready_file).touch()
    stop.wait()
    for sub in subs:
        sub.undeclare()
    session.close()


def _summary(r: dict, max_rate_hz: float) -> dict:
    off = [x for on, x in r["rates"] if not on]
    on_ = [x for on, x in r["rates"] if on]
    reps = r["reports"]
    img = [rep["keys"].get("laundry/relay/image", {}) for rep in reps]
    lat_off = [x for on, x in r["latencies"] if not on]
    lat_on = [x for on, x in r["latencies"] if on]
    return {
        "without_monitor_msg_s": round(statistics.median(off), 1), "with_monitor_msg_s": round(statistics.median(on_), 1),
        "ratio_with_over_without": round(statistics.median(r["paired_ratios"]), 3) if r["paired_ratios"] else None,
        "paired_ratios": [round(x, 3) for x in r["paired_ratios"]],
        "sink_latency_ms_without": round(statistics.median(lat_off), 2),
        "sink_latency_ms_with": round(statistics.median(lat_on), 2),
        "monitor_logged_relay_images_per_s": round(statistics.median(
            [i.get("logged", 0) / max(rep.get("wall_s", 1), 1e-6) for i, rep in zip(img, reps)]), 1) if reps else 0,
        "monitor_skipped_relay_images_median": statistics.median([i.get("skipped", 0) for i in img]) if img else 0,
        "monitor_busy_throttled_fraction_median": round(statistics.median(
            [rep.get("busy_throttled_s", 0) / max(rep.get("wall_s", 1), 1e-6) for rep in reps]), 2) if reps else 0,
        "monitor_cpu_cores_median": round(statistics.median(
            [rep.get("cpu_s", 0) / max(rep.get("wall_s", 1), 1e-6) for rep in reps]), 2) if reps else 0,
    }


def run(args=None) -> dict:
    """Two scenarios: the source as fast as it can (publisher-bound: shows what one more subscriber
    of a 1.2 MB stream costs the publisher) and at a camera's 30 Hz (what a real graph sees)."""
    cycles = int(getattr(args, "repeats", 3) or 3)
    phase_s = float(getattr(args, "duration", None) or os.environ.get("LAUNDRY_BENCH_MONITOR_PHASE_S", 5.0))
    size_bytes = 640 * 480 * 4
    max_rate_hz = 30.0
    result = {"bench": "monitor", "payload_bytes": size_bytes, "phase_s": phase_s, "cycles": cycles,
              "max_rate_hz_per_key": max_rate_hz, "scenarios": {}}
    for name, rate, attach in (("max_rate", 0.0, "monitor"), ("camera_30hz", 30.0, "monitor"),
                               ("max_rate_null_subscriber", 0.0, "null"), ("max_rate_idle_session", 0.0, "session")):
        with tempfile.TemporaryDirectory(prefix="laundry-bench-monitor-") as tmp:
            r = run_phases(Path(tmp), cycles, phase_s, size_bytes, max_rate_hz, rate_hz=rate, attach=attach)
        summ = _summary(r, max_rate_hz)
        result["scenarios"][name] = summ
        what = {"monitor": "the monitor", "null": "a subscriber to the taps that drops them",
                "session": "a Zenoh session joined to the graph, no subscription"}[attach]
        print(f"\n== source {'as fast as it can' if not rate else f'at {rate:.0f} Hz'}, on = {what} "
              f"(640x480 32FC1, {cycles} on phases of {phase_s:.0f} s between off phases)")
        print(f"{'phase':<6} {'monitor':<8} {'sink msg/s':>11} {'latency ms':>11}")
        for k, ((on, x), (_, lat)) in enumerate(zip(r["rates"], r["latencies"])):
            print(f"{k + 1:<6} {'on' if on else 'off':<8} {x:>11.1f} {lat:>11.2f}")
        print(f"median sink msg/s without {summ['without_monitor_msg_s']}, with {summ['with_monitor_msg_s']}; "
              f"paired ratio with/without {summ['ratio_with_over_without']} {summ['paired_ratios']}; "
              f"latency {summ['sink_latency_ms_without']} -> {summ['sink_latency_ms_with']} ms")
        print(f"monitor logged {summ['monitor_logged_relay_images_per_s']} relay images/s (keep latest, "
              f"<= {max_rate_hz:.0f}/s per key), skipped {summ['monitor_skipped_relay_images_median']} per phase, "
              f"{summ['monitor_cpu_cores_median']:.2f} cores, rate lowered for a busy machine "
              f"{100 * summ['monitor_busy_throttled_fraction_median']:.0f} % of the time")
    costs = mapping_costs()
    result["mapping_ms_per_message"] = costs
    return result


def format_table(result: dict) -> str:
    """The per-scenario phase tables are printed as each scenario ends; this is the mapping's cost."""
    lines = [f"\n{'monitor mapping, one message':<48} {'ms (median)':>12}"]
    lines += [f"{k:<48} {v:>12.3f}" for k, v in result["mapping_ms_per_message"].items()]
    return "\n".join(lines)


COMMON = ("repeats",)


def add_arguments(parser) -> None:
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="seconds per phase (default 5)")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="internal: the null subscriber of `laundry bench monitor`")
    ap.add_argument("--null-subscriber", metavar="ENDPOINT", required=True)
    ap.add_argument("--ready-file")
    ap.add_argument("--no-subscriptions", action="store_true")
    a = ap.parse_args()
    null_subscriber(a.null_subscriber, a.ready_file, subscribe=not a.no_subscriptions)
