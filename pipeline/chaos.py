"""``laundry chaos GRAPH --duration S``: fault injection under load, then a loss audit.

The graph runs with the recorder. For ``duration`` seconds, at seeded random times, the chaos
monkey either SIGKILLs a random node (the launcher restarts it by policy) or cuts a node off the
bus: it freezes the process (SIGSTOP) for longer than the Zenoh lease, so its peers drop the links,
then lets it go (SIGCONT) and the links come back. The recorder itself is never touched: it is the
witness.

The audit compares, per key, what each publisher process put (its publish ledger, see
``pipeline.runtime``: the last sequence number handed to Zenoh, surviving a SIGKILL) with what the
recording holds (MCAP ``sequence`` = the publisher's sequence number). Every missing message must
be accounted for:

- ``missed``: a hole in a publisher's sequence inside the recording (counted by the recorder, in
  the file's ``laundry.stats``);
- ``lost at kill``: the tail of a publisher that was SIGKILLed: messages it had put but that were
  still in its own process (Zenoh's send queue) when it died.

``unaccounted`` = published - recorded - missed - lost at kill must be 0 for every key.
"""

from __future__ import annotations

import json
import os
import random
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from .runtime import LEDGER, LEDGER_HEAD


@dataclass
class Event:
    t_s: float
    kind: str       # "kill" | "cut" | "restore"
    node: str
    pid: int


@dataclass
class KeyAudit:
    key: str
    publishers: int = 0
    published: int = 0
    recorded: int = 0
    missed: int = 0
    lost_at_kill: int = 0

    @property
    def unaccounted(self) -> int:
        return self.published - self.recorded - self.missed - self.lost_at_kill


@dataclass
class ChaosReport:
    duration_s: float
    events: list[Event] = field(default_factory=list)
    restarts: dict[str, int] = field(default_factory=dict)
    keys: list[KeyAudit] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(k.unaccounted == 0 for k in self.keys)


def read_ledger(ledger_dir: Path) -> dict[tuple[str, str], list[tuple[int, int, int]]]:
    """{(node, output): [(start_ns, epoch, last_seq), ...] in start order}."""
    out: dict[tuple[str, str], list] = {}
    for p in ledger_dir.glob("*.seq"):
        node, output, epoch_hex, _ = p.name.rsplit(".", 3)
        raw = p.read_bytes()
        if len(raw) < 16:
            continue
        start = LEDGER_HEAD.unpack_from(raw, 0)[0]
        last = LEDGER.unpack_from(raw, 8)[0]
        out.setdefault((node, output), []).append((start, int(epoch_hex, 16), last))
    for v in out.values():
        v.sort()
    return out


