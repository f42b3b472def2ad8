"""Run a graph from a program: ``laundry run`` in a child process, attached to over Zenoh.

    from pipeline.session import GraphSession

    with GraphSession("pipeline.yaml", sets=["camera.seed=3"]) as run:
        with run.tap("laundry/camera/grasp_outcome", "laundry_msgs/msg/Status") as outcome:
            key, msg, attachment = outcome.next(timeout=60)

- The graph file and the run directory are made absolute once, here, against the caller's working
  directory; the launcher and its nodes run in ``cwd`` (default: the caller's), so a relative path in
  the graph's params means what it means to ``laundry run`` started from there.
- The session is ready when the launcher has written ``<run dir>/bus.json`` (its Zenoh hub is up);
  ``tap`` subscribes to any key of the graph through that hub.
- No process of the graph outlives the session: the launcher gets SIGKILL when its parent dies
  (``PR_SET_PDEATHSIG``), and so does each node when the launcher dies; ``close()`` (also on any
  exception, Ctrl-C included, and at the end of a ``with``) stops the launcher with SIGINT, which stops
  the nodes in order, and SIGKILLs the launcher's process group after ``stop_timeout_s``. A failed
  start (the launcher exits, or no ``bus.json`` in ``start_timeout_s``) closes before it raises.
- The launcher's output (its own lines and every node's, prefixed with the node id) is kept in
  ``lines`` and written to ``<run dir>/launcher.log``.

Start the session from a thread that outlives it (the main thread): Linux sends the death signal when
the thread that started the child exits.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable

import zenoh

from . import bus, msgs
from .launcher import die_with_parent, kill_group, utc_stamp

START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 15.0


def wait_for(cond: Callable[[], Any], timeout: float = 20.0, interval: float = 0.05, what: str = "condition"):
    """Poll ``cond`` until it returns something true (returned) or ``timeout`` seconds pass (TimeoutError)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(interval)
    raise TimeoutError(f"timed out after {timeout} s waiting for {what}")


class Tap:
    """A subscriber that decodes the messages of one key (expression) into a queue of
    ``(key, message, attachment)``; ``typename`` None keeps the raw bytes."""

    def __init__(self, session: zenoh.Session, key: str, typename: str | None):
        self.q: queue.Queue = queue.Queue()
        self.typename = typename
        self.sub = session.declare_subscriber(key, self._cb)

    def _cb(self, sample):
        data = sample.payload.to_bytes()
        msg = msgs.decode(data, self.typename) if self.typename else data
        self.q.put((str(sample.key_expr), msg, bus.parse_attachment(sample.attachment)))

    def next(self, timeout: float = 10.0):
        """The next message (queue.Empty after ``timeout`` seconds)."""
        return self.q.get(timeout=timeout)

    def drain(self) -> list:
        """Every message received and not yet taken."""
        out = []
        while True:
            try:
                out.append(self.q.get_nowait())
            except queue.Empty:
                return out

    def close(self):
        self.sub.undeclare()

    def __enter__(self):
        return self

    def __exit__(self, *a):
        self.close()


