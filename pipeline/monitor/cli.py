"""``laundry monitor`` (attach Rerun to a running graph) and ``laundry view FILE.mcap`` (a recording in Rerun)."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

MODE_HELP = ("spawn | connect URL | serve [PORT] | save PATH (default: spawn where a display exists, "
             "else save beside the input)")


def _mode(values, fallback: tuple[str, str | None]) -> tuple[str, str | None]:
    if not values:
        return fallback
    from .sinks import MODES

    mode, arg = values[0], (values[1] if len(values) > 1 else None)
    if mode not in MODES + ("off",):
        raise SystemExit(f"--rerun {mode!r}: mode must be one of {', '.join(MODES)}")
    if len(values) > 2:
        raise SystemExit(f"--rerun takes a mode and at most one argument, got {' '.join(values)}")
    return mode, arg


def cmd_monitor(args) -> int:
    from . import blueprint as bp
    from .launch import default_mode, monitor_argv
    from .datapath import MonitorParams
    from .monitor import main as monitor_main

    stages, params, namespace = [], MonitorParams(), args.namespace
    if args.connect:
        endpoint = args.connect
        run_dir = Path(".")
    else:
        run_dir = Path(args.run) if args.run else Path("runs") / "latest"
        try:
            info = json.loads((run_dir / "bus.json").read_text())
        except (OSError, ValueError):
            print(f"laundry monitor: no running graph found ({run_dir / 'bus.json'} is missing); "
                  "pass --run DIR or --connect ENDPOINT", file=sys.stderr)
            return 2
        endpoint = info["endpoint"]
        namespace = namespace or info.get("namespace")
        source = info.get("source")
        if source and Path(source).exists():
            try:
                from ..graph import load

                g = load(source)
                stages = bp.stages_of_graph(g)
                params = MonitorParams.from_mapping(g.rerun)
            except Exception as exc:
                print(f"laundry monitor: graph {source} does not load here ({exc}); no stage layout",
                      file=sys.stderr)
    namespace = namespace or "laundry"
    mode, arg = _mode(args.rerun, default_mode(run_dir))
    if mode == "off":
        return 0
    stages_file = Path(tempfile.mkdtemp(prefix="laundry-monitor-")) / "stages.json"
    stages_file.write_text(json.dumps([s.to_json() for s in stages]))
    argv = monitor_argv(namespace, mode, arg, stages_file, params, connect=endpoint)[3:]
    if args.duration:
        argv += ["--duration", str(args.duration)]
    return monitor_main(argv)


def cmd_view(args) -> int:
    from .launch import default_mode
    from .mapping import MapperParams
    from .view import view

    src = Path(args.file)
    if not src.exists():
        print(f"laundry view: {src}: no such file", file=sys.stderr)
        return 2
    if args.save:
        mode, arg = "save", args.save
    else:
        mode, arg = _mode(args.rerun, default_mode(record_path=src))
    params = MapperParams(depth_key_words=tuple(args.depth_key_words)) if args.depth_key_words else None
    robot = None
    if args.robot:
        from .robot import PinocchioLinks

        robot = PinocchioLinks.load(args.robot)
    res = view(src, mode, arg, params=params, namespace=args.namespace, robot=robot)
    if res.truncated:
        print(f"laundry view: {src} ends in a torn record ({res.truncated}); converted up to there")
    print(f"laundry view: {src}: {res.messages} messages, {res.logged} logged in {res.seconds:.2f} s "
          f"(namespace {res.namespace!r}, {len(res.stages)} stages: {', '.join(s.node for s in res.stages)})")
    for k, n in sorted(res.unsupported.items()):
        print(f"  not mapped: {k} x{n}")
    if res.decode_errors:
        print(f"  {res.decode_errors} messages did not decode")
    if mode == "save":
        print(f"  wrote {arg}")
    return 0


def register(sub) -> None:
    m = sub.add_parser("monitor", help="attach a Rerun view to a running graph (from another terminal)")
    m.add_argument("--run", default=None, help="run directory (default: runs/latest; reads bus.json)")
    m.add_argument("--connect", default=None, metavar="ENDPOINT", help="Zenoh endpoint of the graph's hub")
    m.add_argument("--namespace", default=None, help="key namespace (default: from bus.json, else laundry)")
    m.add_argument("--rerun", nargs="+", default=None, metavar="MODE", help=MODE_HELP)
    m.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    m.set_defaults(func=cmd_monitor)

    v = sub.add_parser("view", help="open an MCAP recording in Rerun (converted through the monitor's mapping)")
    v.add_argument("file", help="recording (.mcap)")
    v.add_argument("--save", default=None, metavar="OUT.rrd", help="write an .rrd instead of opening a viewer")
    v.add_argument("--rerun", nargs="+", default=None, metavar="MODE", help=MODE_HELP)
    v.add_argument("--namespace", default=None, help="key namespace (default: from the recording)")
    v.add_argument("--depth-key-words", nargs="*", default=None, metavar="WORD",
                   help="a float image whose key's last part contains WORD is a depth (default: depth)")
    v.add_argument("--robot", default=None, metavar="URDF", help="draw the robot from joint states (path or panda)")
    v.set_defaults(func=cmd_view)