def recorded_runs(mcap_path: Path) -> dict[str, list[list[int]]]:
    """{key: [[seq, ...] per publisher run]}: a run ends where the sequence starts again."""
    from mcap.reader import make_reader

    runs: dict[str, list[list[int]]] = {}
    with open(mcap_path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            r = runs.setdefault(channel.topic, [])
            if not r or message.sequence <= r[-1][-1]:
                r.append([])
            r[-1].append(message.sequence)
    return runs


def audit(g, ledger_dir: Path, mcap_path: Path) -> list[KeyAudit]:
    ledger = read_ledger(ledger_dir)
    runs = recorded_runs(mcap_path)
    keys = []
    for rn in g.resolved.values():
        for oname, (port, _) in rn.outputs.items():
            epochs = ledger.get((rn.id, oname), [])        # every process start, in order
            a = KeyAudit(port.key, publishers=sum(1 for e in epochs if e[2] > 0))
            key_runs = list(runs.get(port.key, []))
            for i, (_start, _epoch, last) in enumerate(epochs):
                if last == 0:
                    continue                                # put nothing (e.g. stopped while starting)
                a.published += last
                seqs = key_runs.pop(0) if key_runs else []
                got = len(set(seqs))
                a.recorded += got
                top = max(seqs) if seqs else 0
                a.missed += top - got          # holes below the highest recorded seq
                # Put but never recorded, by a publisher that did not live to the end (a later one
                # exists): lost inside the killed process. The last publisher was stopped cleanly, so
                # a tail of its would stay unaccounted.
                if i < len(epochs) - 1:
                    a.lost_at_kill += last - top
            keys.append(a)
    return keys


class Monkey(threading.Thread):
    def __init__(self, launcher, duration_s: float, seed: int, mean_interval_s: float, cut_s: float):
        super().__init__(daemon=True)
        self.launcher, self.duration_s = launcher, duration_s
        self.rng = random.Random(seed)
        self.mean_interval_s, self.cut_s = mean_interval_s, cut_s
        self.events: list[Event] = []
        self.stop = threading.Event()

    def run(self) -> None:
        t0 = time.monotonic()
        time.sleep(2.0)    # let the graph come up
        while not self.stop.is_set() and time.monotonic() - t0 < self.duration_s:
            wait = self.rng.expovariate(1.0 / self.mean_interval_s)
            if self.stop.wait(wait):
                break
            live = [(n, p.proc) for n, p in self.launcher.procs.items() if p.proc is not None and p.proc.poll() is None]
            if not live:
                continue
            node, proc = self.rng.choice(sorted(live, key=lambda x: x[0]))
            t = time.monotonic() - t0
            if self.rng.random() < 0.5:
                os.kill(proc.pid, signal.SIGKILL)
                self.events.append(Event(t, "kill", node, proc.pid))
            else:
                os.kill(proc.pid, signal.SIGSTOP)
                self.events.append(Event(t, "cut", node, proc.pid))
                self.stop.wait(self.cut_s)
                try:
                    os.kill(proc.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
                self.events.append(Event(time.monotonic() - t0, "restore", node, proc.pid))


def run_chaos(graph_path: str, duration_s: float, seed: int = 0, mean_interval_s: float = 4.0,
              cut_s: float = 12.0, run_dir: Path | None = None, echo=print) -> ChaosReport:
    from .graph import load
    from .launcher import Launcher, utc_stamp
    from .recording.launch import recorder_extra

    g = load(graph_path)
    run_dir = run_dir or Path("runs") / f"{g.name}-chaos-{utc_stamp()}"
    mcap_path = run_dir / "chaos.mcap"
    rec = recorder_extra(g, mcap_path, run_dir)
    launcher = Launcher(g, run_dir=run_dir, extras=[rec], echo=lambda line: None)
    for p in launcher.procs.values():       # chaos needs restarts: at least on-failure, many of them
        if p.rn.decl.restart.policy == "never":
            p.rn.decl.restart.policy = "on-failure"
        p.rn.decl.restart.max_restarts = max(p.rn.decl.restart.max_restarts, 1000)
        p.rn.decl.restart.backoff_s = min(p.rn.decl.restart.backoff_s, 0.5)
    monkey = Monkey(launcher, duration_s, seed, mean_interval_s, cut_s)
    monkey.start()
    t0 = time.monotonic()
    launcher.run(duration_s=duration_s, install_signals=False)
    monkey.stop.set()
    monkey.join(timeout=cut_s + 5)
    report = ChaosReport(time.monotonic() - t0, monkey.events,
                         {n: p.restarts for n, p in launcher.procs.items()})
    report.keys = audit(g, launcher.ledger_dir, mcap_path)
    return report


def format_report(r: ChaosReport) -> str:
    kills = sum(e.kind == "kill" for e in r.events)
    cuts = sum(e.kind == "cut" for e in r.events)
    lines = [f"chaos: {r.duration_s:.0f} s, {kills} SIGKILLs, {cuts} cuts; restarts: "
             + ", ".join(f"{n}={c}" for n, c in r.restarts.items())]
    lines.append(f"{'KEY':<36} {'PUBS':>4} {'PUBLISHED':>10} {'RECORDED':>9} {'MISSED':>7} {'AT KILL':>8} "
                 f"{'UNACCOUNTED':>12}")
    for k in r.keys:
        lines.append(f"{k.key:<36} {k.publishers:>4} {k.published:>10} {k.recorded:>9} {k.missed:>7} "
                     f"{k.lost_at_kill:>8} {k.unaccounted:>12}")
    lines.append("every loss accounted for" if r.ok else "LOSSES NOT ACCOUNTED FOR")
    return "\n".join(lines)


def to_json(r: ChaosReport) -> str:
    return json.dumps({"chaos": {"duration_s": r.duration_s, "events": [e.__dict__ for e in r.events],
                                 "restarts": r.restarts, "ok": r.ok,
                                 "keys": [dict(k.__dict__, unaccounted=k.unaccounted) for k in r.keys]}})
