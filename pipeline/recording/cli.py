"""Verbs ``record``, ``info``, ``replay``, ``recover`` of the ``laundry`` command."""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass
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


@dataclass
class ReplayPlan:
    """What ``laundry replay --graph`` does with a recording (``plan_replay``)."""

    skip: set[str]                  # nodes the recording stands in for
    replayed: list[str]             # recorded keys to publish
    regenerated: list[str]          # keys live nodes produce that the recording holds (compared)
    lacking: dict[str, list[str]]   # source nodes the recording cannot stand in for -> the keys it lacks
    silent: dict[str, list[str]]    # stood-in nodes -> outputs the recording lacks (they stay silent)


def is_source(rn) -> bool:
    """A node that does its work without any input (none, or only ``Input(optional=True)`` ones)."""
    return all(i.optional for _, i in rn.inputs.values())


def plan_replay(g, recorded: set[str], p, replace: set[str] = frozenset(),
                published: dict[str, int] | None = None) -> ReplayPlan:
    """Which nodes a recording stands in for, and what is replayed.

    The recording *holds* a node when it holds at least one of its outputs (after remapping) and
    lacks none that the recorded run published: ``published`` (key -> messages out, from each
    node's last recorded health, ``published_counts``) tells an output that was never published
    (no grasp made yet: no ``grasp_outcome``), which is not missing, from one left out of the
    recording or the selection (``--topics`` / ``--exclude``), which is. A recording without the
    node's health (``laundry sim record``, a sensor, another tool) holds what its publisher sent.
    The recording stands in for the nodes it holds that are sources (``is_source``: cameras, the
    simulated world that follows the arm) or have an input nothing would feed (neither recorded
    nor produced by the graph), and for the nodes named in ``replace`` (held or not: what it lacks
    of them stays silent). Every other node runs live, fed by the replayed keys and the live
    nodes, so that its outputs can be compared with the recorded ones. (Replacing every node whose
    outputs are held would leave nothing to run when a whole run was recorded, e.g.
    ``laundry demo``.) A node it would stand in for but lacks outputs of is in ``lacking``. The
    replayed keys are the recorded ones no live node produces, minus the framework's own
    (``<ns>/_health/...``, ...).
    """
    from .replay import remap_key

    published = published or {}
    held = {remap_key(k, p.remap) for k in recorded}
    produced = {port.key for rn in g.resolved.values() for port, _ in rn.outputs.values()}
    skip, lacking, silent = set(), {}, {}
    for rn in g.resolved.values():
        outs = [port.key for port, _ in rn.outputs.values()]
        missing = [k for k in outs if k not in held and published.get(k, 0) > 0]
        if rn.id in replace:
            skip.add(rn.id)
            if [k for k in outs if k not in held]:
                silent[rn.id] = [k for k in outs if k not in held]
            continue
        if not any(k in held for k in outs):
            continue
        ins = [port.key for port, _ in rn.inputs.values()]
        unfed = any(k not in held and k not in produced for k in ins)
        if is_source(rn) or unfed:
            if missing:
                lacking[rn.id] = missing
            else:
                skip.add(rn.id)
    live_out = {port.key for rn in g.resolved.values() if rn.id not in skip for port, _ in rn.outputs.values()}
    own = tuple(f"{g.namespace}/{c}/" for c in bus.FRAMEWORK_CHUNKS)
    replayed = sorted(k for k in recorded if remap_key(k, p.remap) not in live_out and not k.startswith(own))
    regenerated = sorted(k for k in live_out if k in held)
    return ReplayPlan(skip, replayed, regenerated, lacking, silent)


def plan_graph_replay(g, recorded: set[str], p, replace: set[str] = frozenset()
                      ) -> tuple[set[str], list[str], list[str]]:
    """(nodes the recording stands in for, keys to replay, keys the live nodes produce again):
    ``plan_replay`` without health evidence."""
    plan = plan_replay(g, recorded, p, replace)
    return plan.skip, plan.replayed, plan.regenerated


def published_counts(path, namespace: str) -> dict[str, int]:
    """Messages each output key was published, as the recorded run's nodes last reported in their
    health (``<ns>/_health/<node>``); empty for a recording without health."""
    from mcap.reader import SeekingReader

    from .. import msgs
    from .fileinfo import read_info

    topics = [t for t in read_info(path).channels if t.startswith(f"{namespace}/_health/")]
    if not topics:
        return {}
    last: dict[str, bytes] = {}
    with open(path, "rb") as f:
        for _sch, ch, m in SeekingReader(f).iter_messages(topics=topics, log_time_order=True):
            last[ch.topic] = m.data
    out: dict[str, int] = {}
    for data in last.values():
        try:
            h = msgs.decode(data, "laundry_msgs/msg/Health")
        except msgs.DecodeError:
            continue
        out.update({k.key: int(k.count) for k in h.keys if k.direction == "out"})
    return out


