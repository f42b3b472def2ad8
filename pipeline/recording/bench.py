"""``laundry bench record``: recorder throughput against the raw ``mcap`` Writer, same run.

Two parts:

1. *writer*: in one process, the same messages through the raw ``mcap.writer.Writer``
   (``add_message`` + ``finish``) and through :class:`RecordingWriter` (channel lookup, stamp,
   gap count, flush timer, stats), timed in the process's CPU time (``time.process_time``: what
   the other work on a shared machine takes from it does not count), raw and ours alternating, for a 640x480 float32 depth frame (1.2 MB, a synthetic depth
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


def _raw(path: Path, data: list[bytes], compression: str, typename: str) -> tuple[float, float]:
    """(messages per CPU second, per wall second) of the raw mcap Writer."""
    from mcap.writer import Writer

    t, tw = time.process_time(), time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4 * 1024 * 1024, compression=COMPRESSIONS[compression])
        w.start(profile="ros2", library="bench")
        sid = w.register_schema(typename, "ros2msg", msgs.msgdef(typename).encode())
        cid = w.register_channel("laundry/bench", "cdr", sid)
        for i, d in enumerate(data):
            w.add_message(cid, T0 + i, d, T0 + i, i)
        w.finish()
    return len(data) / (time.process_time() - t), len(data) / (time.perf_counter() - tw)


def _recorder(path: Path, data: list[bytes], compression: str, typename: str) -> tuple[float, float]:
    t, tw = time.process_time(), time.perf_counter()
    w = RecordingWriter(path, WriterParams(compression=compression))
    for i, d in enumerate(data):
        w.write("laundry/bench", typename, d, T0 + i, (i + 1, T0, 1))
    w.close()
    return len(data) / (time.process_time() - t), len(data) / (time.perf_counter() - tw)


def bench_writer(work: Path, repeats: int) -> dict:
    out = {}
    cases = [("depth", c) for c in ("none", "lz4", "zstd")] + [("depth-mm", "lz4"), ("depth-mm", "zstd"),
                                                                ("1KB", "lz4")]
    for kind, comp in cases:
        depth = kind.startswith("depth")
        n = 60 if depth else 20000
        data = _messages(kind, n)
        typename = "sensor_msgs/msg/Image" if depth else "std_msgs/msg/String"
        raw, rec, raw_wall = [], [], []
        for r in range(repeats):
            cpu, wall = _raw(work / "raw.mcap", data, comp, typename)
            raw.append(cpu)
            raw_wall.append(wall)
            rec.append(_recorder(work / "rec.mcap", data, comp, typename)[0])
        size = (work / "rec.mcap").stat().st_size
        row = {"raw_msg_s": statistics.median(raw), "recorder_msg_s": statistics.median(rec),
               "raw_wall_msg_s": statistics.median(raw_wall),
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

DEPTH_STREAMS = 3


def default_graph_with_depth(streams: int = DEPTH_STREAMS, rate_hz: float = 30.0, base: Path | None = None) -> str:
    """The default graph (``pipeline.yaml`` of the current directory, or of the project) with
    ``streams`` more 640x480 depth sources at ``rate_hz``, as YAML text. The world's scene cache
    is kept where ``laundry run`` keeps it (``runs/sim_cache`` of the current directory)."""
    import yaml

    path = base or (Path.cwd() / "pipeline.yaml")
    if not path.exists():
        path = Path(__file__).resolve().parents[2] / "pipeline.yaml"
    g = yaml.safe_load(path.read_text())
    g["name"] = "bench-record-default"
    for n in g["nodes"]:
        cache = (n.get("params") or {}).get("cache_dir")
        if cache and not Path(cache).is_absolute():
            n["params"]["cache_dir"] = str(Path.cwd() / cache)
    for i in range(streams):
        g["nodes"].append({"id": f"depth{i + 1}", "operator": "pipeline.recording.bench:DepthSource",
                           "params": {"rate_hz": rate_hz}})
    return yaml.safe_dump(g, sort_keys=False)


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
                             "--record", str(rec), "--rerun", "off"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=work, start_new_session=True)
    import threading

    lines: list[str] = []
    pump = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    pump.start()
    nodes = graph_text.count("operator:")
    t_end = time.monotonic() + 180   # a loaded machine can take a minute to start a graph
    while (time.monotonic() < t_end and proc.poll() is None
           and sum("INFO running (pid" in ln for ln in list(lines)) < nodes):
        time.sleep(0.1)
    time.sleep(seconds + 1.0)     # every node runs: the measured stretch
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=180)
    pump.join(timeout=10)
    out = "".join(lines)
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


MIN_RATIO = 0.8   # target: the recorder at least this fraction of the raw mcap Writer, same compression
DEFAULT_REPEATS = 5
COMMON = ("repeats",)


def add_arguments(parser) -> None:
    parser.set_defaults(repeats=DEFAULT_REPEATS)


def run(args=None) -> dict:
    from ..load import load_line, machine_load

    repeats = (getattr(args, "repeats", None) if args is not None else None) or DEFAULT_REPEATS
    live_s = float(os.environ.get("LAUNDRY_BENCH_RECORD_S", "8"))
    load_before = machine_load()
    print(load_line("before", load_before), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        writer = bench_writer(work, repeats)
        live = {
            f"depth30x{DEPTH_STREAMS}+default": _live(work, "d30", default_graph_with_depth(), live_s, "lz4"),
            "depth-max/lz4": _live(work, "dmax", GRAPH_LIVE.format(rate=0, extra=""), live_s / 2, "lz4"),
            "depth-max/none": _live(work, "dmaxn", GRAPH_LIVE.format(rate=0, extra=""), live_s / 2, "none"),
            "1KB-max/lz4": _live(work, "small", SMALL, live_s / 2, "lz4"),
        }
    load_after = machine_load()
    # live rates are wall-clock: against the raw Writer's wall-clock rate of the same run
    raw_of = {"depth-max/lz4": writer["depth/lz4"]["raw_wall_msg_s"],
              "depth-max/none": writer["depth/none"]["raw_wall_msg_s"],
              "1KB-max/lz4": writer["1KB/lz4"]["raw_wall_msg_s"]}
    live_ratio = {}
    for name, res in live.items():
        for key, r in res.items():
            if isinstance(r, dict) and name in raw_of and key.endswith(("/depth", "/image")):
                live_ratio[name] = r["rate_hz"] / raw_of[name]
    d30 = live[f"depth30x{DEPTH_STREAMS}+default"]
    streams = {k: r for k, r in d30.items() if isinstance(r, dict) and k.split("/")[-2].startswith("depth")
               and k.endswith("/depth")}
    missed = sum((r.get("missed") or 0) for r in d30.values() if isinstance(r, dict))
    target_live = bool(len(streams) == DEPTH_STREAMS and missed == 0
                       and all(r["rate_hz"] >= 29.0 for r in streams.values()))
    ratios = {k: r["ratio"] for k, r in writer.items()}
    return {"repeats": repeats, "live_s": live_s, "load_before": load_before, "load_after": load_after,
            "writer": writer, "live": live, "raw_wall_of": raw_of, "live_ratio": live_ratio,
            "targets": {"live_0_missed_30hz": target_live,
                        "writer_ratio": all(v >= MIN_RATIO for v in ratios.values()),
                        "live_ratio": all(v >= MIN_RATIO for v in live_ratio.values())},
            "target_met": bool(target_live and all(v >= MIN_RATIO for v in ratios.values())
                               and all(v >= MIN_RATIO for v in live_ratio.values()))}


def format_table(summary: dict) -> str:
    from ..load import load_line

    writer, live, raw_of = summary["writer"], summary["live"], summary["raw_wall_of"]
    lines = [f"{'writer (one process, per CPU s)':<32} {'raw msg/s':>10} {'recorder':>10} {'ratio':>6} "
             f"{'MB/msg':>7} {'file/in':>8}"]
    for k, r in writer.items():
        lines.append(f"{k:<32} {r['raw_msg_s']:>10.0f} {r['recorder_msg_s']:>10.0f} {r['ratio']:>6.2f} "
                     f"{r['bytes_per_msg'] / 1e6:>7.3f} {r['file_ratio']:>8.2f}")
    lines.append("")
    lines.append(f"{'live run (laundry run --record)':<34} {'key':<28} {'received':>8} {'missed':>7} {'msg/s':>8} "
                 f"{'vs raw':>7}")
    for name, res in live.items():
        for key, r in res.items():
            if not isinstance(r, dict):
                continue
            ratio = r["rate_hz"] / raw_of[name] if name in raw_of else float("nan")
            lines.append(f"{name:<34} {key:<28} {r['received']:>8} {str(r['missed']):>7} {r['rate_hz']:>8.1f} "
                         f"{ratio:>7.2f}")
    lines.append(load_line("after", summary["load_after"]))
    d30 = live[f"depth30x{DEPTH_STREAMS}+default"]
    streams = [r for k, r in d30.items() if isinstance(r, dict) and k.split("/")[-2].startswith("depth")
               and k.endswith("/depth")]
    missed = sum((r.get("missed") or 0) for r in d30.values() if isinstance(r, dict))
    rates = ", ".join(f"{r['rate_hz']:.1f}" for r in streams)
    t = summary["targets"]
    wr = ", ".join(f"{k} {r['ratio']:.2f}x" for k, r in writer.items())
    lines.append(f"target ({DEPTH_STREAMS} x 640x480 depth at 30 Hz + the default graph, 0 missed on every key, "
                 f"each stream >= 29 Hz recorded): {'met' if t['live_0_missed_30hz'] else 'NOT met'} "
                 f"({missed} missed; streams at {rates} Hz)")
    lines.append(f"target (recorder >= {MIN_RATIO}x the raw mcap Writer, same compression, one process): "
                 f"{'met' if t['writer_ratio'] else 'NOT met'} "
                 f"({wr})")
    lines.append(f"target (live recorder sustained rate >= {MIN_RATIO}x the raw mcap Writer's wall-clock rate, "
                 f"same compression): {'met' if t['live_ratio'] else 'NOT met'} "
                 f"({', '.join(f'{k} {v:.2f}x' for k, v in summary['live_ratio'].items())})")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    from ..measure import execute

    raise SystemExit(execute("bench", "record", sys.modules[__name__], sys.argv[1:]))
