"""Verbs ``record``, ``info``, ``replay``, ``recover`` of the ``laundry`` command."""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

from .. import bus
from .defaults import COMPRESSION_NAMES as COMPRESSIONS, DEFAULT_COMPRESSION

EXIT_BAD_FILE = 2
SETTLE_MAX_S = 10.0


def _bus(run: str | None, connect: str | None) -> tuple[str, dict]:
    """(endpoint, bus.json contents) of a running graph from --connect or --run (default runs/latest)."""
    if connect:
        return connect, {}
    run_dir = Path(run) if run else Path("runs") / "latest"
    bus_file = run_dir / "bus.json"
    if not bus_file.exists():
        raise SystemExit(f"error: no running graph found ({bus_file} does not exist); "
                         "give --run DIR or --connect ENDPOINT")
    info = json.loads(bus_file.read_text())
    return info["endpoint"], info


# --- record ------------------------------------------------------------------------------------


def cmd_record(args) -> int:
    from .recorder import RecorderConfig, recording_metadata, run
    from .writer import WriterParams

    endpoint, info = _bus(args.run, args.connect)
    ns = args.namespace or info.get("namespace", "laundry")
    text = ""
    src = info.get("source", "")
    if src and Path(src).is_file():
        text = Path(src).read_text()
    out = Path(args.output) if args.output else Path("recordings") / (
        f"{info.get('graph', 'graph')}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}.mcap")
    cfg = RecorderConfig(out, endpoint, ns, args.include, args.exclude,
                         WriterParams(compression=args.compression, split_size_mb=args.split_size_mb,
                                      split_duration_s=args.split_duration_s),
                         metadata=recording_metadata(ns, text, info.get("graph", ""), src))
    return run(cfg)


# --- info / recover ----------------------------------------------------------------------------