class GraphSession:
    """``laundry run GRAPH --run-dir RUN_DIR [--set ...] [args]`` in a child process (see the module)."""

    def __init__(self, graph: str | Path, run_dir: str | Path | None = None, sets: Iterable[str] = (),
                 args: Iterable[str] = (), env: dict[str, str] | None = None, cwd: str | Path | None = None,
                 start_timeout_s: float = START_TIMEOUT_S, stop_timeout_s: float = STOP_TIMEOUT_S,
                 echo: Callable[[str], None] | None = None):
        self.cwd = Path(cwd).resolve() if cwd is not None else Path.cwd()
        self.graph_path = Path(graph).resolve()
        if not self.graph_path.is_file():
            raise FileNotFoundError(f"graph {graph}: no such file ({self.graph_path})")
        self.run_dir = (Path(run_dir).resolve() if run_dir is not None
                        else Path.cwd() / "runs" / f"{self.graph_path.stem}-{utc_stamp()}")
        self.args = [a for s in sets for a in ("--set", s)] + list(args)
        if "--rerun" not in self.args:
            self.args += ["--rerun", "off"]          # a program opts in to the viewer
        self.env = dict(os.environ, **(env or {}))
        self.start_timeout_s = start_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.echo = echo
        self.proc: subprocess.Popen | None = None
        self.lines: list[str] = []
        self._log = None
        self._reader: threading.Thread | None = None
        self._session: zenoh.Session | None = None

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> "GraphSession":
        """Start the launcher and wait for its hub (``bus.json``); on any failure, close and raise."""
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self._log = open(self.run_dir / "launcher.log", "a", buffering=1)
            cmd = [sys.executable, "-m", "pipeline", "run", str(self.graph_path), "--run-dir", str(self.run_dir),
                   *self.args]
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                         text=True, errors="replace", cwd=self.cwd, env=self.env,
                                         start_new_session=True, preexec_fn=die_with_parent(new_session=True))
            self._reader = threading.Thread(target=self._pump, daemon=True)
            self._reader.start()
            bus_json = self.run_dir / "bus.json"
            try:
                wait_for(lambda: bus_json.exists() or self.proc.poll() is not None, self.start_timeout_s,
                         what=f"{bus_json} (the launcher's hub)")
            except TimeoutError as exc:
                raise TimeoutError(f"{exc}; launcher output:\n{self.tail()}") from None
            if self.proc.poll() is not None:
                self._reader.join(timeout=2.0)
                raise RuntimeError(f"laundry run {self.graph_path} exited early (status {self.proc.returncode}):\n"
                                   + self.tail())
        except BaseException:
            self.close()
            raise
        return self

    def _pump(self):
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            if self._log is not None and not self._log.closed:
                self._log.write(line + "\n")
            if self.echo is not None:
                self.echo(line)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout: float | None = None) -> int:
        """Ask the launcher to stop (``sig``), wait up to ``timeout`` (default ``stop_timeout_s``), then
        SIGKILL its process group (its nodes die with it) and raise TimeoutExpired. Returns the exit status."""
        timeout = self.stop_timeout_s if timeout is None else timeout
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(sig)
            try:
                return self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                kill_group(self.proc)
                self.proc.wait()
                raise
        except KeyboardInterrupt:      # a second Ctrl-C while stopping: stop now
            kill_group(self.proc)
            self.proc.wait()
            raise
        finally:
            kill_group(self.proc)      # anything left in the launcher's group

    def close(self) -> None:
        """Close the Zenoh session and stop the graph (idempotent)."""
        try:
            if self._session is not None:
                try:
                    self._session.close()
                except Exception:
                    pass
                self._session = None
        finally:
            try:
                if self.proc is not None and self.proc.returncode is None:
                    try:
                        self.stop()
                    except subprocess.TimeoutExpired:
                        pass
            finally:
                if self._reader is not None:
                    self._reader.join(timeout=2.0)
                if self._log is not None:
                    self._log.close()

    def __enter__(self) -> "GraphSession":
        return self.start()

    def __exit__(self, *a) -> None:
        self.close()

    # --- attaching ---------------------------------------------------------------------------
    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def tail(self, n: int = 30) -> str:
        return "\n".join(self.lines[-n:])

    @property
    def bus_info(self) -> dict:
        return json.loads((self.run_dir / "bus.json").read_text())

    def session(self) -> zenoh.Session:
        """A Zenoh session connected to the graph's hub (opened once)."""
        if self._session is None:
            cfg = bus.config(connect=[self.bus_info["endpoint"]], listen=["tcp/127.0.0.1:0"])
            self._session = zenoh.open(cfg)
        return self._session

    def tap(self, key: str, typename: str | None = None) -> Tap:
        return Tap(self.session(), key, typename)

    def wait_output(self, text: str, timeout: float = 20.0):
        """Wait until ``text`` appears in the launcher's output."""
        return wait_for(lambda: text in self.output, timeout, what=f"{text!r} in launcher output:\n{self.output}")
