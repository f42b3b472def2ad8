"""The ``laundry`` command line (also ``python -m pipeline``)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

DEFAULT_GRAPH = "pipeline.yaml"


def find_graph(path: str | Path) -> Path:
    """``path``; for a relative path the working directory has no such file of (the default name, or one
    of the project's graphs such as ``graphs/washer.yaml``), the project's own file of that path (beside
    the ``pipeline`` package), so a verb run from another directory finds it."""
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        project = Path(__file__).resolve().parent.parent / p
        if project.is_file():
            return project
    return p


def load_graph_or_exit(path: str, overrides=None):
    from .graph import GraphError, load

    try:
        return load(path, overrides)
    except GraphError as exc:
        for p in exc.problems:
            print(f"error: {p}", file=sys.stderr)
        n = len(exc.problems)
        print(f"{path}: {n} problem{'s' if n != 1 else ''}", file=sys.stderr)
        raise SystemExit(2)


# --- verbs -------------------------------------------------------------------------------------


def cmd_validate(args) -> int:
    g = load_graph_or_exit(args.graph)
    edges = sum(len(rn.inputs) for rn in g.resolved.values())
    print(f"{args.graph}: ok ({len(g.nodes)} nodes, {edges} edges, namespace {g.namespace!r})")
    return 0


def cmd_graph(args) -> int:
    from .graph_view import mermaid, text

    g = load_graph_or_exit(args.graph)
    print(mermaid(g) if args.format == "mermaid" else text(g))
    return 0


def run_extras(g, args, run_dir: Path) -> list:
    """The recorder and monitor processes a run asks for (``--record``, ``record:``, ``--rerun``)."""
    extras = []
    record = getattr(args, "record", None)
    if record is not None or g.record is not None:
        from .recording.launch import recorder_extra

        extras.append(recorder_extra(g, Path(record) if record else None, run_dir))
    mode = getattr(args, "rerun", None)
    if mode is None:           # the default: spawn a viewer where a display exists, else save an .rrd
        from .monitor.launch import default_mode

        mode = [m for m in default_mode(run_dir, Path(record) if record else None) if m is not None]
    if mode and mode[0] != "off":
        from .monitor.launch import monitor_extra

        x = monitor_extra(g, mode[0], mode[1] if len(mode) > 1 else None, run_dir)
        if x is not None:
            extras.append(x)
    return extras


def cmd_run(args) -> int:
    from .launcher import Launcher, utc_stamp

    g = load_graph_or_exit(args.graph, args.set)
    run_dir = Path(args.run_dir) if args.run_dir else Path("runs") / f"{g.name}-{utc_stamp()}"
    if args.host is not None and args.host not in g.hosts:
        print(f"error: --host {args.host!r}: {args.graph} names hosts {', '.join(g.hosts) or '(none)'}",
              file=sys.stderr)
        return 2
    launcher = Launcher(g, run_dir=run_dir, hub_port=args.port, extras=run_extras(g, args, run_dir), host=args.host)
    return launcher.run(duration_s=args.duration)


def cmd_demo(args) -> int:
    """The default graph on the simulated world, recorded (and saved for Rerun where the monitor
    exists), then a short account of what happened and where everything went."""
    from .launcher import Launcher, utc_stamp

    g = load_graph_or_exit(args.graph)
    stamp = utc_stamp()
    run_dir = Path("runs") / f"{g.name}-{stamp}"
    rec_path = Path("recordings") / f"{g.name}-{stamp}.mcap"
    rrd_path = run_dir / f"{g.name}.rrd"
    ns = argparse.Namespace(record=str(rec_path), rerun=["save", str(rrd_path)])
    try:
        extras = run_extras(g, ns, run_dir)
    except ModuleNotFoundError:          # the Rerun monitor has not landed: record only
        ns.rerun = None
        rrd_path = None
        extras = run_extras(g, ns, run_dir)
    launcher = Launcher(g, run_dir=run_dir, extras=extras)
    print(f"laundry demo: {args.graph} ({len(g.nodes)} nodes: {', '.join(n.id for n in g.nodes)}) for "
          f"{args.duration:.0f} s; the simulated scene settles first (15-30 s). Ctrl-C stops it.", flush=True)
    code = launcher.run(duration_s=args.duration)
    print(f"\nlaundry demo finished (exit status {code}). Outputs:")
    print(f"  recording (MCAP)  {rec_path}    inspect: laundry info {rec_path}")
    if rrd_path is not None:
        print(f"  Rerun recording   {rrd_path}    view: rerun {rrd_path}")
    print(f"  run directory     {run_dir}    per-node logs in {run_dir / 'logs'}")
    print(f"  replay it         laundry replay {rec_path} --graph {args.graph} --rate 0 --compare"
          "   (every frame reaches perception, which compares equal; the robot loop runs on timers: shown, not counted)")
    return code


def cmd_certs(args) -> int:
    from .security import make_certs

    g = load_graph_or_exit(args.graph)
    if not g.hosts:
        print(f"error: {args.graph} has no 'hosts' section: certificates are for links between hosts", file=sys.stderr)
        return 2
    for path in make_certs(g, Path(args.out)):
        print(path)
    return 0


def cmd_chaos(args) -> int:
    from .chaos import format_report, run_chaos, to_json

    load_graph_or_exit(args.graph)
    report = run_chaos(args.graph, args.duration, seed=args.seed, mean_interval_s=args.every,
                       cut_s=args.cut, run_dir=Path(args.run_dir) if args.run_dir else None)
    print(format_report(report))
    print(to_json(report))
    return 0 if report.ok else 1


def cmd_ps(args) -> int:
    from .ps import ps

    return ps(args.run, args.connect, args.wait)


# --- parser ------------------------------------------------------------------------------------


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="laundry", description="Robotic laundry perception and manipulation "
                                "pipeline: run, record, replay and inspect operator graphs over Zenoh.")
    sub = p.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True

    v = sub.add_parser("validate", help="check a graph file and report every problem with its line")
    v.add_argument("graph", nargs="?", default=DEFAULT_GRAPH, help="graph YAML (default: pipeline.yaml)")
    v.set_defaults(func=cmd_validate)

    gr = sub.add_parser("graph", help="print a graph's nodes and edges (text or Mermaid)")
    gr.add_argument("graph", nargs="?", default=DEFAULT_GRAPH, help="graph YAML (default: pipeline.yaml)")
    gr.add_argument("--format", choices=["text", "mermaid"], default="text")
    gr.set_defaults(func=cmd_graph)

    r = sub.add_parser("run", help="launch and supervise every node of a graph")
    r.add_argument("graph", nargs="?", default=DEFAULT_GRAPH, help="graph YAML (default: pipeline.yaml)")
    r.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    r.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override a node parameter (VALUE is YAML); repeatable")
    r.add_argument("--run-dir", default=None, help="where logs and bus.json go (default runs/<graph>-<UTC time>)")
    r.add_argument("--port", type=int, default=None, help="loopback port of the graph's Zenoh hub (default: free)")
    r.add_argument("--host", default=None, metavar="NAME",
                   help="start only the nodes placed on this host of the graph's 'hosts' (default: every node here)")
    r.add_argument("--record", nargs="?", const="", default=None, metavar="PATH",
                   help="record every stream to MCAP (default path recordings/<graph>-<UTC time>.mcap)")
    r.add_argument("--rerun", nargs="+", default=None, metavar="MODE",
                   help="live view in Rerun: spawn | connect URL | serve | save PATH | off "
                        "(default: spawn where a display exists, else save beside the recording)")
    r.set_defaults(func=cmd_run)

    d = sub.add_parser("demo", help="run the default graph on its built-in simulated world for a bounded time "
                       "and say where the outputs went (what `make demo` does)")
    d.add_argument("graph", nargs="?", default=DEFAULT_GRAPH, help="graph YAML (default: pipeline.yaml)")
    d.add_argument("--duration", type=float, default=60.0, metavar="S", help="seconds to run (default 60)")
    d.set_defaults(func=cmd_demo)

    c = sub.add_parser("certs", help="make a CA and one TLS certificate per host of a graph (openssl)")
    c.add_argument("graph", help="graph YAML with a 'hosts' section")
    c.add_argument("-o", "--out", required=True, help="directory for ca.pem and <host>.pem/.key")
    c.set_defaults(func=cmd_certs)

    ch = sub.add_parser("chaos", help="kill nodes and cut them off the bus at random under load, then audit "
                        "published against recorded messages")
    ch.add_argument("graph", nargs="?", default=DEFAULT_GRAPH, help="graph YAML (default: pipeline.yaml)")
    ch.add_argument("--duration", type=float, default=60.0, metavar="S", help="seconds of chaos (default 60)")
    ch.add_argument("--seed", type=int, default=0, help="seed of the fault schedule (default 0)")
    ch.add_argument("--every", type=float, default=4.0, metavar="S", help="mean seconds between faults (default 4)")
    ch.add_argument("--cut", type=float, default=12.0, metavar="S",
                    help="seconds a node stays cut off (default 12, beyond Zenoh's 10 s lease)")
    ch.add_argument("--run-dir", default=None, help="run directory (default runs/<graph>-chaos-<UTC time>)")
    ch.set_defaults(func=cmd_chaos)

    ps = sub.add_parser("ps", help="list the live nodes of a running graph with per-key rates, latency, drops")
    ps.add_argument("--run", default=None, help="run directory (default: runs/latest)")
    ps.add_argument("--connect", default=None, metavar="ENDPOINT", help="Zenoh endpoint of the graph's hub")
    ps.add_argument("--wait", type=float, default=2.0, metavar="S", help="seconds to collect health (default 2)")
    ps.set_defaults(func=cmd_ps)

    _register_verbs(sub, argv)
    return p


def _register_verbs(sub, argv: list[str] | None) -> None:
    """Add the verbs the installed packages register (entry points ``laundry.verbs``, see
    ``pipeline.plugins``): only the one being run, so that no other application is imported; every one
    when the verb is help, unknown or missing (so that the help and the error list them all)."""
    from .plugins import VERBS, registered

    eps = registered(VERBS)
    words = sys.argv[1:] if argv is None else argv
    verb = next((w for w in words if not w.startswith("-")), None)
    chosen = [eps[verb]] if verb in eps else ([] if verb in sub.choices else list(eps.values()))
    if not eps and verb not in sub.choices:
        print("laundry: no package registers verbs here (entry points laundry.verbs): is the project "
              "installed? pip install -e .", file=sys.stderr)
    done = set()
    for ep in chosen:
        if ep.value in done:                 # one register() may add several verbs
            continue
        done.add(ep.value)
        ep.load()(sub)


def main(argv: list[str] | None = None) -> int:
    args = build_parser(argv).parse_args(argv)
    return args.func(args) or 0


if __name__ == "__main__":
    sys.exit(main())
