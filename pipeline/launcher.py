"""The launcher: starts every node of a graph as its own process and supervises it.

- Each node runs ``python -m pipeline.runtime`` with its resolved spec; its stdout/stderr go to the
  terminal prefixed with the node id and to ``<run dir>/logs/<node>.log``.
- Restart by the node's policy (``never``, ``on-failure``, ``always``) with exponential backoff
  from ``backoff_s`` (doubling, capped at 30 s) up to ``max_restarts``.
- SIGINT/SIGTERM (or ``--duration``) stops the graph: SIGTERM to every node, SIGKILL after
  ``stop_timeout_s``; each node's process group goes with it. Children get SIGKILL if the launcher
  itself dies (PR_SET_PDEATHSIG), so no process outlives the run. To run a graph from a program
  (an experiment, a test), use ``pipeline.session.GraphSession``: it starts ``laundry run`` the
  same way, so the launcher dies with its caller.
- Exit status 0 when no node failed, 1 otherwise.
- The launcher hosts the graph's Zenoh hub (see ``pipeline.bus``) and writes ``bus.json`` into the
  run directory so ``laundry ps`` / ``laundry monitor`` can attach from another terminal.
"""

from __future__ import annotations

import ctypes
import datetime as dt
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, TextIO

import zenoh

from . import bus, security
from .graph import Graph, ResolvedNode

STOP_TIMEOUT_S = 3.0
MAX_BACKOFF_S = 30.0
PR_SET_PDEATHSIG = 1


def die_with_parent(new_session: bool = False) -> Callable[[], None]:
    """A ``preexec_fn`` for a child that must not outlive this process: the child gets SIGKILL when its
    parent dies (``prctl(PR_SET_PDEATHSIG)``; if the parent is already gone by then, at once) and runs in
    its own process group (``setpgrp``), so a terminal's Ctrl-C reaches only the parent, which stops its
    children in order, and the parent can kill the child's whole group. With ``new_session`` (Popen's
    ``start_new_session``, which makes the group itself) it only sets the death signal.

    Linux ties the death signal to the *thread* that started the child: start children from a thread
    that lives as long as they should (the launcher's and the session's start from the main thread)."""
    parent = os.getpid()

    def setup() -> None:
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        except OSError:
            pass
        if os.getppid() != parent:          # the parent died before the death signal was armed
            os.kill(os.getpid(), signal.SIGKILL)
        if not new_session:
            os.setpgrp()

    return setup


def kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process group ``proc`` leads (itself and anything it started that stayed in its group)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def node_spec(g: Graph, rn: ResolvedNode, zenoh_section: dict[str, Any]) -> dict[str, Any]:
    return {
        "node": rn.id,
        "operator": rn.decl.operator,
        "namespace": g.namespace,
        "params": rn.params,
        "inputs": {n: {"key": p.key, "type": p.type, "queue": i.queue, "policy": i.policy}
                   for n, (p, i) in rn.inputs.items()},
        "outputs": {n: {"key": p.key, "type": p.type, "reliable": o.reliable} for n, (p, o) in rn.outputs.items()},
        "zenoh": zenoh_section,
        "host": rn.decl.host or "",
        "tap_rate_hz": tap_rate_hz(g),
    }


def tap_rate_hz(g: Graph) -> float:
    """The viewer taps' rate: the monitor's per-key rate (graph ``rerun.max_rate_hz``), so a tap never
    sends what the monitor would skip anyway."""
    r = (g.rerun or {}).get("max_rate_hz", bus.TAP_RATE_HZ) if isinstance(g.rerun, dict) else bus.TAP_RATE_HZ
    try:
        return max(0.0, float(r))
    except (TypeError, ValueError):
        return bus.TAP_RATE_HZ


@dataclass
class ExtraProc:
    """A process of the run that is not an operator of the graph (recorder, monitor, replayer).

    Extras start before the nodes (the launcher waits up to ``ready_timeout_s`` for ``ready_file``
    to exist, so a recorder is subscribed before the first message) and stop after them (so a
    recorder receives everything the nodes sent). ``env`` is added to the launcher's environment.
    """

    name: str
    argv: list[str]
    env: dict[str, str] = field(default_factory=dict)
    ready_file: Path | None = None
    ready_timeout_s: float = 15.0
    stop_timeout_s: float = 10.0
    proc: subprocess.Popen | None = None
    log_file: TextIO | None = None
    reader: threading.Thread | None = None


