"""Replay: publish a recording's messages on their keys with their original spacing.

- Each replayed key gets a publisher with the type encoding (``bus.encoding``), blocking congestion
  control (a slow consumer slows the replay down instead of losing messages) and fresh attachments
  (sequence numbers from 1, a new publisher epoch, send time now).
- Timing: message i goes out at ``t0 + (log_time_i - log_time_0) / rate`` on the monotonic clock;
  ``rate 0`` sends as fast as the consumers take them. Under ``laundry replay --graph --rate 0``
  that is a barrier (``Barrier``): the next message leaves only once every live consumer of this
  one has handled it, and every live node it fed has handled what they published, so nothing is
  dropped whatever the input policies (a ``latest`` queue of 1 included) and a replay is the same
  regression run on any machine.
- Before the first message the replayer waits for every key to have a matching subscriber
  (``--rate 0``: for as long as it takes; otherwise up to ``wait_s``) and, under
  ``laundry replay --graph``, for every live node to have declared its subscribers (its liveliness
  token, or its ``running`` log line), then ``SETTLE_S`` for routes.
- Selection: ``start_s`` / ``end_s`` seconds from the start of the recording, ``topics`` /
  ``exclude`` regexes (searched in the recorded key), ``only`` (an explicit key set), and
  ``remap`` OLD:=NEW (a key equal to OLD, or under OLD/, is published under NEW instead).
"""

from __future__ import annotations

import argparse
import os
import random
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from .. import bus, msgs
from .fileinfo import BadRecording, read_info

SETTLE_S = 0.5


@dataclass
class ReplayParams:
    rate: float = 1.0
    loop: bool = False
    start_s: float | None = None
    end_s: float | None = None
    topics: str | None = None
    exclude: str | None = None
    remap: list[tuple[str, str]] = field(default_factory=list)
    only: set[str] | None = None


def parse_remap(text: str) -> tuple[str, str]:
    old, sep, new = text.partition(":=")
    if not sep or not old or not new:
        raise ValueError(f"--remap wants OLD:=NEW, got {text!r}")
    return old.strip("/"), new.strip("/")


def remap_key(key: str, remaps: list[tuple[str, str]]) -> str:
    """The Zenoh key a recorded topic is published on. Leading/trailing slashes go (ROS 2 tools
    write topics as ``/camera/depth``; Zenoh keys cannot start with one), then the first remap
    that matches applies."""
    key = key.strip("/")
    for old, new in remaps:
        if key == old:
            return new
        if key.startswith(old + "/"):
            return new + key[len(old):]
    return key


def selected_channels(path: str | Path, p: ReplayParams, warn=None) -> tuple[dict[str, str], int]:
    """{recorded key: type} of what the parameters select, and the recording's start (ns)."""
    info = read_info(path)
    if not info.indexed:
        raise BadRecording(f"{path}: has no index (the recorder did not close it); "
                           f"run `laundry recover {path} -o OUT` and replay OUT")
    inc = re.compile(p.topics) if p.topics else None
    exc = re.compile(p.exclude) if p.exclude else None
    out, unknown = {}, []
    for t, c in info.channels.items():
        if not c.count or (inc and not inc.search(t)) or (exc and exc.search(t)):
            continue
        if p.only is not None and t not in p.only:
            continue
        if not msgs.known(c.typename):
            unknown.append(f"{t} ({c.typename or 'no schema'})")
            continue
        out[t] = c.typename
    if unknown and warn is not None:
        warn(f"warning: not replaying channels of unknown type: {', '.join(unknown)}")
    return out, info.start_ns or 0


def iter_messages(path: str | Path, topics: list[str], start_ns: int, p: ReplayParams
                  ) -> Iterator[tuple[str, bytes, int]]:
    """(recorded key, CDR bytes, log_time) in log-time order within the selected window."""
    from mcap.reader import SeekingReader

    lo = start_ns + int(p.start_s * 1e9) if p.start_s is not None else None
    hi = start_ns + int(p.end_s * 1e9) if p.end_s is not None else None
    with open(path, "rb") as f:
        for _sch, ch, m in SeekingReader(f).iter_messages(topics=topics, start_time=lo, end_time=hi,
                                                          log_time_order=True):
            yield ch.topic, m.data, m.log_time


