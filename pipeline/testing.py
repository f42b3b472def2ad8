"""Helpers for tests that run real graphs: real processes, real Zenoh on loopback.

    with RunningGraph(tmp_path, GRAPH_YAML) as run:
        run.wait_for(lambda: sink_file.exists())
        with run.tap("laundry/scale/y", "std_msgs/msg/Float64") as tap:
            msg = tap.next(timeout=5)
"""

from __future__ import annotations

from pathlib import Path

from .session import GraphSession, Tap, wait_for

__all__ = ["RunningGraph", "Tap", "wait_for", "node_pids"]


class RunningGraph(GraphSession):
    """A ``GraphSession`` laid out for a test: the graph (a path, or YAML text written to
    ``tmp_path/graph.yaml``) runs with its run directory ``tmp_path/run`` and ``tmp_path`` as its
    working directory."""

    def __init__(self, tmp_path: Path, graph_yaml: str | Path, args: list[str] = (), env: dict | None = None,
                 **kw):
        self.tmp_path = Path(tmp_path)
        if isinstance(graph_yaml, Path):
            graph_path = graph_yaml
        else:
            graph_path = self.tmp_path / "graph.yaml"
            graph_path.write_text(graph_yaml)
        super().__init__(graph_path, run_dir=self.tmp_path / "run", args=args, env=env, cwd=self.tmp_path,
                         start_timeout_s=kw.pop("start_timeout_s", 30.0), **kw)


def node_pids(run: RunningGraph, node_id: str, timeout: float = 20.0) -> int:
    """The pid a node reported in its 'running (pid N' start-up line (the latest one)."""
    def find():
        for line in reversed(run.lines):
            if line.startswith(f"[{node_id}] ") and "running (pid " in line:
                return int(line.split("running (pid ")[1].split(",")[0].rstrip(")"))
        return None
    return wait_for(find, timeout, what=f"node {node_id} start-up line")
