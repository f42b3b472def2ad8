"""The monitor process: subscribes to every key of a graph and logs it to Rerun, never slowing the graph.

    python -m pipeline.monitor.monitor --connect tcp/127.0.0.1:PORT --namespace laundry --mode save --arg out.rrd

(started by ``laundry run --rerun MODE`` and ``laundry monitor``; ``LAUNDRY_HUB`` and
``LAUNDRY_NAMESPACE`` from the environment stand in for ``--connect`` / ``--namespace``).

Data path: the Zenoh callback puts each sample (payload reference, encoding, receive time) into a
keep-latest slot for its key (``Slots``: no decoding, no copy, so Zenoh's receive thread is never
held up and the publishers' congestion control never sees the monitor as slow). One logging thread
takes the newest sample of each key round-robin, at most ``max_rate_hz`` per key (a viewer shows no
more; down to ``BUSY_MIN_RATE_HZ`` while the rest of the machine leaves little CPU free), decodes it and hands it to the ``Mapper``. What a newer sample replaced before it was logged
is counted as skipped per key; the counts are logged as ``Scalars`` under ``<ns>/_monitor/skipped``
each second and printed on stop. Log lines (``<ns>/_log/<node>``) get a 256-deep slot instead of 1 and no rate
limit, so a burst of log lines is not lost.

Modes (``--mode``): ``spawn`` (start a native viewer and stream to it), ``connect URL`` (stream to a
viewer or server at URL), ``serve`` (run ``rerun --serve-grpc --bind 127.0.0.1`` as a child on
``--arg`` port, default 9876, and stream to it; viewers attach with ``rerun --connect
rerun+http://127.0.0.1:PORT/proxy``), ``save PATH`` (write an .rrd).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, fields
from pathlib import Path

import rerun as rr
import zenoh

from .. import bus, msgs
from . import blueprint as bp
from .mapping import HEALTH, LOG, MONITOR_CHUNK, Mapper, MapperParams, entity
from .slots import Slots

MODES = ("spawn", "connect", "serve", "save")
LOG_SLOT_DEPTH = 256
DEFAULT_SERVE_PORT = 9876
MONITOR_NICE = 19        # the monitor's niceness: the lowest, the operators come first


@dataclass
class MonitorParams:
    """The monitor's own knobs (graph file: top-level ``rerun:`` mapping; CLI: ``--param K=V``)."""

    max_rate_hz: float = bus.TAP_RATE_HZ   # per key (the taps' rate too); newer samples replace older ones
    robot_urdf: str = ""          # URDF path (or example-robot-data name such as ``panda``) to draw links
    depth_key_words: tuple[str, ...] = ("depth",)
    world_frame: str = "world"
    exclude: tuple[str, ...] = ()  # regexes (re.search) of keys not to subscribe to: a heavy stream at a
    #                                saturated publisher costs it throughput per extra subscriber

    @classmethod
    def from_mapping(cls, d: dict | None) -> "MonitorParams":
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known - {"mode"}
        if unknown:
            raise ValueError(f"unknown rerun setting(s) {sorted(unknown)} (known: {sorted(known)})")
        for k in ("depth_key_words", "exclude"):
            if k in d:
                d[k] = tuple(d[k])
        d.pop("mode", None)
        return cls(**d)

    def mapper_params(self) -> MapperParams:
        return MapperParams(world_frame=self.world_frame, depth_key_words=tuple(self.depth_key_words))


def rerun_executable() -> str:
    """The ``rerun`` viewer binary itself (inside the ``rerun_cli`` package; the venv's ``bin/rerun``
    is a Python wrapper that runs it as a grandchild, which a terminate would not reach), else the
    ``rerun`` on PATH."""
    try:
        import rerun_cli

        real = Path(rerun_cli.__file__).parent / "rerun"
        if real.exists():
            return str(real)
    except ImportError:
        pass
    here = Path(sys.executable).parent / "rerun"
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun viewer binary was not found (pip install rerun-sdk)")
    return found


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _child_dies_with_us() -> None:
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG
    except OSError:
        pass


