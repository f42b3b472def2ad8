"""The recorder process: every key of a namespace (or a regex selection of them) into MCAP.

Run by ``laundry run --record`` as a launcher extra (``python -m pipeline.recording.recorder``), or
standalone by ``laundry record`` to attach to a running graph.

- Subscribes to ``<ns>/**``, which includes the framework's ``<ns>/_health/*`` and ``<ns>/_log/*``. The type of a key comes from the sample encoding
  (``bus.typename_of``); samples without a known type are counted and skipped (they could not be
  given a schema).
- The Zenoh callback only copies the payload and queues it; a writer thread does the MCAP work. The
  queue is bounded (bytes and items); when it is full the callback blocks, so blocking publishers
  (every reliable output) are held back instead of anything being dropped.
- Gaps in each publisher's sequence numbers (the attachment) are counted per key, written to the
  file (``laundry.stats``) and printed at stop.
- SIGTERM/SIGINT: wait until the keys have been quiet for ``QUIET_S`` (what the nodes sent just
  before they stopped is still arriving), then drain the queue and finish the file.
- A write error (disk full, file-size limit, unwritable path) stops the recorder with a clear
  message and exit status 4; the file stays valid up to the last complete chunk.
"""

from __future__ import annotations

import argparse
import collections
import datetime as dt
import json
import os
import platform
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from .. import bus, msgs
from .writer import DEFAULT_COMPRESSION, COMPRESSIONS, RecordingError, RecordingWriter, WriterParams, select_topics

EXIT_WRITE_ERROR = 4
QUIET_S = 0.3
CONNECT_WAIT_S = 10.0
MAX_DRAIN_WAIT_S = 3.0
QUEUE_MAX_BYTES = 256 * 1024 * 1024
QUEUE_MAX_ITEMS = 50_000


class BoundedQueue:
    """FIFO bounded by total bytes and item count; ``put`` blocks when full, ``get_batch`` waits."""

    def __init__(self, max_bytes: int = QUEUE_MAX_BYTES, max_items: int = QUEUE_MAX_ITEMS):
        self.max_bytes, self.max_items = max_bytes, max_items
        self.items: collections.deque = collections.deque()
        self.bytes = 0
        self.closed = False
        self.cv = threading.Condition()
        self.blocked_puts = 0

    def put(self, item, size: int) -> bool:
        with self.cv:
            if len(self.items) and (self.bytes + size > self.max_bytes or len(self.items) >= self.max_items):
                self.blocked_puts += 1
                while (not self.closed and len(self.items)
                       and (self.bytes + size > self.max_bytes or len(self.items) >= self.max_items)):
                    self.cv.wait(0.1)
            if self.closed:
                return False
            self.items.append((item, size))
            self.bytes += size
            self.cv.notify_all()
            return True

    def get_batch(self, timeout: float, max_items: int = 256) -> list:
        with self.cv:
            if not self.items:
                self.cv.wait(timeout)
            out = []
            while self.items and len(out) < max_items:
                item, size = self.items.popleft()
                self.bytes -= size
                out.append(item)
            if out:
                self.cv.notify_all()
            return out

    def close(self) -> None:
        with self.cv:
            self.closed = True
            self.cv.notify_all()


