"""``laundry bench record``: recorder throughput against the raw ``mcap`` Writer, same run.

Two parts:

1. *writer*: in one process, the same messages through the raw ``mcap.writer.Writer``
   (``add_message`` + ``finish``) and through :class:`RecordingWriter` (channel lookup, stamp,
   gap count, flush timer, stats), for a 640x480 float32 depth frame (1.2 MB, a synthetic depth
   scene with 1 mm Gaussian noise: the worst case for compression) with each compression, the
   same frame quantized to millimetres (what a 16UC1 sensor gives), and 1 KB messages. Messages per second, medians of ``repeats``; ratio = recorder / raw.
2. *live*: real graphs with ``laundry run --record``: (a) a 30 Hz 640x480 depth source plus the
   default graph's nodes, for ``live_s`` seconds: received and missed counts (the target: zero
   missed); (b) the depth source and (c) a 1 KB source publishing as fast as they can with blocking
   congestion control, so the recorder sets the pace: its sustained rate from the recording.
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

import numpy as np

from .. import bus, msgs
from ..node import Operator, Output, Param
from .writer import COMPRESSIONS, RecordingWriter, WriterParams

T0 = 1_700_000_000_000_000_000


def depth_frame(seed: int = 0, shape=(480, 640)) -> np.ndarray:
    """A synthetic 640x480 depth scene: bin floor at 0.8 m, a cloth heap, 1 mm noise, no-data holes."""
    rng = np.random.default_rng(seed)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    d = 0.8 - 0.15 * np.exp(-(((xx - w * 0.5) / (w * 0.2)) ** 2 + ((yy - h * 0.5) / (h * 0.25)) ** 2))
    d += 0.01 * np.sin(xx / 9.0) * np.cos(yy / 13.0)
    d += rng.normal(0, 0.001, size=shape).astype(np.float32)
    d = d.astype(np.float32)
    d[rng.random(shape) < 0.02] = np.nan
    return d


class DepthSource(Operator):
    """Publishes a 640x480 32FC1 depth frame at ``rate_hz`` (0 = as fast as possible)."""

    outputs = {"depth": Output("sensor_msgs/msg/Image")}
    params = {"rate_hz": Param(float, 30.0, "publish rate (0 = as fast as possible)", unit="Hz")}

    def setup(self):
        self.frame = depth_frame()
        self.add_timer(1.0 / self.params.rate_hz if self.params.rate_hz > 0 else 1e-6, self.tick)

    def tick(self):
        self.publish("depth", msgs.depth_image(self.frame, time.time_ns(), "camera"))


def _messages(kind: str, n: int) -> list[bytes]:
    if kind.startswith("depth"):
        frames = [depth_frame(i) for i in range(4)]
        if kind == "depth-mm":     # quantized to millimetres, as from a 16UC1 sensor
            frames = [(np.round(f * 1000) / 1000).astype(np.float32) for f in frames]
        return [bytes(msgs.encode(msgs.depth_image(frames[i % 4], T0 + i, "camera"))) for i in range(n)]
    rng = np.random.default_rng(0)
    return [bytes(msgs.encode(msgs.make("std_msgs/msg/String", data=rng.bytes(500).hex()))) for _ in range(n)]


def _raw(path: Path, data: list[bytes], compression: str, typename: str) -> float:
    from mcap.writer import Writer

    t = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4 * 1024 * 1024, compression=COMPRESSIONS[compression])
        w.start(profile="ros2", library="bench")
        sid = w.register_schema(typename, "ros2msg", msgs.msgdef(typename).encode())
        cid = w.register_channel("laundry/bench", "cdr", sid)
        for i, d in enumerate(data):
            w.add_message(cid, T0 + i, d, T0 + i, i)
        w.finish()
    return len(data) / (time.perf_counter() - t)


def _recorder(path: Path, data: list[bytes], compression: str, typename: str) -> float:
    t = time.perf_counter()
    w = RecordingWriter(path, WriterParams(compression=compression))
    for i, d in enumerate(data):
        w.write("laundry/bench", typename, d, T0 + i, (i + 1, T0, 1))
    w.close()
    return len(data) / (time.perf_counter() - t)


def bench_writer(work: Path, repeats: int) -> dict:
    out = {}
    cases = [("depth", c) for c in ("none", "lz4", "zstd")] + [("depth-mm", "lz4"), ("depth-mm", "zstd"),
                                                                ("1KB", "lz4")]
    for kind, comp in cases:
        depth = kind.startswith("depth")
        n = 60 if depth else 20000
        data = _messages(kind, n)
        typename = "sensor_msgs/msg/Image" if depth else "std_msgs/msg/String"
        raw, rec = [], []
        for r in range(repeats):
            raw.append(_raw(work / "raw.mcap", data, comp, typename))
            rec.append(_recorder(work / "rec.mcap", data, comp, typename))
        size = (work / "rec.mcap").stat().st_size
        row = {"raw_msg_s": statistics.median(raw), "recorder_msg_s": statistics.median(rec),
               "bytes_per_msg": len(data[0]), "file_ratio": size / sum(len(d) for d in data)}
        row["ratio"] = row["recorder_msg_s"] / row["raw_msg_s"]
        out[f"{kind}/{comp}"] = row
    return out


GRAPH_LIVE = """\
name: bench-record
nodes:
  - id: camera
    operator: pipeline.recording.bench:DepthSource
    params: {{rate_hz: {rate}}}
{extra}"""

DEFAULT_NODES = """\
  - id: counter
    operator: pipeline.examples:Counter
    params: {rate_hz: 10}
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {x: counter/value}
"""

SMALL = """\
name: bench-record-1kb
nodes:
  - id: small
    operator: pipeline.examples:BytesSource
    params: {size_bytes: 1000, rate_hz: 0}