@dataclass
class PlayResult:
    messages: int = 0
    wall_s: float = 0.0
    span_s: float = 0.0        # recorded time covered
    max_late_ms: float = 0.0   # worst lateness against the schedule (rate > 0)
    loops: int = 0


class Player:
    """Publishers for the replayed keys (after remapping) on a Zenoh session."""

    def __init__(self, session, channels: dict[str, str], remaps: list[tuple[str, str]]):
        import zenoh

        self.epoch = random.getrandbits(63)
        self.keymap = {k: remap_key(k, remaps) for k in channels}
        self.pubs = {}
        self.seq: dict[str, int] = {}
        for k, typename in channels.items():
            out = self.keymap[k]
            self.pubs[k] = session.declare_publisher(out, encoding=bus.encoding(typename),
                                                     congestion_control=zenoh.CongestionControl.BLOCK,
                                                     reliability=zenoh.Reliability.RELIABLE)
            self.seq[k] = 0
        # The replayer stands in for the nodes that published these keys: it offers viewer taps too.
        self.taps = {k: bus.Tap(session, self.keymap[k], bus.encoding(t)) for k, t in channels.items()}

    def unmatched(self) -> list[str]:
        return [self.keymap[k] for k, p in self.pubs.items() if not p.matching_status.matching]

    def wait_matching(self, timeout_s: float | None, stop: threading.Event) -> list[str]:
        t_end = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            left = self.unmatched()
            if not left or stop.is_set() or (t_end is not None and time.monotonic() >= t_end):
                return left
            stop.wait(0.05)

    def send(self, key: str, data: bytes) -> None:
        s = self.seq[key] = self.seq[key] + 1
        now_ns = time.time_ns()
        att = bus.attachment(s, now_ns, self.epoch)
        self.pubs[key].put(data, attachment=att)
        self.taps[key].offer(data, att, now_ns)

    def play(self, source, rate: float, loop: bool, stop: threading.Event, barrier: "Barrier | None" = None
             ) -> PlayResult:
        """``source()`` gives a fresh iterator of (key, data, log_time) for each pass; with a
        ``barrier`` each message waits until the graph has handled it (``Barrier.wait``)."""
        r = PlayResult()
        t_start = time.monotonic()
        while not stop.is_set():
            t0 = time.monotonic()
            first = last = None
            for key, data, log_ns in source():
                if stop.is_set():
                    break
                if first is None:
                    first = log_ns
                last = log_ns
                if rate > 0:
                    target = t0 + (log_ns - first) / 1e9 / rate
                    delay = target - time.monotonic()
                    if delay > 0:
                        stop.wait(delay)
                    else:
                        r.max_late_ms = max(r.max_late_ms, -delay * 1e3)
                self.send(key, data)
                r.messages += 1
                if barrier is not None:
                    barrier.wait(self.keymap[key], self.epoch, self.seq[key], stop)
            if first is not None:
                r.span_s += (last - first) / 1e9
            r.loops += 1
            if not loop or first is None:
                break
        r.wall_s = time.monotonic() - t_start
        return r

    def close(self) -> None:
        for p in self.pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass


