"""``laundry run GRAPH --rerun MODE [ARG]``: the monitor as an extra process of the run."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from ..launcher import ExtraProc
from .blueprint import stages_of_graph
from .datapath import MonitorParams
from .sinks import MODES


def default_mode(run_dir: Path | None = None, record_path: Path | None = None) -> tuple[str, str | None]:
    """``("spawn", None)`` where a display exists (DISPLAY / WAYLAND_DISPLAY set), else
    ``("save", PATH)`` with PATH beside the recording (same name, ``.rrd``) or in the run directory."""
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return "spawn", None
    if record_path is not None:
        return "save", str(Path(record_path).with_suffix(".rrd"))
    return "save", str(Path(run_dir or ".") / "monitor.rrd")


def monitor_argv(namespace: str, mode: str, arg: str | None, stages_file: Path | None, params: MonitorParams,
                 ready_file: Path | None = None, report_file: Path | None = None,
                 connect: str | None = None) -> list[str]:
    argv = [sys.executable, "-m", "pipeline.monitor.monitor", "--namespace", namespace, "--mode", mode]
    if arg:
        argv += ["--arg", arg]
    if connect:
        argv += ["--connect", connect]
    if stages_file is not None:
        argv += ["--stages", str(stages_file)]
    p = {"max_rate_hz": params.max_rate_hz, "robot_urdf": params.robot_urdf,
         "depth_key_words": list(params.depth_key_words), "world_frame": params.world_frame,
         "exclude": list(params.exclude)}
    argv += ["--params", json.dumps(p)]
    if ready_file is not None:
        argv += ["--ready-file", str(ready_file)]
    if report_file is not None:
        argv += ["--report", str(report_file)]
    return argv


def monitor_extra(g, mode: str, arg: str | None, run_dir: Path) -> ExtraProc | None:
    """The monitor process for a run of graph ``g`` (``mode`` one of spawn, connect, serve, save, off).
    Settings come from the graph's top-level ``rerun:`` mapping (see ``MonitorParams``)."""
    if mode == "off":
        return None
    if mode not in MODES:
        raise SystemExit(f"laundry run: --rerun {mode!r}: mode must be one of {', '.join(MODES)}, off")
    try:
        params = MonitorParams.from_mapping(g.rerun)
    except (TypeError, ValueError) as exc:
        raise SystemExit(f"{g.source}: 'rerun' section: {exc}") from None
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if mode == "save" and not arg:
        arg = str(run_dir / "monitor.rrd")
    if mode == "save":
        arg = str(Path(arg).resolve())
    stages_file = run_dir / "monitor-stages.json"
    stages_file.write_text(json.dumps([s.to_json() for s in stages_of_graph(g)], indent=1))
    ready = run_dir / "monitor.ready"
    if ready.exists():
        ready.unlink()
    argv = monitor_argv(g.namespace, mode, arg, stages_file, params, ready_file=ready,
                        report_file=run_dir / "monitor-report.json")
    return ExtraProc("monitor", argv, ready_file=ready, ready_timeout_s=30.0, stop_timeout_s=15.0)