def cmd_info(args) -> int:
    from .fileinfo import BadRecording, format_info, read_info

    try:
        text = format_info(read_info(args.file))
    except BadRecording as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_FILE
    try:
        print(text, flush=True)
    except BrokenPipeError:           # `laundry info FILE | head`
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def cmd_recover(args) -> int:
    from .fileinfo import BadRecording, recover

    if args.in_place:
        from .fileinfo import _check_magic, index_in_place

        try:
            _check_magic(Path(args.file))
            n = index_in_place(args.file)
        except (BadRecording, OSError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_FILE
        print(f"indexed {args.file} in place: {n} messages kept")
        return 0
    try:
        r = recover(args.file, args.output, args.compression)
    except BadRecording as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_FILE
    import datetime as dt

    last = (dt.datetime.fromtimestamp(r.last_log_ns / 1e9, dt.timezone.utc).isoformat(timespec="milliseconds")
            if r.last_log_ns else "-")
    print(f"recovered {r.messages} messages on {r.channels} channels from {r.chunks} complete chunks of "
          f"{r.source} into {r.out} (last message at {last})"
          + (f"; reading stopped at a damaged or incomplete record ({r.stopped})" if r.stopped else ""))
    return 0


# --- replay ------------------------------------------------------------------------------------


def _replay_params(args):
    from .replay import ReplayParams, parse_remap

    try:
        remaps = [parse_remap(r) for r in args.remap]
    except ValueError as exc:
        raise SystemExit(f"error: {exc}")
    return ReplayParams(args.rate, args.loop, args.start, args.end, args.topics, args.exclude, remaps)


def cmd_replay(args) -> int:
    from .fileinfo import BadRecording

    if args.rate < 0:
        print("error: --rate must be >= 0", file=sys.stderr)
        return EXIT_BAD_FILE
    try:
        if args.graph:
            return _replay_graph(args)
        return _replay_bus(args)
    except BadRecording as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_FILE


def _replay_bus(args) -> int:
    import signal

    from .replay import replay

    endpoint, info = _bus(args.run, args.connect)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    replay(args.file, _replay_params(args), endpoint, args.namespace or info.get("namespace", "laundry"),
           wait_s=args.wait, stop=stop)
    return 0


def plan_graph_replay(g, recorded: set[str], p, replace: set[str] = frozenset()
                      ) -> tuple[set[str], list[str], list[str]]:
    """(nodes the recording stands in for, keys to replay, keys the live nodes produce again).

    The recording can stand in for a node when it holds every one of its outputs (after
    remapping). It does so for the sources among them (nodes without inputs: cameras, the
    simulated world), for nodes with an input that nothing would feed (neither recorded nor
    produced by the graph), and for the nodes named in ``replace``; every other node runs live, fed
    by the replayed keys and by the live nodes, so that its outputs can be compared with the
    recorded ones. (Replacing every node whose outputs are held would leave nothing to run when a
    whole run was recorded, e.g. `laundry demo`.) The replayed keys are the recorded ones that no
    live node produces, minus the framework's own keys (``<ns>/_health/...``, ``<ns>/_log/...``).
    """
    from .replay import remap_key

    held = {remap_key(k, p.remap) for k in recorded}
    produced = {port.key for rn in g.resolved.values() for port, _ in rn.outputs.values()}
    skip = set()
    for rn in g.resolved.values():
        outs = [port.key for port, _ in rn.outputs.values()]
        if not outs or not all(k in held for k in outs):
            continue
        ins = [port.key for port, _ in rn.inputs.values()]
        unfed = any(k not in held and k not in produced for k in ins)
        if rn.id in replace or not ins or unfed:
            skip.add(rn.id)
    live_out = {port.key for rn in g.resolved.values() if rn.id not in skip for port, _ in rn.outputs.values()}
    own = tuple(f"{g.namespace}/{c}/" for c in bus.FRAMEWORK_CHUNKS)
    replayed = sorted(k for k in recorded if remap_key(k, p.remap) not in live_out and not k.startswith(own))
    regenerated = sorted(k for k in live_out if k in held)
    return skip, replayed, regenerated


def _replay_graph(args) -> int:
    import sys as _sys

    from ..cli import load_graph_or_exit
    from ..launcher import ExtraProc, Launcher, utc_stamp
    from .compare import Tolerance, compare, format_comparison
    from .fileinfo import read_info
    from .launch import recorder_argv, record_options

    p = _replay_params(args)
    info = read_info(args.file)
    if not info.indexed:
        from .fileinfo import BadRecording

        raise BadRecording(f"{args.file}: has no index; run `laundry recover {args.file} -o OUT` first")
    g = load_graph_or_exit(args.graph)
    from .replay import selected_channels

    recorded, _ = selected_channels(args.file, p)    # --topics / --exclude say what the recording holds
    replace = set(args.replace)
    unknown = replace - set(g.resolved)
    if unknown:
        print(f"error: --replace names no node of {args.graph}: {', '.join(sorted(unknown))}", file=sys.stderr)
        return EXIT_BAD_FILE
    skip, replayed, _ = plan_graph_replay(g, set(recorded), p, replace)
    if replace - skip:
        print(f"error: the recording does not hold every output of {', '.join(sorted(replace - skip))}, "
              "so it cannot stand in for it", file=sys.stderr)
        return EXIT_BAD_FILE
    everything = {t for t, c in info.channels.items() if c.count}
    live_out = {port.key for rn in g.resolved.values() if rn.id not in skip for port, _ in rn.outputs.values()}
    regenerated = sorted(live_out & everything)    # compared with --compare
    if not replayed:
        print("error: the recording holds no key the graph could be driven by", file=sys.stderr)
        return EXIT_BAD_FILE
    live = [rn.id for rn in g.resolved.values() if rn.id not in skip]
    if not live:
        print(f"error: the recording holds the outputs of every node of {args.graph}, so no node would run; "
              "choose what it stands in for with --topics / --exclude", file=sys.stderr)
        return EXIT_BAD_FILE
    run_dir = Path(args.run_dir) if args.run_dir else Path("runs") / f"{g.name}-replay-{utc_stamp()}"
    run_dir.mkdir(parents=True, exist_ok=True)
    new_rec = Path(args.record) if args.record else run_dir / "replay.mcap"
    print(f"replay: the recording stands in for {', '.join(sorted(skip)) or 'no node'}; live nodes: "
          f"{', '.join(live) or 'none'}; replaying {len(replayed)} keys; recording the run to {new_rec}", flush=True)
    rargv = [_sys.executable, "-m", "pipeline.recording.replay", str(args.file), "--rate", str(args.rate),
             "--wait-nodes", ",".join(live), "--ready-file", str(run_dir / "replayer.ready")]
    for k in replayed:
        rargv += ["--only", k]
    for r in args.remap:
        rargv += ["--remap", r]
    if args.start is not None:
        rargv += ["--start", str(args.start)]
    if args.end is not None:
        rargv += ["--end", str(args.end)]
    if args.loop:
        rargv += ["--loop"]
    replayer = ExtraProc("replayer", rargv, ready_file=run_dir / "replayer.ready", ready_timeout_s=30.0)
    rec_opts = record_options(g)
    rec_opts.pop("split_size_mb", None)
    rec_opts.pop("split_duration_s", None)
    recorder = ExtraProc("recorder", recorder_argv(g, new_rec, run_dir, run_dir / "recorder.ready", rec_opts),
                         ready_file=run_dir / "recorder.ready", ready_timeout_s=30.0, stop_timeout_s=60.0)
    launcher = Launcher(g, run_dir=run_dir, skip_nodes=skip, extras=[replayer, recorder])
    threading.Thread(target=_stop_when_replayed, args=(launcher, replayer, regenerated, args.settle),
                     daemon=True).start()
    code = launcher.run(duration_s=args.duration)
    if not args.compare:
        return code
    keys = regenerated
    if not keys:
        print("compare: no live node produces a key the recording holds; nothing to compare")
        return code
    tol = Tolerance(args.atol, args.rtol)
    rows = compare(args.file, new_rec, keys, tol)
    print(format_comparison(rows, tol))
    return code or (1 if any(r.status == "differs" for r in rows) else 0)


def _stop_when_replayed(launcher, replayer, watch_keys: list[str], settle_s: float) -> None:
    """Stop the run once the replayer has finished and the live outputs have gone quiet."""
    import zenoh

    from .. import bus

    while replayer.proc is None and not launcher.stop_event.is_set():
        time.sleep(0.05)
    session = None
    last = [time.monotonic()]
    try:
        session = zenoh.open(bus.config(connect=[launcher.hub_endpoint], listen=["tcp/127.0.0.1:0"]))
        subs = [session.declare_subscriber(k, lambda s: last.__setitem__(0, time.monotonic())) for k in watch_keys]
        while not launcher.stop_event.is_set():
            proc = replayer.proc
            if proc is None or proc.poll() is not None:
                break
            time.sleep(0.05)
        t_cap = time.monotonic() + max(SETTLE_MAX_S, 3 * settle_s)   # timer-driven nodes never go quiet
        last[0] = max(last[0], time.monotonic())
        while time.monotonic() - last[0] < settle_s and time.monotonic() < t_cap:
            time.sleep(0.05)
        for s in subs:
            s.undeclare()
    finally:
        if session is not None:
            session.close()
        launcher.request_stop()


# --- parser ------------------------------------------------------------------------------------


def register(sub) -> None:
    r = sub.add_parser("record", help="record a running graph's keys to MCAP (Ctrl-C stops and closes the file)",
                       description="Attach to a running graph (its run directory, default runs/latest, or "
                       "its hub endpoint) and record every key of its namespace, or a regex selection.")
    r.add_argument("--run", default=None, metavar="DIR", help="run directory of the graph (default runs/latest)")
    r.add_argument("--connect", default=None, metavar="ENDPOINT", help="Zenoh endpoint of the graph's hub")
    r.add_argument("-o", "--output", default=None, metavar="PATH",
                   help="MCAP file (default recordings/<graph>-<UTC time>.mcap)")
    r.add_argument("--namespace", default=None, help="key namespace (default: the graph's)")
    r.add_argument("--include", action="append", default=[], metavar="REGEX",
                   help="record only keys matching (fully) one of these; repeatable")
    r.add_argument("--exclude", action="append", default=[], metavar="REGEX",
                   help="do not record keys matching (fully) one of these; repeatable")
    r.add_argument("--compression", choices=list(COMPRESSIONS), default=DEFAULT_COMPRESSION,
                   help=f"chunk compression (default {DEFAULT_COMPRESSION}, chosen by `laundry bench record`)")
    r.add_argument("--split-size-mb", type=float, default=0.0, metavar="MB", help="start a new file after MB")
    r.add_argument("--split-duration-s", type=float, default=0.0, metavar="S", help="start a new file after S")
    r.set_defaults(func=cmd_record)

    i = sub.add_parser("info", help="describe an MCAP recording: duration, channels, counts, rates, drops, graph")
    i.add_argument("file", help="MCAP file")
    i.set_defaults(func=cmd_info)

    rc = sub.add_parser("recover", help="rebuild an indexed MCAP file from a truncated one (killed recorder)",
                        description="Copy every message of every complete chunk of IN into a new, indexed OUT "
                        "and say how many were kept.")
    rc.add_argument("file", metavar="IN", help="truncated or unindexed MCAP file")
    out = rc.add_mutually_exclusive_group(required=True)
    out.add_argument("-o", "--output", metavar="OUT", help="new MCAP file")
    out.add_argument("--in-place", action="store_true",
                     help="instead: cut IN after its last complete chunk and append the index (no copy)")
    rc.add_argument("--compression", choices=list(COMPRESSIONS), default=None,
                    help="chunk compression of OUT (default: that of IN)")
    rc.set_defaults(func=cmd_recover)

    p = sub.add_parser("replay", help="publish a recording on its keys with its original timing, optionally "
                       "driving a graph and comparing its outputs",
                       description="Without --graph: publish on a running graph's bus (--run/--connect). With "
                       "--graph: launch the graph, let the recording stand in for its source nodes (and --replace "
                       "ones) whose outputs it holds, run every other node live on the recorded data, record the "
                       "new run, and with --compare check the new outputs against the recording.")
    p.add_argument("file", help="MCAP recording (indexed; see `laundry recover`)")
    p.add_argument("--rate", type=float, default=1.0, metavar="R",
                   help="speed factor (default 1; 0 = as fast as the consumers take them, nothing dropped)")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    p.add_argument("--start", type=float, default=None, metavar="S", help="skip the first S seconds")
    p.add_argument("--end", type=float, default=None, metavar="S", help="stop S seconds after the recording's start")
    p.add_argument("--topics", default=None, metavar="REGEX", help="replay only keys where REGEX is found")
    p.add_argument("--exclude", default=None, metavar="REGEX", help="do not replay keys where REGEX is found")
    p.add_argument("--remap", action="append", default=[], metavar="OLD:=NEW",
                   help="publish key OLD (or keys under OLD/) as NEW; repeatable")
    p.add_argument("--run", default=None, metavar="DIR", help="run directory of the target graph (default runs/latest)")
    p.add_argument("--connect", default=None, metavar="ENDPOINT", help="Zenoh endpoint of the target graph's hub")
    p.add_argument("--namespace", default=None, help="namespace (default: the graph's)")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help="seconds to wait for subscribers before starting (default: 2, or until all matched at rate 0)")
    p.add_argument("--graph", default=None, metavar="GRAPH", help="launch this graph, driven by the recording")
    p.add_argument("--replace", action="append", default=[], metavar="NODE",
                   help="with --graph: let the recording stand in for NODE too (by default it stands in for the "
                        "source nodes whose outputs it holds; every other node runs live); repeatable")
    p.add_argument("--compare", action="store_true", help="with --graph: compare new outputs with the recorded ones")
    p.add_argument("--atol", type=float, default=1e-6, help="absolute float tolerance of --compare (default 1e-6)")
    p.add_argument("--rtol", type=float, default=1e-6, help="relative float tolerance of --compare (default 1e-6)")
    p.add_argument("--record", default=None, metavar="PATH",
                   help="with --graph: where the new run is recorded (default <run dir>/replay.mcap)")
    p.add_argument("--run-dir", default=None, help="with --graph: run directory (default runs/<graph>-replay-<UTC>)")
    p.add_argument("--settle", type=float, default=1.0, metavar="S",
                   help="with --graph: stop once the live outputs were quiet for S after the replay (default 1; at most "
                        "10 s more: timer-driven nodes never go quiet)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="with --graph: stop after S seconds")
    p.set_defaults(func=cmd_replay)