def _thread_ids() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


# --- giving way to a busy machine ---------------------------------------------------------------
# Niceness alone does not keep the monitor from costing a saturated graph throughput (measured: 0.67-0.88
# of it at 30 images/s logged, 0.2 cores, while a tap subscriber that drops everything costs nothing
# measurable): the graph's processes block on the transport often enough that a niced thread still
# runs, and its decoding and logging of MB images compete for memory bandwidth and caches. So the
# per-key rate also follows what the rest of the machine leaves free (/proc/stat minus the monitor's own
# CPU time): below ``BUSY_FREE_FRACTION`` free the rate halves every ``BUSY_PERIOD_S`` down to
# ``BUSY_MIN_RATE_HZ`` per key, above it it doubles back to ``max_rate_hz``.
BUSY_FREE_FRACTION = 0.15
BUSY_PERIOD_S = 0.5
BUSY_MIN_RATE_HZ = 1.0


def next_rate_scale(scale: float, free_fraction: float, min_scale: float) -> float:
    """Multiplicative decrease / increase of the rate scale (in [min_scale, 1]) from the fraction of
    the machine's CPU the other processes leave free."""
    if free_fraction < BUSY_FREE_FRACTION:
        return max(min_scale, scale / 2.0)
    return min(1.0, scale * 2.0)


class BusyGovernor:
    """The rate scale of the monitor (module comment above); 1 where /proc/stat is not readable."""

    def __init__(self, max_rate_hz: float):
        self.min_scale = min(1.0, BUSY_MIN_RATE_HZ / max_rate_hz) if max_rate_hz > 0 else 1.0
        self.scale = 1.0
        self.next_t = 0.0
        self.throttled_s = 0.0
        self.min_seen = 1.0
        self.tick_s = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01
        self.prev = self._read()

    def _read(self):
        try:
            with open("/proc/stat") as f:
                v = [int(x) for x in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        idle = v[3] + (v[4] if len(v) > 4 else 0)
        return sum(v[:8]), idle, time.process_time()

    def update(self, now: float) -> float:
        if now < self.next_t or self.prev is None:
            return self.scale
        self.next_t = now + BUSY_PERIOD_S
        cur = self._read()
        if cur is None:
            return self.scale
        d_total, d_idle, d_own = cur[0] - self.prev[0], cur[1] - self.prev[1], cur[2] - self.prev[2]
        self.prev = cur
        if d_total <= 0:
            return self.scale
        free = (d_idle + d_own / self.tick_s) / d_total     # the monitor's own use counts as free
        if self.scale < 1.0:
            self.throttled_s += BUSY_PERIOD_S
        self.scale = next_rate_scale(self.scale, min(1.0, free), self.min_scale)
        self.min_seen = min(self.min_seen, self.scale)
        return self.scale


def yield_cpu(tids: list[int] | None = None) -> str:
    """Give the monitor's working threads the lowest priority, niceness ``MONITOR_NICE`` (19):
    against a busy operator thread such a thread keeps ~1.5 % of a core (CFS weights 15 vs 1024), so
    on a machine the graph saturates the monitor's keep-latest slots skip more instead of the
    operators losing throughput, and it still makes progress. ``tids`` (default: the calling thread)
    are the Rerun SDK's threads (encoding, batching, the sink) and the logging thread (decoding,
    mapping). The main thread, which only waits for the stop signal, and Zenoh's receive threads,
    which only put samples into slots, keep normal priority: so a stop is handled at once and
    publishers never see a slow subscriber. (``SCHED_IDLE`` and niceness for every thread were
    tried: the stop then missed the launcher's 15 s deadline while other processes kept the
    machine busy.) Returns what was applied."""
    try:
        for tid in tids if tids is not None else [0]:
            os.setpriority(os.PRIO_PROCESS, tid, MONITOR_NICE)   # Linux: per thread
        return f"nice {MONITOR_NICE}"
    except OSError:
        return "normal priority"


def normal_priority(all_threads: bool = False) -> None:
    """Back to niceness 0: the calling thread, or every thread of the process (at stop, so the final
    flush and the .rrd's close do not wait behind a still busy machine). Needs root (or RLIMIT_NICE);
    else stays niced. Best effort."""
    for tid in _thread_ids() if all_threads else [0]:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, 0)
        except OSError:
            pass


