"""``laundry bench WHAT``: benchmarks that print a table and a JSON line, with a same-run baseline.

Benchmarks are not tests: speed and memory targets live here, never in timed tests.
"""

from __future__ import annotations

import importlib
import importlib.util

# name -> (module:function taking the parsed args, help)
BENCHES = {
    "transport": ("pipeline.bench_transport:run", "framework message path vs raw zenoh-python (1 KB .. 3.7 MB)"),
    "record": ("pipeline.recording.bench:run", "recorder throughput vs the raw mcap Writer"),
    "monitor": ("pipeline.monitor.bench:run", "pipeline throughput with and without the Rerun monitor"),
    "sim": ("sim.bench:run", "settled scenes per hour per core; render + noise ms per frame"),
    "wrinkles": ("operators.wrinkles.bench:run", "wrinkle grasp pipeline ms per frame, stage by stage"),
    "hems": ("operators.hems.bench:run", "hem-element grasp points seconds per image"),
    "control": ("robot.bench:run", "controller tick p50/p99 vs pink"),
    "washer": ("operators.washer.bench:run", "registration + difference map seconds per frame"),
}


def _available(target: str) -> bool:
    mod = target.split(":")[0]
    try:
        return importlib.util.find_spec(mod) is not None
    except ModuleNotFoundError:
        return False


def cmd_bench(args) -> int:
    target, _ = BENCHES[args.what]
    mod, _, fn = target.partition(":")
    getattr(importlib.import_module(mod), fn)(args)
    return 0


def register(sub) -> None:
    b = sub.add_parser("bench", help="run a benchmark (table + JSON line, same-run baseline and ratio)")
    whats = {k: v for k, v in BENCHES.items() if _available(v[0])}
    b.add_argument("what", choices=sorted(whats), help="; ".join(f"{k}: {v[1]}" for k, v in sorted(whats.items())))
    b.add_argument("--repeats", type=int, default=3, help="repetitions; medians are reported (default 3)")
    b.add_argument("--sizes", nargs="*", default=None, help="transport: payload sizes to run (1KB 300KB 1.2MB 3.7MB)")
    b.set_defaults(func=cmd_bench)
