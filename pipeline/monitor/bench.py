"""``laundry bench monitor``: the pipeline's throughput with and without the Rerun monitor, same run.

Graph: ``BytesSource`` (640x480 32FC1 depth, 1.2 MB, as fast as it can) -> ``ImageRelay`` (a
stand-in perception stage) -> ``RateSink`` (counts arrivals). Each repetition runs the graph twice
with ``laundry run`` - without the monitor, then with ``--rerun save`` to a scratch .rrd (order
alternates between repetitions so drift of a shared machine does not favour one side) - and takes
the sink's received rate over the steady part (after the first second of traffic). The monitor
logs the source's and relay's images as ``DepthImage`` (keep latest, at most ``max_rate_hz`` per
key). Prints a table and one JSON line with the medians and the ratio with / without.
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

GRAPH = """\
name: bench-monitor
rerun: {{depth_key_words: [image], max_rate_hz: {max_rate_hz}}}
nodes:
  - id: src
    operator: pipeline.examples:BytesSource
    params: {{size_bytes: {size_bytes}, rate_hz: 0}}
  - id: relay
    operator: pipeline.monitor.fakes:ImageRelay
    inputs: {{image: src/image}}
  - id: sink
    operator: pipeline.monitor.fakes:RateSink
    inputs: {{image: relay/image}}
    params: {{path: "{sink}", report_s: 0.25}}
"""


def steady_rate(rows: list[dict], skip_s: float = 1.0) -> float:
    """msg/s between the first report ``skip_s`` after traffic started and the last report."""
    live = [r for r in rows if r["count"] > 0]
    if len(live) < 2:
        return 0.0
    t0 = live[0]["t"] + skip_s
    window = [r for r in live if r["t"] >= t0]
    if len(window) < 2:
        window = live
    dt = window[-1]["t"] - window[0]["t"]
    return (window[-1]["count"] - window[0]["count"]) / dt if dt > 0 else 0.0


def run_once(work: Path, with_monitor: bool, duration_s: float, size_bytes: int, max_rate_hz: float) -> dict:
    tag = "with" if with_monitor else "without"
    d = work / f"{tag}-{time.monotonic_ns()}"
    d.mkdir(parents=True)
    sink = d / "sink.jsonl"
    gpath = d / "graph.yaml"
    gpath.write_text(GRAPH.format(size_bytes=size_bytes, sink=sink, max_rate_hz=max_rate_hz))
    cmd = [sys.executable, "-m", "pipeline", "run", str(gpath), "--run-dir", str(d / "run"),
           "--duration", str(duration_s)]
    if with_monitor:
        cmd += ["--rerun", "save", str(d / "bench.rrd")]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=d, timeout=duration_s + 90)
    rows = [json.loads(line) for line in sink.read_text().splitlines() if line.strip()] if sink.exists() else []
    res = {"with_monitor": with_monitor, "rate_hz": steady_rate(rows), "received": rows[-1]["count"] if rows else 0,
           "exit": out.returncode}
    report = d / "run" / "monitor-report.json"
    if with_monitor and report.exists():
        r = json.loads(report.read_text())
        img = r["keys"].get("laundry/relay/image", {})
        res.update(monitor_logged=r["logged"], monitor_skipped=r["skipped"],
                   monitor_image_logged=img.get("logged", 0), monitor_image_received=img.get("received", 0),
                   rrd_mb=round((d / "bench.rrd").stat().st_size / 1e6, 1) if (d / "bench.rrd").exists() else 0.0)
    # The scratch .rrd can be large: remove it, keep nothing of the run.
    for p in sorted(d.rglob("*"), reverse=True):
        p.unlink() if p.is_file() or p.is_symlink() else p.rmdir()
    d.rmdir()
    return res


def run(args=None) -> dict:
    repeats = int(getattr(args, "repeats", 3) or 3)
    duration_s = float(getattr(args, "duration", None) or os.environ.get("LAUNDRY_BENCH_MONITOR_S", 8.0))
    size_bytes = 640 * 480 * 4
    max_rate_hz = 30.0
    runs: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="laundry-bench-monitor-") as tmp:
        work = Path(tmp)
        for i in range(repeats):
            order = (False, True) if i % 2 == 0 else (True, False)
            for with_monitor in order:
                r = run_once(work, with_monitor, duration_s, size_bytes, max_rate_hz)
                runs.append(r)
                print(f"  repeat {i + 1}/{repeats} {'with' if with_monitor else 'without':>7} monitor: "
                      f"{r['rate_hz']:7.1f} msg/s at the sink" +
                      (f"; monitor logged {r.get('monitor_image_logged', 0)} of "
                       f"{r.get('monitor_image_received', 0)} relay images" if with_monitor else ""), flush=True)
    without = [r["rate_hz"] for r in runs if not r["with_monitor"]]
    with_ = [r["rate_hz"] for r in runs if r["with_monitor"]]
    med_without, med_with = statistics.median(without), statistics.median(with_)
    mon = [r for r in runs if r["with_monitor"]]
    result = {
        "bench": "monitor", "payload_bytes": size_bytes, "duration_s": duration_s, "repeats": repeats,
        "max_rate_hz_per_key": max_rate_hz,
        "without_monitor_msg_s": round(med_without, 1), "with_monitor_msg_s": round(med_with, 1),
        "ratio_with_over_without": round(med_with / med_without, 3) if med_without else None,
        "monitor_logged_relay_images_per_s": round(statistics.median(
            [r.get("monitor_image_logged", 0) / duration_s for r in mon]), 1),
        "monitor_skipped_median": statistics.median([r.get("monitor_skipped", 0) for r in mon]),
        "runs": runs,
    }
    print(f"\n{'case':<18} {'sink msg/s (median)':>20} {'runs':>30}")
    print(f"{'without monitor':<18} {med_without:>20.1f} {', '.join(f'{x:.0f}' for x in without):>30}")
    print(f"{'with monitor':<18} {med_with:>20.1f} {', '.join(f'{x:.0f}' for x in with_):>30}")
    print(f"ratio with/without: {result['ratio_with_over_without']}; monitor logged "
          f"{result['monitor_logged_relay_images_per_s']} relay images/s (keep latest, <= {max_rate_hz:.0f}/s per key)")
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}))
    return result


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=8.0)
    run(ap.parse_args())
