"""Launcher extras of this package: the recorder of ``laundry run --record`` / a graph's ``record:``
section, and the replayer of ``laundry replay --graph``."""

from __future__ import annotations

import sys
from pathlib import Path

from ..launcher import ExtraProc, utc_stamp
from .defaults import COMPRESSION_NAMES as COMPRESSIONS, DEFAULT_COMPRESSION

RECORD_FIELDS = {"path", "include", "exclude", "compression", "split_size_mb", "split_duration_s"}


def record_options(g) -> dict:
    """The graph's ``record:`` section, checked (``SystemExit`` with a clear message otherwise)."""
    rec = g.record if isinstance(g.record, dict) else {}
    if g.record is not None and not isinstance(g.record, (dict, bool)):
        raise SystemExit(f"error: {g.source}: 'record' must be a mapping ({', '.join(sorted(RECORD_FIELDS))})")
    unknown = set(rec) - RECORD_FIELDS
    if unknown:
        raise SystemExit(f"error: {g.source}: unknown field(s) in 'record': {', '.join(sorted(unknown))} "
                         f"(known: {', '.join(sorted(RECORD_FIELDS))})")
    comp = rec.get("compression", DEFAULT_COMPRESSION)
    if comp not in COMPRESSIONS:
        raise SystemExit(f"error: {g.source}: record.compression must be one of {', '.join(COMPRESSIONS)}")
    for k in ("include", "exclude"):
        v = rec.get(k, [])
        if isinstance(v, str):
            rec[k] = [v]
        elif not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise SystemExit(f"error: {g.source}: record.{k} must be a list of regexes")
    return rec


def default_path(g) -> Path:
    return Path("recordings") / f"{g.name}-{utc_stamp()}.mcap"


def recorder_argv(g, out: Path, run_dir: Path, ready: Path | None, rec: dict) -> list[str]:
    graph_copy = Path(run_dir) / "graph.yaml"
    graph_copy.write_text(g.text)
    argv = [sys.executable, "-m", "pipeline.recording.recorder", "--out", str(out),
            "--compression", rec.get("compression", DEFAULT_COMPRESSION), "--graph-file", str(graph_copy),
            "--graph-source", str(g.source),
            "--count-leading-gaps"]
    if ready is not None:
        argv += ["--ready-file", str(ready)]
    for r in rec.get("include", []):
        argv += ["--include", r]
    for r in rec.get("exclude", []):
        argv += ["--exclude", r]
    if rec.get("split_size_mb"):
        argv += ["--split-size-mb", str(float(rec["split_size_mb"]))]
    if rec.get("split_duration_s"):
        argv += ["--split-duration-s", str(float(rec["split_duration_s"]))]
    return argv


def recorder_extra(g, path: Path | None, run_dir: Path) -> ExtraProc:
    """The recorder process for a run: started before the nodes, stopped after them."""
    rec = record_options(g)
    out = Path(path) if path else Path(rec["path"]) if rec.get("path") else default_path(g)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ready = run_dir / "recorder.ready"
    if ready.exists():
        ready.unlink()
    return ExtraProc("recorder", recorder_argv(g, out, run_dir, ready, rec), ready_file=ready,
                     ready_timeout_s=30.0, stop_timeout_s=60.0)