def package_versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for name in ("laundry-pipeline", "eclipse-zenoh", "mcap", "rosbags", "numpy", "rerun-sdk"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def recording_metadata(namespace: str, graph_text: str = "", graph_name: str = "",
                       graph_source: str = "") -> dict[str, str]:
    """The ``laundry.recording`` metadata record: graph, versions, host, start time."""
    return {
        "graph_name": graph_name, "graph_source": graph_source, "graph_yaml": graph_text,
        "namespace": namespace, "host": socket.gethostname(), "platform": platform.platform(),
        "python": platform.python_version(), "package_versions": json.dumps(package_versions()),
        "started_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join(sys.argv),
    }


@dataclass
class RecorderConfig:
    out: Path
    endpoint: str
    namespace: str = "laundry"
    include: list[str] = field(default_factory=list)
    exclude: list[str] = field(default_factory=list)
    params: WriterParams = field(default_factory=WriterParams)
    ready_file: Path | None = None
    count_leading_gaps: bool = False
    metadata: dict[str, str] = field(default_factory=dict)


class Recorder:
    def __init__(self, cfg: RecorderConfig):
        self.cfg = cfg
        self.select = select_topics(cfg.include, cfg.exclude)
        self.q = BoundedQueue()
        self.writer: RecordingWriter | None = None
        self.session = None
        self.subs: list = []
        self.failed: str | None = None
        self.done = threading.Event()
        self.untyped: dict[str, int] = collections.Counter()
        self.last_sample = time.monotonic()
        self.t_start = time.monotonic()
        self.thread = threading.Thread(target=self._write_loop, name="mcap-writer", daemon=True)

    def start(self) -> None:
        import zenoh

        self.writer = RecordingWriter(self.cfg.out, self.cfg.params, self.cfg.metadata,
                                      count_leading_gaps=self.cfg.count_leading_gaps)
        self.thread.start()
        cfg = bus.config(connect=[self.cfg.endpoint] if self.cfg.endpoint else [], listen=["tcp/127.0.0.1:0"])
        self.session = zenoh.open(cfg)
        ns = self.cfg.namespace
        # "<ns>/**" covers the framework's _health and _log keys too.
        self.subs.append(self.session.declare_subscriber(f"{ns}/**", self._on_sample))
        # Ready once connected to the hub: nodes that connect later learn of our subscribers from it.
        t_end = time.monotonic() + CONNECT_WAIT_S
        while self.cfg.endpoint and time.monotonic() < t_end and not self._connected():
            time.sleep(0.02)
        if self.cfg.ready_file is not None:
            Path(self.cfg.ready_file).write_text(str(os.getpid()))

    def _connected(self) -> bool:
        info = self.session.info     # the hub is a peer, or a router in a multi-host graph
        return bool(list(info.peers_zid()) or list(info.routers_zid()))

    # --- Zenoh thread: copy and queue, nothing slow -----------------------------------------------
    def _on_sample(self, sample) -> None:
        recv_ns = time.time_ns()
        key = str(sample.key_expr)
        if not self.select(key):
            return
        typename = bus.typename_of(sample.encoding)
        if typename is None or not msgs.known(typename):
            self.untyped[key] += 1
            return
        data = sample.payload.to_bytes()
        att = bus.parse_attachment(sample.attachment)
        self.last_sample = time.monotonic()
        self.q.put((key, typename, data, recv_ns, att), len(data))

    # --- writer thread ---------------------------------------------------------------------------
    def _write_loop(self) -> None:
        w = self.writer
        try:
            while True:
                batch = self.q.get_batch(timeout=0.1)
                for key, typename, data, recv_ns, att in batch:
                    w.write(key, typename, data, recv_ns, att)
                if not batch:
                    if self.q.closed:
                        break
                    w.tick()
        except RecordingError as exc:
            self.failed = str(exc)
            self.q.close()          # release any blocked Zenoh callback; later samples are discarded
        except Exception:
            import traceback

            self.failed = "recorder error (the file is closed with what it has):\n" + traceback.format_exc()
            self.q.close()
            try:
                w.close()
            except Exception:
                pass
        finally:
            self.done.set()

    def stop(self) -> None:
        """Wait for in-flight samples, stop subscribing, drain, finish the file."""
        t_end = time.monotonic() + MAX_DRAIN_WAIT_S
        while not self.failed and time.monotonic() < t_end and time.monotonic() - self.last_sample < QUIET_S:
            time.sleep(0.05)
        for s in self.subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self.q.close()
        self.done.wait()
        if not self.failed:
            try:
                self.writer.close()
            except RecordingError as exc:
                self.failed = str(exc)
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass

    def report(self) -> str:
        """The per-key table printed at stop."""
        w = self.writer
        elapsed = max(1e-9, time.monotonic() - self.t_start)
        lines = [f"{'key':<44} {'type':<32} {'received':>9} {'missed':>7} {'rate Hz':>8}"]
        for t, s in sorted(w.totals.items()):
            lines.append(f"{t:<44} {s.typename:<32} {s.received:>9} {s.missed:>7} {s.received / elapsed:>8.1f}")
        for k, n in sorted(self.untyped.items()):
            lines.append(f"{k:<44} {'(no known type: skipped)':<32} {n:>9}")
        tot = sum(s.received for s in w.totals.values())
        missed = sum(s.missed for s in w.totals.values())
        files = ", ".join(str(f.path) for f in w.files) or str(w.path)
        lines.append(f"recorded {tot} messages on {len(w.totals)} keys, {missed} missed, into {files}")
        return "\n".join(lines)


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m pipeline.recording.recorder",
                                description="Record a graph's keys to MCAP (started by `laundry run --record`).")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--connect", default=os.environ.get("LAUNDRY_HUB", ""), metavar="ENDPOINT")
    p.add_argument("--namespace", default=os.environ.get("LAUNDRY_NAMESPACE", "laundry"))
    p.add_argument("--include", action="append", default=[], metavar="REGEX")
    p.add_argument("--exclude", action="append", default=[], metavar="REGEX")
    p.add_argument("--compression", choices=list(COMPRESSIONS), default=DEFAULT_COMPRESSION)
    p.add_argument("--split-size-mb", type=float, default=0.0)
    p.add_argument("--split-duration-s", type=float, default=0.0)
    p.add_argument("--ready-file", type=Path, default=None)
    p.add_argument("--graph-file", type=Path, default=None, help="graph YAML to store in the file")
    p.add_argument("--graph-source", default=None, help="where that graph came from (default: --graph-file)")
    p.add_argument("--count-leading-gaps", action="store_true",
                   help="the recorder starts before the publishers: a first sequence number > 1 counts as missed")
    return p.parse_args(argv)