@dataclass
class NodeProc:
    rn: ResolvedNode
    spec: dict[str, Any]
    log_path: Path
    proc: subprocess.Popen | None = None
    restarts: int = 0
    failures: int = 0
    next_start: float = 0.0
    done: bool = False             # will not be started again
    last_exit: int | None = None
    log_file: TextIO | None = None
    reader: threading.Thread | None = None


def utc_stamp() -> str:
    return dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")


class Launcher:
    def __init__(self, g: Graph, run_dir: Path | None = None, hub_port: int | None = None,
                 echo: Callable[[str], None] | None = None,
                 stop_timeout_s: float = STOP_TIMEOUT_S, skip_nodes: set[str] = frozenset(),
                 extras: list[ExtraProc] = (), host: str | None = None):
        self.g = g
        if host is not None and host not in g.hosts:
            raise ValueError(f"host {host!r} is not in the graph's hosts ({', '.join(g.hosts) or 'none'})")
        self.host = host
        self.run_dir = Path(run_dir) if run_dir else Path("runs") / f"{g.name}-{utc_stamp()}"
        self.hub_port = hub_port or bus.free_port()
        self.hub_endpoint = f"tcp/127.0.0.1:{self.hub_port}"
        self.echo = echo or (lambda line: print(line, flush=True))
        self.stop_timeout_s = stop_timeout_s
        self.stop_event = threading.Event()
        self.lock = threading.Lock()
        self.procs: dict[str, NodeProc] = {}
        self.hub: zenoh.Session | None = None
        zover = dict(g.zenoh)
        self.zenoh_section = {"connect": [self.hub_endpoint], "listen": zover.pop("listen/endpoints", None),
                              "overrides": zover}
        logs = self.run_dir / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        self.ledger_dir = self.run_dir / "ledger"
        self.ledger_dir.mkdir(exist_ok=True)
        for rn in g.resolved.values():
            if rn.id in skip_nodes or (host is not None and rn.decl.host != host):
                continue
            zsec = self.zenoh_section
            acl = security.node_acl(g, rn.id)
            if acl is not None:
                zsec = dict(zsec, overrides=dict(zsec["overrides"], access_control=acl))
            self.procs[rn.id] = NodeProc(rn, node_spec(g, rn, zsec), logs / f"{rn.id}.log")
        self.extras = list(extras)
        self.extra_failed: list[str] = []
        consumers: dict[str, list[str]] = {}
        for rn in g.resolved.values():
            if rn.id in skip_nodes:
                continue
            for p, _ in rn.inputs.values():
                consumers.setdefault(p.key, []).append(rn.id)
        for np_ in self.procs.values():
            for o in np_.spec["outputs"].values():
                o["consumers"] = sorted(set(consumers.get(o["key"], [])) - {np_.rn.id})
                o["wait_match"] = bool(o["reliable"] and (o["consumers"] or self.extras))
            # A recorder or monitor takes the node's log lines too: its first line waits for the route.
            np_.spec["wait_log_match"] = bool(self.extras)

    # --- process management ------------------------------------------------------------------
    def _start(self, np_: NodeProc) -> None:
        env = bus.process_env(dict(os.environ))
        env["LAUNDRY_NODE_SPEC"] = json.dumps(dict(np_.spec, restarts=np_.restarts))
        env["PYTHONUNBUFFERED"] = "1"
        env["LAUNDRY_LEDGER_DIR"] = str(self.ledger_dir)
        argv = np_.spec.get("argv") or [sys.executable, "-m", "pipeline.runtime"]
        if np_.log_file is None:
            np_.log_file = open(np_.log_path, "a", buffering=1)
        np_.proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, preexec_fn=die_with_parent(), text=True,
                                    errors="replace")
        np_.reader = threading.Thread(target=self._pump, args=(np_, np_.proc), daemon=True)
        np_.reader.start()

    def _start_extra(self, x: ExtraProc) -> None:
        env = bus.process_env(dict(os.environ))
        env.update(x.env)
        env["PYTHONUNBUFFERED"] = "1"
        env["LAUNDRY_HUB"] = self.hub_endpoint
        env["LAUNDRY_NAMESPACE"] = self.g.namespace
        x.log_file = open(self.run_dir / "logs" / f"{x.name}.log", "a", buffering=1)
        x.proc = subprocess.Popen(x.argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, preexec_fn=die_with_parent(), text=True,
                                  errors="replace")
        x.reader = threading.Thread(target=self._pump, args=(x, x.proc), daemon=True)
        x.reader.start()
        if x.ready_file is not None:
            t_end = time.monotonic() + x.ready_timeout_s
            while not Path(x.ready_file).exists():
                if x.proc.poll() is not None or time.monotonic() > t_end:
                    self.echo(f"[launcher] {x.name} did not become ready"
                              + (f" (exit status {x.proc.returncode})" if x.proc.poll() is not None else ""))
                    self.extra_failed.append(x.name)
                    break
                time.sleep(0.02)

    def _stop_extras(self) -> None:
        for x in self.extras:
            if x.proc is None:
                continue
            if x.proc.poll() is None:
                x.proc.send_signal(signal.SIGTERM)
                try:
                    x.proc.wait(timeout=x.stop_timeout_s)
                except subprocess.TimeoutExpired:
                    self.echo(f"[launcher] {x.name} did not stop in {x.stop_timeout_s:.0f} s; SIGKILL")
                    kill_group(x.proc)
                    x.proc.wait()
            kill_group(x.proc)     # whatever it started in its group goes with it
            if x.proc.returncode not in (0, -signal.SIGTERM):
                self.extra_failed.append(x.name)
                self.echo(f"[launcher] {x.name} exited with status {x.proc.returncode}")
            if x.reader is not None:
                x.reader.join(timeout=2.0)
            if x.log_file is not None:
                x.log_file.close()
            x.proc = None

    def _pump(self, np_, proc: subprocess.Popen) -> None:
        prefix = f"[{np_.rn.id if isinstance(np_, NodeProc) else np_.name}] "
        for line in proc.stdout:
            line = line.rstrip("\n")
            np_.log_file.write(line + "\n")
            self.echo(prefix + line)

    def _supervise_once(self) -> None:
        now = time.monotonic()
        for np_ in self.procs.values():
            if np_.done:
                continue
            if np_.proc is None:
                if now >= np_.next_start:
                    self._start(np_)
                continue
            code = np_.proc.poll()
            if code is None:
                continue
            kill_group(np_.proc)   # whatever the node started in its group goes with it
            if np_.reader is not None:
                np_.reader.join(timeout=1.0)
            np_.last_exit = code
            np_.proc = None
            policy = np_.rn.decl.restart
            failed = code != 0
            if failed:
                np_.failures += 1
                self.echo(f"[launcher] node {np_.rn.id!r} exited with status {code}"
                          + (f" (signal {-code})" if code < 0 else ""))
            else:
                self.echo(f"[launcher] node {np_.rn.id!r} finished")
            again = policy.policy == "always" or (policy.policy == "on-failure" and failed)
            if again and np_.restarts < policy.max_restarts:
                backoff = min(MAX_BACKOFF_S, policy.backoff_s * (2 ** np_.restarts))
                np_.restarts += 1
                np_.next_start = now + backoff
                self.echo(f"[launcher] restarting {np_.rn.id!r} in {backoff:.1f} s "
                          f"(restart {np_.restarts} of {policy.max_restarts})")
            else:
                if again:
                    self.echo(f"[launcher] node {np_.rn.id!r} reached max_restarts={policy.max_restarts}; "
                              "not restarting")
                np_.done = True

    def _open_hub(self) -> None:
        overrides = dict(self.zenoh_section["overrides"])
        if self.host is None:
            cfg = bus.config(listen=[self.hub_endpoint], overrides=overrides)
        else:
            # One graph across hosts: this host's hub is a router (peers do not relay for each other)
            # listening on loopback for its own nodes and on the host's endpoint for the other hubs,
            # which it connects to. A short lease notices a cut link in about lease_ms.
            mine = self.g.hosts[self.host]["endpoint"]
            others = [h["endpoint"] for name, h in self.g.hosts.items() if name != self.host]
            overrides.setdefault("transport/link/tx/lease", bus.HOST_LEASE_MS)
            overrides.setdefault("transport/link/tx/keep_alive", 4)
            overrides.update(security.hub_overrides(self.g, self.host))
            cfg = bus.config(listen=[self.hub_endpoint, mine], connect=others, mode="router", overrides=overrides)
        self.hub = zenoh.open(cfg)
        self._watch_liveliness()
        info = {"graph": self.g.name, "namespace": self.g.namespace, "endpoint": self.hub_endpoint,
                "pid": os.getpid(), "source": self.g.source, "nodes": list(self.procs), "host": self.host}
        # Atomically: a reader (laundry monitor --run, tests) never sees a half-written file.
        tmp = self.run_dir / "bus.json.tmp"
        tmp.write_text(json.dumps(info, indent=2))
        os.replace(tmp, self.run_dir / "bus.json")
        latest = self.run_dir.parent / "latest"
        try:
            if latest.is_symlink() or latest.exists():
                latest.unlink()
            latest.symlink_to(self.run_dir.name)
        except OSError:
            pass

    def _watch_liveliness(self) -> None:
        """Say when a node of another host appears or disappears (a cut link shows here)."""
        if self.host is None:
            return
        mine = set(self.procs)

        def on_token(sample):
            node = str(sample.key_expr).rsplit("/", 1)[-1]
            if node in mine:
                return
            if sample.kind == zenoh.SampleKind.DELETE:
                self.echo(f"[launcher] lost node {node!r} of another host (link cut or node stopped)")
            else:
                self.echo(f"[launcher] node {node!r} of another host is live")

        self._live_sub = self.hub.liveliness().declare_subscriber(f"{self.g.namespace}/_live/*", on_token,
                                                                  history=True)

    def request_stop(self, *_args) -> None:
        self.stop_event.set()

    def run(self, duration_s: float | None = None, install_signals: bool = True) -> int:
        if install_signals:
            signal.signal(signal.SIGINT, self.request_stop)
            signal.signal(signal.SIGTERM, self.request_stop)
        self._open_hub()
        self.echo(f"[launcher] graph {self.g.name!r}: {len(self.procs)} nodes, bus {self.hub_endpoint}, "
                  f"run dir {self.run_dir}")
        for x in self.extras:
            self._start_extra(x)
        t_end = time.monotonic() + duration_s if duration_s else None
        try:
            while not self.stop_event.is_set():
                self._supervise_once()
                if all(p.done for p in self.procs.values()):
                    break
                if t_end is not None and time.monotonic() >= t_end:
                    break
                self.stop_event.wait(0.05)
        finally:
            self.shutdown()
        failed = [n for n, p in self.procs.items() if p.failures] + self.extra_failed
        summary = ", ".join(f"{n}: {p.restarts} restarts, {p.failures} failures" for n, p in self.procs.items())
        self.echo(f"[launcher] stopped; {summary}")
        if failed:
            self.echo(f"[launcher] failed nodes: {', '.join(failed)}")
        return 1 if failed else 0

    def stop_waves(self) -> list[list[NodeProc]]:
        """The nodes in stopping order: sources first, then each node once everything feeding it has
        stopped (nodes in a cycle, such as controller <-> driver, stop together). Each node drains its
        queue before it exits, so what was sent before the stop still reaches the end of the graph."""
        producers: dict[str, set[str]] = {}
        by_key = {p.key: rn.id for rn in self.g.resolved.values() for p, _ in rn.outputs.values()}
        for n, np_ in self.procs.items():
            producers[n] = {by_key[p.key] for p, _ in np_.rn.inputs.values() if by_key.get(p.key) in self.procs} - {n}
        left, waves = set(self.procs), []
        while left:
            wave = {n for n in left if not (producers[n] & left)} or set(left)   # a cycle: all of it
            waves.append([self.procs[n] for n in sorted(wave)])
            left -= wave
        return waves

    def shutdown(self) -> None:
        deadline = time.monotonic() + self.stop_timeout_s
        for wave in self.stop_waves():
            live = [p for p in wave if p.proc is not None and p.proc.poll() is None]
            for p in live:
                try:
                    p.proc.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
            for p in live:
                try:
                    p.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    self.echo(f"[launcher] node {p.rn.id!r} did not stop in {self.stop_timeout_s:.0f} s; SIGKILL")
                    kill_group(p.proc)
                    p.proc.wait()
        for p in self.procs.values():
            if p.proc is not None:
                code = p.proc.poll()
                kill_group(p.proc)
                # A node that exited on its own with an error during shutdown still counts as failed.
                if code not in (0, None, -signal.SIGKILL, -signal.SIGTERM):
                    p.failures += 1
                if p.reader is not None:
                    p.reader.join(timeout=1.0)
                p.proc = None
            if p.log_file is not None:
                p.log_file.close()
                p.log_file = None
        self._stop_extras()
        if self.hub is not None:
            try:
                self.hub.close()
            except Exception:
                pass
            self.hub = None
