"""The monitor process: subscribes to every key of a graph and logs it to Rerun, never slowing the graph.

    python -m pipeline.monitor.monitor --connect tcp/127.0.0.1:PORT --namespace laundry --mode save --arg out.rrd

(started by ``laundry run --rerun MODE`` and ``laundry monitor``; ``LAUNDRY_HUB`` and
``LAUNDRY_NAMESPACE`` from the environment stand in for ``--connect`` / ``--namespace``).

The process wires three parts: ``datapath.Monitor`` (Zenoh -> keep-latest slots -> one logging
thread -> ``Mapper``), ``sinks.open_sink`` (where the recording goes: ``--mode`` spawn, connect,
serve or save) and ``governor`` (the per-key rate and the threads' priorities give way to a busy
machine).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import rerun as rr

from .. import bus
from . import blueprint as bp
from .datapath import Monitor, MonitorParams, format_report
from .governor import normal_priority, thread_ids, yield_cpu
from .sinks import MODES, open_sink


def load_robot(spec: str):
    if not spec:
        return None
    from .robot import PinocchioLinks

    return PinocchioLinks.load(spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.monitor.monitor", description=__doc__.split("\n")[0])
    ap.add_argument("--connect", default=os.environ.get("LAUNDRY_HUB"), help="Zenoh endpoint of the graph's hub")
    ap.add_argument("--namespace", default=os.environ.get("LAUNDRY_NAMESPACE", "laundry"))
    ap.add_argument("--mode", choices=MODES, default="save")
    ap.add_argument("--arg", default=None, help="URL (connect), port (serve) or PATH (save)")
    ap.add_argument("--stages", default=None, help="JSON file with the graph's stages (for the blueprint)")
    ap.add_argument("--params", default=None, help="JSON object of MonitorParams")
    ap.add_argument("--ready-file", default=None, help="created once subscribed")
    ap.add_argument("--report", default=None, help="write the final report as JSON here")
    ap.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    args = ap.parse_args(argv)
    if not args.connect:
        print("monitor: no hub endpoint (--connect or LAUNDRY_HUB)", file=sys.stderr)
        return 2

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    params = MonitorParams.from_mapping(json.loads(args.params) if args.params else None)
    stages = [bp.Stage.from_json(s) for s in json.loads(Path(args.stages).read_text())] if args.stages else []
    key_types = {k: t for s in stages for k, t in s.outputs.items()}
    blueprint = bp.build(stages, args.namespace, robot=bool(params.robot_urdf))

    rec = rr.RecordingStream("laundry", recording_id=f"laundry-{int(time.time())}")
    child = open_sink(rec, args.mode, args.arg, blueprint)
    # Best effort by design: on a machine the graph keeps busy, the monitor's work yields the CPU to
    # it (its keep-latest slots then skip more) rather than taking cores from the operators. Every
    # thread so far but this one is the Rerun SDK's; the logging thread lowers itself.
    main_tid = threading.get_native_id()
    priority = yield_cpu([t for t in thread_ids() if t != main_tid])
    mon = Monitor(rec, args.namespace, params, key_types, robot=load_robot(params.robot_urdf))
    mon.connect(args.connect)
    mon.start()
    if args.ready_file:
        Path(args.ready_file).write_text(json.dumps({"pid": os.getpid()}))
    print(f"monitor: {args.mode}{' ' + args.arg if args.arg else ''}; watching {bus.tap_key(args.namespace + '/**')} (taps, "
          f"<= {mon.params.max_rate_hz:g} Hz per key) and health/logs at {args.connect}; {len(stages)} stages in the blueprint; "
          f"scheduling: {priority}", flush=True)
    stop.wait(args.duration)
    normal_priority(all_threads=True)   # the graph may still be busy: finish promptly
    report = mon.stop()
    print(format_report(report), flush=True)
    print("MONITOR_REPORT " + json.dumps({k: report[k] for k in ("received", "logged", "skipped")}), flush=True)
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=2))
    try:
        rec.flush()
        rec.disconnect()
    except Exception as exc:
        print(f"monitor: flushing the recording failed: {exc}", flush=True)
    if child is not None:
        child.terminate()
        try:
            child.wait(timeout=5)
        except subprocess.TimeoutExpired:
            child.kill()
    sys.stdout.flush()
    os._exit(0)   # Zenoh's threads can delay interpreter exit; everything is flushed


if __name__ == "__main__":
    sys.exit(main())