def config_from_args(a) -> RecorderConfig:
    text, name = "", ""
    if a.graph_file is not None:
        try:
            text = Path(a.graph_file).read_text()
            import yaml

            name = str((yaml.safe_load(text) or {}).get("name", ""))
        except Exception:
            pass
    meta = recording_metadata(a.namespace, text, name, a.graph_source or str(a.graph_file or ""))
    params = WriterParams(compression=a.compression, split_size_mb=a.split_size_mb,
                          split_duration_s=a.split_duration_s)
    return RecorderConfig(a.out, a.connect, a.namespace, a.include, a.exclude, params, a.ready_file,
                          a.count_leading_gaps, meta)


def run(cfg: RecorderConfig, echo=print) -> int:
    """Record until SIGTERM/SIGINT or a write error; returns the exit status."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # a file-size limit becomes an EFBIG error
    rec = Recorder(cfg)
    try:
        rec.start()
    except RecordingError as exc:
        echo(f"error: {exc}")
        return EXIT_WRITE_ERROR
    echo(f"recording {cfg.namespace}/** to {rec.writer.path} ({cfg.params.compression})")
    while not stop.is_set() and not rec.done.is_set():
        stop.wait(0.1)
    rec.stop()
    if rec.failed:
        echo(f"error: {rec.failed}")
    echo(rec.report())
    return EXIT_WRITE_ERROR if rec.failed else 0


def main(argv=None) -> int:
    a = _parse(argv)
    code = run(config_from_args(a), echo=lambda s: print(s, flush=True))
    sys.stdout.flush()
    os._exit(code)   # Zenoh's threads can delay interpreter exit; everything is closed already


if __name__ == "__main__":
    main()