class Barrier:
    """Waits until a replayed message has been handled by the graph.

    Nodes run with ``ack`` in their spec publish ``laundry_msgs/msg/Handled`` on
    ``<ns>/_ack/<node>`` after each input message (``pipeline.runtime``): the input key, the
    publisher's epoch and sequence number of the message, and the node's own output sequence
    numbers once the handler returned. ``wait(key, epoch, seq)`` returns once every live consumer
    of ``key`` (``consumers``: key -> node ids) has handled that message or a later one, and, for
    each output they had published by then, every live consumer of it has handled that far, and so
    on down the graph (each node once per wait, so cycles such as controller <-> driver end). A
    node whose liveliness token is gone (it crashed, or stopped) is not waited for; ``timeout_s``
    bounds a wait for a node that hangs."""

    def __init__(self, session, namespace: str, consumers: dict[str, list[str]], timeout_s: float = 120.0):
        self.consumers = {k: list(v) for k, v in consumers.items()}
        self.timeout_s = timeout_s
        self.cv = threading.Condition()
        self.acks: dict[tuple[str, str, int], tuple[int, int, list[tuple[str, int]]]] = {}
        self.live: set[str] = set()
        self.timeouts = 0
        self.subs = [session.declare_subscriber(f"{namespace}/{bus.FRAMEWORK_CHUNKS[3]}/*", self._on_ack),
                     session.liveliness().declare_subscriber(f"{namespace}/{bus.FRAMEWORK_CHUNKS[2]}/*",
                                                             self._on_token, history=True)]

    def _on_ack(self, sample) -> None:
        try:
            m = msgs.decode(sample.payload.to_bytes(), "laundry_msgs/msg/Handled")
        except msgs.DecodeError:
            return
        k = (m.node, m.key, int(m.epoch))
        with self.cv:
            old = self.acks.get(k)
            if old is None or int(m.seq) >= old[0]:
                self.acks[k] = (int(m.seq), int(m.out_epoch), list(zip(m.out_keys, (int(x) for x in m.out_seqs))))
            self.cv.notify_all()

    def _on_token(self, sample) -> None:
        import zenoh

        node = str(sample.key_expr).rsplit("/", 1)[-1]
        with self.cv:
            if sample.kind == zenoh.SampleKind.PUT:
                self.live.add(node)
            else:
                self.live.discard(node)
            self.cv.notify_all()

    def wait(self, key: str, epoch: int, seq: int, stop: threading.Event) -> bool:
        """True once the message and what it caused have been handled; False on ``timeout_s``."""
        pending = [(c, key, epoch, seq) for c in self.consumers.get(key, ())]
        visited: set[str] = set()
        t_end = time.monotonic() + self.timeout_s
        with self.cv:
            while pending and not stop.is_set():
                node, k, e, s = pending[0]
                ack = self.acks.get((node, k, e))
                if node not in self.live:
                    pending.pop(0)
                elif ack is not None and ack[0] >= s:
                    pending.pop(0)
                    if node not in visited:
                        visited.add(node)
                        for out_key, out_seq in ack[2]:
                            if out_seq:
                                pending += [(d, out_key, ack[1], out_seq) for d in self.consumers.get(out_key, ())
                                            if d != node]
                else:
                    left = t_end - time.monotonic()
                    if left <= 0:
                        self.timeouts += 1
                        return False
                    self.cv.wait(min(left, 0.5))
        return True

    def close(self) -> None:
        for s in self.subs:
            try:
                s.undeclare()
            except Exception:
                pass


class NodeWatch:
    """Knows when the graph's live nodes have declared their subscribers: a node's liveliness token
    ``<ns>/_live/<node>`` is declared once it is set up and subscribed (``pipeline.runtime``); its
    ``running (pid ...)`` log line, published right after, counts too."""

    def __init__(self, session, namespace: str, nodes: list[str]):
        from .. import bus

        self.waiting = set(nodes)
        self.lock = threading.Lock()
        self.subs = [session.declare_subscriber(f"{namespace}/{bus.FRAMEWORK_CHUNKS[1]}/*", self._on_log),
                     session.liveliness().declare_subscriber(f"{namespace}/{bus.FRAMEWORK_CHUNKS[2]}/*",
                                                             self._on_token, history=True)]

    def _ready(self, node: str) -> None:
        with self.lock:
            self.waiting.discard(node)

    def _on_token(self, sample) -> None:
        import zenoh

        if sample.kind == zenoh.SampleKind.PUT:
            self._ready(str(sample.key_expr).rsplit("/", 1)[-1])

    def _on_log(self, sample) -> None:
        try:
            m = msgs.decode(sample.payload.to_bytes(), "rcl_interfaces/msg/Log")
        except msgs.DecodeError:
            return
        if m.msg.startswith("running (pid"):
            self._ready(m.name)

    def wait(self, stop: threading.Event, timeout_s: float = 120.0) -> set[str]:
        t_end = time.monotonic() + timeout_s
        while self.waiting and not stop.is_set() and time.monotonic() < t_end:
            stop.wait(0.05)
        for s in self.subs:
            s.undeclare()
        return set(self.waiting)


