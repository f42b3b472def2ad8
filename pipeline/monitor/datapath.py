"""The monitor's data path: Zenoh samples -> keep-latest slots -> one logging thread -> ``Mapper``.

The Zenoh callback puts each sample (payload reference, encoding, receive time) into a
keep-latest slot for its key (``Slots``: no decoding, no copy, so Zenoh's receive thread is never
held up and the publishers' congestion control never sees the monitor as slow). One logging thread
takes the newest sample of each key round-robin, at most ``max_rate_hz`` per key (a viewer shows no
more; down to ``BUSY_MIN_RATE_HZ`` while the rest of the machine leaves little CPU free,
``governor.BusyGovernor``), decodes it and hands it to the ``Mapper``. What a newer sample replaced
before it was logged is counted as skipped per key; the counts are logged as ``Scalars`` under
``<ns>/_monitor/skipped`` each second and printed on stop. Log lines (``<ns>/_log/<node>``) get a
256-deep slot instead of 1 and no rate limit, so a burst of log lines is not lost.
"""

from __future__ import annotations

import re
import threading
import time
from dataclasses import dataclass, fields

import rerun as rr
import zenoh

from .. import bus, msgs
from .governor import BusyGovernor, yield_cpu
from .mapping import HEALTH, LOG, MONITOR_CHUNK, Mapper, MapperParams, entity
from .slots import Slots

LOG_SLOT_DEPTH = 256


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