"""


def _live(work: Path, name: str, graph_text: str, seconds: float, compression: str) -> dict:
    from .fileinfo import read_info

    g = work / f"{name}.yaml"
    g.write_text(graph_text + f"record: {{compression: {compression}}}\n")
    rec = work / f"{name}.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "run", str(g), "--run-dir", str(work / name),
                             "--record", str(rec)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=work, start_new_session=True)
    ready = work / name / "recorder.ready"
    t_end = time.monotonic() + 60
    while not ready.exists() and time.monotonic() < t_end and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(seconds + 2.0)     # node start-up, then the measured stretch
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=120)[0]
    info = read_info(rec)
    res = {}
    for key, c in info.channels.items():
        if key.split("/")[1:2] and key.split("/")[1] in bus.FRAMEWORK_CHUNKS:
            continue
        res[key] = {"received": c.count, "missed": c.missed, "rate_hz": c.rate_hz}
    res["exit_status"] = proc.returncode
    if proc.returncode != 0:
        res["output_tail"] = out[-2000:]
    return res


COMMON = ("repeats",)


def run(args=None) -> dict:
    repeats = getattr(args, "repeats", 3) if args is not None else 3
    live_s = float(os.environ.get("LAUNDRY_BENCH_RECORD_S", "8"))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        writer = bench_writer(work, repeats)
        live = {
            "depth30+default": _live(work, "d30", GRAPH_LIVE.format(rate=30, extra=DEFAULT_NODES), live_s, "lz4"),
            "depth-max/lz4": _live(work, "dmax", GRAPH_LIVE.format(rate=0, extra=""), live_s / 2, "lz4"),
            "depth-max/none": _live(work, "dmaxn", GRAPH_LIVE.format(rate=0, extra=""), live_s / 2, "none"),
            "1KB-max/lz4": _live(work, "small", SMALL, live_s / 2, "lz4"),
        }
    d30 = live["depth30+default"].get("laundry/camera/depth", {})
    target = bool(d30 and d30["missed"] == 0 and d30["rate_hz"] >= 29.0
                  and all((r.get("missed") or 0) == 0 for r in live["depth30+default"].values() if isinstance(r, dict)))
    return {"bench": "record", "repeats": repeats, "live_s": live_s, "writer": writer, "live": live,
            "target_met": target}


def format_table(summary: dict) -> str:
    writer, live = summary["writer"], summary["live"]
    lines = [f"{'writer (one process)':<22} {'raw msg/s':>10} {'recorder':>10} {'ratio':>6} {'MB/msg':>7} {'file/in':>8}"]
    for k, r in writer.items():
        lines.append(f"{k:<22} {r['raw_msg_s']:>10.0f} {r['recorder_msg_s']:>10.0f} {r['ratio']:>6.2f} "
                     f"{r['bytes_per_msg'] / 1e6:>7.3f} {r['file_ratio']:>8.2f}")
    lines.append("")
    lines.append(f"{'live run (laundry run --record)':<34} {'key':<24} {'received':>8} {'missed':>7} {'msg/s':>8} {'vs raw':>7}")
    raw_of = {"depth-max/lz4": writer["depth/lz4"]["raw_msg_s"], "depth-max/none": writer["depth/none"]["raw_msg_s"],
              "1KB-max/lz4": writer["1KB/lz4"]["raw_msg_s"]}
    for name, res in live.items():
        for key, r in res.items():
            if not isinstance(r, dict):
                continue
            ratio = r["rate_hz"] / raw_of[name] if name in raw_of else float("nan")
            lines.append(f"{name:<34} {key:<24} {r['received']:>8} {str(r['missed']):>7} {r['rate_hz']:>8.1f} {ratio:>7.2f}")
    lines.append(f"target (30 Hz 640x480 depth + default graph, zero missed, >= 29 Hz recorded): "
                 f"{'met' if summary['target_met'] else 'NOT met'}")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    from ..measure import execute

    raise SystemExit(execute("bench", "record", sys.modules[__name__], sys.argv[1:]))
