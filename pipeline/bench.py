"""``laundry bench WHAT``: benchmarks that print a table and a JSON line, with a same-run baseline.

Benchmarks are not tests: speed and memory targets live here, never in timed tests.
"""

from __future__ import annotations

import importlib

# name -> (module:function, help, how it is called: "args" = fn(parsed args), prints its own table
# and JSON line; "repeats" = fn(repeats=N) and "plain" = fn(), returning a dict printed as JSON here)
BENCHES = {
    "transport": ("pipeline.bench_transport:run", "framework message path vs raw zenoh-python (1 KB .. 3.7 MB)", "args"),
    "record": ("pipeline.recording.bench:run", "recorder throughput vs the raw mcap Writer", "args"),
    "monitor": ("pipeline.monitor.bench:run", "pipeline throughput with and without the Rerun monitor", "args"),
    "sim": ("sim.bench:run", "settled scenes per hour per core; render + noise ms per frame", "args"),
    "wrinkles": ("operators.wrinkles.bench:run", "wrinkle grasp pipeline ms per frame, stage by stage", "repeats"),
    "hems": ("operators.hems.bench:run", "hem-element grasp points seconds per image", "args"),
    "control": ("robot.bench:run", "controller tick p50/p99 vs pink", "plain"),
    "washer": ("operators.washer.bench:run", "registration + difference map seconds per frame", "args"),
}


def _available(target: str) -> bool:
    """Whether that part of the project has landed, without importing it (verbs stay fast)."""
    from pathlib import Path

    parts = target.split(":")[0].split(".")
    base = Path(__file__).resolve().parent.parent
    return (base.joinpath(*parts).with_suffix(".py")).exists() or (base.joinpath(*parts) / "__init__.py").exists()


def cmd_bench(args) -> int:
    import json

    target, _, style = BENCHES[args.what]
    mod, _, fn = target.partition(":")
    func = getattr(importlib.import_module(mod), fn)
    if style == "args":
        func(args)
        return 0
    result = func(repeats=args.repeats or 3) if style == "repeats" else func()
    print(json.dumps({"bench": args.what, "results": result}, default=float))
    return 0


def register(sub) -> None:
    b = sub.add_parser("bench", help="run a benchmark (table + JSON line, same-run baseline and ratio)")
    whats = {k: v for k, v in BENCHES.items() if _available(v[0])}
    b.add_argument("what", choices=sorted(whats), help="; ".join(f"{k}: {v[1]}" for k, v in sorted(whats.items())))
    b.add_argument("--repeats", type=int, default=None,
                   help="repetitions; medians are reported (default: the bench's own; 5 interleaved for "
                        "transport, record and control, 3 for the others)")
    b.add_argument("--sizes", nargs="*", default=None, help="transport: payload sizes to run (1KB 300KB 1.2MB 3.7MB)")
    b.set_defaults(func=cmd_bench)
