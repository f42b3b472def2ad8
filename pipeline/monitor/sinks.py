"""Where the monitor's recording stream goes: the Rerun sink of each mode, and the viewer / server
child it starts.

Modes (``--mode``): ``spawn`` (start a native viewer and stream to it), ``connect URL`` (stream to a
viewer or server at URL), ``serve`` (run ``rerun --serve-grpc --bind 127.0.0.1`` as a child on
``--arg`` port, default 9876, and stream to it; viewers attach with ``rerun --connect
rerun+http://127.0.0.1:PORT/proxy``), ``save PATH`` (write an .rrd). Used by the monitor process and
by ``laundry view``.
"""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import rerun as rr

from .governor import normal_priority

MODES = ("spawn", "connect", "serve", "save")
DEFAULT_SERVE_PORT = 9876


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