def _cannot_stand_in(args, g, plan: ReplayPlan) -> str:
    """The error for source nodes the recording holds in part: node, lacking keys, what to pass."""
    lines = []
    for node, keys in sorted(plan.lacking.items()):
        lines.append(f"error: the recording cannot stand in for node {node!r} of {args.graph}: it lacks "
                     f"{', '.join(keys)} (published in the recorded run, but not in the recording or the selection)")
    nodes = sorted(plan.lacking)
    lines.append("  pass " + " ".join(f"--replace {n}" for n in nodes) + " to let it stand in anyway (those keys "
                 "then stay silent), or a graph whose " + ("nodes publish" if len(nodes) > 1 else "node publishes")
                 + " only what the recording holds")
    return "\n".join(lines)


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
    plan = plan_replay(g, set(recorded), p, replace, published_counts(args.file, g.namespace))
    skip, replayed = plan.skip, plan.replayed
    if plan.lacking:
        print(_cannot_stand_in(args, g, plan), file=sys.stderr)
        return EXIT_BAD_FILE
    for node, keys in sorted(plan.silent.items()):
        print(f"replay: node {node!r} is stood in for, but the recording lacks {', '.join(keys)}: "
              "they stay silent", flush=True)
    everything = {t for t, c in info.channels.items() if c.count}
    live_out = {port.key for rn in g.resolved.values() if rn.id not in skip for port, _ in rn.outputs.values()}
    regenerated = sorted(live_out & everything)    # compared with --compare
    if not replayed:
        from .replay import remap_key

        held = {remap_key(k, p.remap) for k in recorded}
        could = sorted(rn.id for rn in g.resolved.values() if rn.outputs and rn.id not in skip
                       and any(port.key in held for port, _ in rn.outputs.values()))
        print(f"error: the recording holds no key the graph could be driven by: every key it holds is produced by "
              f"a node of {args.graph} that runs live (it stands in for source nodes, whose inputs are all optional, "
              f"and for nodes with an input nothing feeds); pass --replace NODE for the node it should stand in for"
              + (f" (it holds outputs of {', '.join(could)})" if could else ""), file=sys.stderr)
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
    barrier = args.rate == 0
    if barrier:   # each message waits until the live nodes have handled it (replay.Barrier)
        consumers: dict[str, list[str]] = {}
        for rn in g.resolved.values():
            if rn.id not in skip:
                for port, _ in rn.inputs.values():
                    consumers.setdefault(port.key, []).append(rn.id)
        (run_dir / "consumers.json").write_text(json.dumps(consumers, indent=1))
        rargv += ["--consumers", str(run_dir / "consumers.json")]
    replayer = ExtraProc("replayer", rargv, ready_file=run_dir / "replayer.ready", ready_timeout_s=30.0)
    rec_opts = record_options(g)
    rec_opts.pop("split_size_mb", None)
    rec_opts.pop("split_duration_s", None)
    recorder = ExtraProc("recorder", recorder_argv(g, new_rec, run_dir, run_dir / "recorder.ready", rec_opts),
                         ready_file=run_dir / "recorder.ready", ready_timeout_s=30.0, stop_timeout_s=60.0)
    launcher = Launcher(g, run_dir=run_dir, skip_nodes=skip, extras=[replayer, recorder])
    if barrier:
        for np_ in launcher.procs.values():
            np_.spec["ack"] = True     # the runtime publishes laundry_msgs/Handled on <ns>/_ack/<node>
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
    timed = timed_keys(g, skip, run_dir / "logs")
    for r in rows:
        r.timed = r.key in timed
    print(format_comparison(rows, tol))
    return code or (1 if any(r.status == "differs" and r.counts for r in rows) else 0)


def timed_keys(g, skip: set[str], logs: Path) -> set[str]:
    """Output keys of the live nodes that run timers (their ``running (...)`` line in the run's logs
    names them) and of every live node they feed, directly or not: these follow wall-clock time."""
    live = {rn.id: rn for rn in g.resolved.values() if rn.id not in skip}
    timed = set()
    for n in live:
        f = logs / f"{n}.log"
        if f.exists() and any("running (pid" in line and ", timers: " in line for line in f.read_text().splitlines()):
            timed.add(n)
    by_key = {port.key: n for n, rn in live.items() for port, _ in rn.outputs.values()}
    grew = True
    while grew:
        grew = False
        for n, rn in live.items():
            if n not in timed and any(by_key.get(port.key) in timed for port, _ in rn.inputs.values()):
                timed.add(n)
                grew = True
    return {port.key for n in timed for port, _ in live[n].outputs.values()}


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
                       "--graph: launch the graph, let the recording stand in for its source nodes whose outputs it "
                       "holds (and --replace ones), run every other node live on the recorded data, record the "
                       "new run, and with --compare check the new outputs against the recording.")
    p.add_argument("file", help="MCAP recording (indexed; see `laundry recover`)")
    p.add_argument("--rate", type=float, default=1.0, metavar="R",
                   help="speed factor (default 1; 0 = as fast as the consumers take them: with --graph each "
                        "message is handled by every live node before the next, nothing dropped)")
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
                   help="with --graph: let the recording stand in for NODE too, even for outputs it lacks (they "
                        "stay silent); by default it stands in for the source nodes whose outputs it holds and every "
                        "other node runs live; repeatable")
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