def replay(path: str | Path, p: ReplayParams, endpoint: str, namespace: str = "laundry",
           wait_s: float | None = None, wait_nodes: list[str] = (), ready_file: Path | None = None,
           stop: threading.Event | None = None, echo=print, consumers: dict[str, list[str]] | None = None,
           barrier_timeout_s: float = 120.0) -> PlayResult:
    """Publish a recording on a graph's bus; returns what was sent and how long it took. With
    ``consumers`` (key -> the live nodes that take it, whose runtimes acknowledge) and rate 0,
    each message waits for the graph to handle it (``Barrier``)."""
    import zenoh

    stop = stop or threading.Event()
    channels, start_ns = selected_channels(path, p, warn=echo)
    if not channels:
        raise BadRecording(f"{path}: nothing to replay (no channel matches the selection)")
    session = zenoh.open(bus.config(connect=[endpoint] if endpoint else [], listen=["tcp/127.0.0.1:0"]))
    try:
        barrier = Barrier(session, namespace, consumers, barrier_timeout_s) if consumers is not None and p.rate == 0 \
            else None
        watch = NodeWatch(session, namespace, list(wait_nodes)) if wait_nodes else None
        player = Player(session, channels, p.remap)
        if ready_file is not None:
            Path(ready_file).write_text(str(os.getpid()))
        if watch is not None:
            left = watch.wait(stop)
            if left:
                echo(f"warning: nodes not ready, replaying anyway: {', '.join(sorted(left))}")
        if wait_s is None:
            wait_s = None if p.rate == 0 else 2.0
        left = player.wait_matching(wait_s, stop)
        if left:
            echo(f"warning: no subscriber yet on {', '.join(sorted(left))}; replaying anyway")
        stop.wait(SETTLE_S)
        echo(f"replaying {len(channels)} keys from {path} at rate {p.rate:g}" + (" (loop)" if p.loop else "")
             + (", each message handled by the live nodes before the next" if barrier is not None else ""))
        topics = list(channels)
        res = player.play(lambda: iter_messages(path, topics, start_ns, p), p.rate, p.loop, stop, barrier)
        echo(f"replayed {res.messages} messages covering {res.span_s:.3f} s of recording in {res.wall_s:.3f} s"
             + (f" (worst lateness {res.max_late_ms:.1f} ms)" if p.rate > 0 else "")
             + (f"; {barrier.timeouts} not handled within {barrier.timeout_s:g} s" if barrier and barrier.timeouts
                else "; every one handled" if barrier else ""))
        if barrier is not None:
            barrier.close()
        time.sleep(0.2)   # let the last messages leave before the session closes
        player.close()
        return res
    finally:
        session.close()


def _parse(argv):
    a = argparse.ArgumentParser(prog="python -m pipeline.recording.replay",
                                description="Replayer process (started by `laundry replay --graph`).")
    a.add_argument("file", type=Path)
    a.add_argument("--connect", default=os.environ.get("LAUNDRY_HUB", ""))
    a.add_argument("--namespace", default=os.environ.get("LAUNDRY_NAMESPACE", "laundry"))
    a.add_argument("--rate", type=float, default=1.0)
    a.add_argument("--loop", action="store_true")
    a.add_argument("--start", type=float, default=None)
    a.add_argument("--end", type=float, default=None)
    a.add_argument("--topics", default=None)
    a.add_argument("--exclude", default=None)
    a.add_argument("--remap", action="append", default=[])
    a.add_argument("--only", action="append", default=None)
    a.add_argument("--wait", type=float, default=None)
    a.add_argument("--wait-nodes", default="")
    a.add_argument("--ready-file", type=Path, default=None)
    a.add_argument("--consumers", type=Path, default=None,
                   help="JSON {key: [live node ids]}: at rate 0, wait for them to handle each message")
    a.add_argument("--barrier-timeout", type=float, default=120.0)
    return a.parse_args(argv)


def main(argv=None) -> int:
    a = _parse(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    p = ReplayParams(a.rate, a.loop, a.start, a.end, a.topics, a.exclude, [parse_remap(r) for r in a.remap],
                     set(a.only) if a.only is not None else None)
    try:
        import json

        consumers = json.loads(a.consumers.read_text()) if a.consumers else None
        replay(a.file, p, a.connect, a.namespace, a.wait, [n for n in a.wait_nodes.split(",") if n],
               a.ready_file, stop, echo=lambda s: print(s, flush=True), consumers=consumers,
               barrier_timeout_s=a.barrier_timeout)
        code = 0
    except BadRecording as exc:
        print(f"error: {exc}", flush=True)
        code = 2
    sys.stdout.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
