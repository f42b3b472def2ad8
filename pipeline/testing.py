"""Helpers for tests that run real graphs: real processes, real Zenoh on loopback.

    with RunningGraph(tmp_path, GRAPH_YAML) as run:
        run.wait_for(lambda: sink_file.exists())
        with run.tap("laundry/scale/y", "std_msgs/msg/Float64") as tap:
            msg = tap.next(timeout=5)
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
from typing import Any, Callable

import zenoh

from . import bus, msgs


def wait_for(cond: Callable[[], Any], timeout: float = 20.0, interval: float = 0.05, what: str = "condition"):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(interval)
    raise TimeoutError(f"timed out after {timeout} s waiting for {what}")


class Tap:
    """A subscriber that decodes messages of one key into a queue."""

    def __init__(self, session: zenoh.Session, key: str, typename: str | None):
        self.q: queue.Queue = queue.Queue()
        self.typename = typename
        self.sub = session.declare_subscriber(key, self._cb)

    def _cb(self, sample):
        data = sample.payload.to_bytes()
        msg = msgs.decode(data, self.typename) if self.typename else data
        self.q.put((str(sample.key_expr), msg, bus.parse_attachment(sample.attachment)))

    def next(self, timeout: float = 10.0):
        return self.q.get(timeout=timeout)

    def drain(self) -> list:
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


class RunningGraph:
    """``laundry run`` of a graph in a subprocess, with its run directory under ``tmp_path``."""

    def __init__(self, tmp_path: Path, graph_yaml: str | Path, args: list[str] = (), env: dict | None = None):
        self.tmp_path = Path(tmp_path)
        if isinstance(graph_yaml, Path):
            self.graph_path = graph_yaml
        else:
            self.graph_path = self.tmp_path / "graph.yaml"
            self.graph_path.write_text(graph_yaml)
        self.run_dir = self.tmp_path / "run"
        self.args = list(args)
        self.env = dict(os.environ, **(env or {}))
        self.proc: subprocess.Popen | None = None
        self.lines: list[str] = []
        self._session: zenoh.Session | None = None

    def start(self):
        cmd = [sys.executable, "-m", "pipeline", "run", str(self.graph_path), "--run-dir", str(self.run_dir)] + self.args
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     cwd=self.tmp_path, env=self.env, start_new_session=True)
        threading.Thread(target=self._pump, daemon=True).start()
        wait_for(lambda: (self.run_dir / "bus.json").exists() or self.proc.poll() is not None, 30, what="bus.json")
        if self.proc.poll() is not None:
            time.sleep(0.2)
            raise RuntimeError("laundry run exited early:\n" + self.output)
        return self

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    @property
    def bus_info(self) -> dict:
        return json.loads((self.run_dir / "bus.json").read_text())

    def session(self) -> zenoh.Session:
        if self._session is None:
            cfg = bus.config(connect=[self.bus_info["endpoint"]], listen=["tcp/127.0.0.1:0"])
            self._session = zenoh.open(cfg)
        return self._session

    def tap(self, key: str, typename: str | None = None) -> Tap:
        return Tap(self.session(), key, typename)

    def wait_output(self, text: str, timeout: float = 20.0):
        return wait_for(lambda: text in self.output, timeout, what=f"{text!r} in launcher output:\n{self.output}")

    def stop(self, sig=signal.SIGINT, timeout: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            raise

    def close(self):
        if self._session is not None:
            self._session.close()
            self._session = None
        if self.proc is not None and self.proc.poll() is None:
            try:
                self.stop()
            except subprocess.TimeoutExpired:
                pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *a):
        self.close()


def node_pids(run: RunningGraph, node_id: str, timeout: float = 20.0) -> int:
    """The pid a node reported in its 'running (pid N' start-up line (the latest one)."""
    def find():
        for line in reversed(run.lines):
            if line.startswith(f"[{node_id}] ") and "running (pid " in line:
                return int(line.split("running (pid ")[1].split(",")[0].rstrip(")"))
        return None
    return wait_for(find, timeout, what=f"node {node_id} start-up line")