def _viewer_priority() -> None:
    """In a viewer / server child: the viewer is the user's window, not a background task."""
    normal_priority()


def _serve_child_setup() -> None:
    _child_dies_with_us()
    _viewer_priority()


def _wait_port(port: int, timeout_s: float, proc: subprocess.Popen | None = None) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"rerun server exited with status {proc.returncode}")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"rerun server did not listen on 127.0.0.1:{port} in {timeout_s} s")


def open_sink(rec: rr.RecordingStream, mode: str, arg: str | None, blueprint) -> subprocess.Popen | None:
    """Connect ``rec`` to its sink; returns the child server process for ``serve``."""
    if mode == "save":
        if not arg:
            raise ValueError("--rerun save needs a PATH")
        Path(arg).parent.mkdir(parents=True, exist_ok=True)
        rec.save(arg, default_blueprint=blueprint)
        return None
    if mode == "connect":
        rec.connect_grpc(arg or f"rerun+http://127.0.0.1:{DEFAULT_SERVE_PORT}/proxy", default_blueprint=blueprint)
        return None
    if mode == "spawn":
        # rr.spawn() starts the viewer with its gRPC server on every interface (0.0.0.0, measured);
        # we start the same native viewer bound to loopback. A viewer already on the port is reused,
        # as rr.spawn does; the viewer is detached (own session) so it stays open after the run.
        port = int(arg) if arg else DEFAULT_SERVE_PORT
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        if _port_free(port):
            viewer = subprocess.Popen([rerun_executable(), "--bind", "127.0.0.1", "--port", str(port),
                                       "--expect-data-soon"],
                                      stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True, preexec_fn=_viewer_priority)
            _wait_port(port, 30.0, viewer)
            print(f"monitor: started a Rerun viewer (pid {viewer.pid}) on {url}", flush=True)
        rec.connect_grpc(url, default_blueprint=blueprint)
        return None
    if mode == "serve":
        port = int(arg) if arg else DEFAULT_SERVE_PORT
        if not _port_free(port):
            raise RuntimeError(f"port {port} on 127.0.0.1 is in use (another viewer or server?); "
                               "pass another: --rerun serve PORT")
        child = subprocess.Popen([rerun_executable(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                 preexec_fn=_serve_child_setup)
        _wait_port(port, 20.0, child)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        rec.connect_grpc(url, default_blueprint=blueprint)
        print(f"monitor: serving on {url} (view with: rerun --connect {url})", flush=True)
        return child
    raise ValueError(f"unknown rerun mode {mode!r} (modes: {', '.join(MODES)}, off)")


class Monitor:
    """Zenoh -> keep-latest slots -> one logging thread -> ``Mapper``."""

    def __init__(self, rec: rr.RecordingStream, namespace: str, params: MonitorParams | None = None,
                 key_types: dict[str, str] | None = None, robot=None):
        self.rec = rec
        self.ns = namespace
        self.params = params or MonitorParams()
        self.mapper = Mapper(rec, namespace, self.params.mapper_params(), robot=robot)
        self.key_types = dict(key_types or {})
        self.health_prefix = bus.health_key(namespace, "")
        self.log_prefix = bus.log_key(namespace, "")
        self.framework_prefixes = tuple(f"{namespace}/{c}/" for c in bus.FRAMEWORK_CHUNKS)
        self.slots = Slots(self._depth_for)
        self.logged: dict[str, int] = {}
        self.last_seq: dict[str, tuple[int, int]] = {}   # key -> (epoch, seq) of the last sample received
        self.decode_errors: dict[str, int] = {}
        self.last_logged: dict[str, tuple[float, float]] = {}   # key -> (tokens, time)
        self.governor = BusyGovernor(self.params.max_rate_hz)
        self.stopping = threading.Event()
        self.thread: threading.Thread | None = None
        self.session: zenoh.Session | None = None
        self.subs: list = []
        self.log_errors = 0
        self.cpu0, self.wall0 = time.process_time(), time.monotonic()

    def _depth_for(self, key: str) -> int:
        return LOG_SLOT_DEPTH if key.startswith(self.log_prefix) else 1

    def _rate_limited(self, key: str) -> bool:
        return not key.startswith(self.framework_prefixes)

    # --- Zenoh side -----------------------------------------------------------------------------
    def on_sample(self, sample: zenoh.Sample) -> None:
        key = bus.untapped(str(sample.key_expr))
        if self.params.exclude and self.excluded(key):   # subscribed to every tap (no graph known)
            return
        att = bus.parse_attachment(sample.attachment)
        if att is not None:
            # What the tap decimated (or dropped) at the publisher shows as a sequence gap.
            seq, _, epoch = att
            last = self.last_seq.get(key)
            if last is not None and last[0] == epoch and seq > last[1] + 1:
                self.slots.skip(key, seq - last[1] - 1)
            self.last_seq[key] = (epoch, seq)
        self.slots.put(key, (sample.payload, sample.encoding, time.time_ns()))

    def excluded(self, key: str) -> bool:
        return any(re.search(p, key) for p in self.params.exclude)

    def subscription_keys(self) -> list[str]:
        """The viewer taps of the namespace (``_tap/<ns>/**``, see ``bus.Tap``: decimated copies, so
        the monitor never subscribes to a stream itself) plus the framework's health and log keys;
        with ``exclude`` and a known graph, only the taps of the graph's keys that are not excluded."""
        framework = [bus.health_key(self.ns, "*"), bus.log_key(self.ns, "*")]
        if not self.params.exclude or not self.key_types:
            return [bus.tap_key(f"{self.ns}/**")] + framework
        keep = sorted(bus.tap_key(k) for k in self.key_types if not self.excluded(k))
        return keep + framework

    def connect(self, endpoint: str) -> None:
        cfg = bus.config(connect=[endpoint], listen=["tcp/127.0.0.1:0"])
        self.session = zenoh.open(cfg)
        self.subs = [self.session.declare_subscriber(k, self.on_sample) for k in self.subscription_keys()]

    # --- logging thread -------------------------------------------------------------------------
    def start(self) -> None:
        self.thread = threading.Thread(target=self._loop, name="rerun-logger", daemon=True)
        self.thread.start()

    def _typename(self, key: str, enc) -> str | None:
        t = bus.typename_of(enc)
        if t:
            return t
        if key.startswith(self.health_prefix):
            return HEALTH
        if key.startswith(self.log_prefix):
            return LOG
        return self.key_types.get(key)

    def log_one(self, key: str, item) -> None:
        payload, enc, recv_ns = item
        typename = self._typename(key, enc)
        if typename is None or not msgs.known(typename):
            self.mapper.stats.unsupported[f"{key} ({typename})"] = self.mapper.stats.unsupported.get(
                f"{key} ({typename})", 0) + 1
            return
        try:
            msg = msgs.decode(payload.to_bytes(), typename)
        except msgs.DecodeError:
            self.decode_errors[key] = self.decode_errors.get(key, 0) + 1
            return
        try:
            if self.mapper.log(key, typename, msg, recv_ns=recv_ns):
                self.logged[key] = self.logged.get(key, 0) + 1
        except Exception as exc:  # a malformed message must not stop the monitor
            self.log_errors += 1
            if self.log_errors <= 5:
                print(f"monitor: could not log {key} ({typename}): {type(exc).__name__}: {exc}", flush=True)

    def _allow(self, key: str, now: float) -> float | None:
        """Token bucket per key (``max_rate_hz``, burst 2, so a steady 20 Hz stream with jitter is not
        thinned): None when the key may be logged now, else the time it may."""
        if self.params.max_rate_hz <= 0 or not self._rate_limited(key):
            return None
        rate = self.params.max_rate_hz * self.governor.scale
        tokens, t = self.last_logged.get(key, (2.0, now))
        tokens = min(2.0, tokens + (now - t) * rate)
        if tokens >= 1.0:
            self.last_logged[key] = (tokens - 1.0, now)
            return None
        self.last_logged[key] = (tokens, now)
        return now + (1.0 - tokens) / rate

    def _loop(self) -> None:
        yield_cpu()
        next_stats = time.monotonic() + 1.0
        while not self.stopping.is_set():
            self.slots.wait(0.05)
            now = time.monotonic()
            self.governor.update(now)
            soonest = None
            for key in self.slots.pending():
                due = self._allow(key, now)
                if due is not None:
                    soonest = due if soonest is None else min(soonest, due)
                    continue
                item = self.slots.take(key)
                if item is None:
                    continue
                self.log_one(key, item)
                while key.startswith(self.log_prefix) and (item := self.slots.take(key)) is not None:
                    self.log_one(key, item)
                now = time.monotonic()
            if now >= next_stats:
                next_stats = now + 1.0
                self.log_skipped()
            if soonest is not None:
                # Some keys are rate limited: sleep until the first is due instead of spinning.
                time.sleep(max(0.0, min(soonest - time.monotonic(), 0.05)))

    def log_skipped(self) -> None:
        self.mapper.set_stamp(time.time_ns())
        skipped = dict(self.slots.skipped)
        base = entity(f"{self.ns}/{MONITOR_CHUNK}/skipped")
        self.rec.log(base, rr.Scalars([float(sum(skipped.values()))]))
        prefix = self.ns + "/"
        for key, n in skipped.items():
            tail = key[len(prefix):] if key.startswith(prefix) else key
            self.rec.log(f"{entity(f'{self.ns}/{MONITOR_CHUNK}/skipped_by_key')}/{entity(tail).lstrip('/')}",
                         rr.Scalars([float(n)]))

    # --- stop -----------------------------------------------------------------------------------
    def stop(self) -> dict:
        self.stopping.set()
        for sub in self.subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        if self.thread is not None:
            self.thread.join(timeout=5.0)
        # Log what is still pending once (the newest per key), so every key that arrived shows up.
        pending = 0
        for key in self.slots.pending():
            while (item := self.slots.take(key)) is not None:
                self.log_one(key, item)
                pending += 1
        try:
            self.log_skipped()
        except Exception:
            pass
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass
        return self.report(pending)

    def report(self, pending_at_stop: int = 0) -> dict:
        keys = sorted(set(self.slots.received) | set(self.logged))
        rows = {k: {"received": self.slots.received.get(k, 0), "logged": self.logged.get(k, 0),
                    "skipped": self.slots.skipped.get(k, 0)} for k in keys}
        return {"keys": rows, "received": sum(self.slots.received.values()), "logged": sum(self.logged.values()),
                "skipped": sum(self.slots.skipped.values()), "logged_at_stop": pending_at_stop,
                "archetypes": dict(self.mapper.stats.logged), "unsupported": dict(self.mapper.stats.unsupported),
                "decode_errors": dict(self.decode_errors), "log_errors": self.log_errors,
                "cpu_s": round(time.process_time() - self.cpu0, 2),
                "busy_throttled_s": round(self.governor.throttled_s, 1),
                "busy_min_rate_scale": round(self.governor.min_seen, 3),
                "wall_s": round(time.monotonic() - self.wall0, 2)}


def format_report(r: dict) -> str:
    lines = [f"monitor: {r['received']} received, {r['logged']} logged, {r['skipped']} skipped "
             "(by design: at most max_rate_hz per key is shown)",
             f"  {'KEY':<44} {'RECEIVED':>9} {'LOGGED':>8} {'SKIPPED':>8}"]
    for k, v in r["keys"].items():
        lines.append(f"  {k:<44} {v['received']:>9} {v['logged']:>8} {v['skipped']:>8}")
    if r["unsupported"]:
        lines.append("  not mapped: " + ", ".join(f"{k} x{n}" for k, n in r["unsupported"].items()))
    return "\n".join(lines)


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
    priority = yield_cpu([t for t in _thread_ids() if t != main_tid])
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
