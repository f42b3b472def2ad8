"""The viewer layout derived from the graph: one column per stage, stages left to right in
topological order of the graph's nodes (sources first), so a newcomer reads the data flow.

Each stage column holds the view its outputs call for:
- a 3D view (origin ``/<ns>``, i.e. the world) when the stage publishes clouds, poses, markers, TF or
  camera info; it also shows the stage's spatial and image inputs (the hems view draws its grasps
  over the depth it used) and the TF frames;
- a 2D view per image output (depth, score maps, masks);
- a time-series view for joint states, controller errors and other scalars;
- and, for a stage that publishes nothing visual (a sink), its own health (input rates, drops).
Below the stages: health of every node, node logs, and the monitor's own skip counts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import rerun.blueprint as rrb

from .. import bus
from ..bus import FRAMEWORK_CHUNKS

from .mapping import IMAGE, JOINTS, MONITOR_CHUNK, SERIES_TYPES, SPATIAL_TYPES, TEXT_TYPES, entity


@dataclass
class Stage:
    """One node as the monitor sees it: ``{key: type}`` of what it reads and publishes."""

    node: str
    inputs: dict[str, str] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"node": self.node, "inputs": self.inputs, "outputs": self.outputs}

    @classmethod
    def from_json(cls, d: dict) -> "Stage":
        return cls(d["node"], dict(d.get("inputs", {})), dict(d.get("outputs", {})))


def topological(stages: list[Stage]) -> list[Stage]:
    """Kahn's order over producer -> consumer edges (via keys); ties keep declaration order; nodes
    on a cycle follow in declaration order."""
    producer = {k: s.node for s in stages for k in s.outputs}
    deps = {s.node: {producer[k] for k in s.inputs if k in producer and producer[k] != s.node} for s in stages}
    order, done = [], set()
    remaining = list(stages)
    while remaining:
        ready = [s for s in remaining if deps[s.node] <= done]
        if not ready:
            ready = [remaining[0]]   # a cycle: break it at the first declared node
        s = ready[0]
        order.append(s)
        done.add(s.node)
        remaining.remove(s)
    return order


def stages_of_graph(g) -> list[Stage]:
    """Stages of a resolved ``pipeline.graph.Graph``, in topological order."""
    out = []
    for rn in g.resolved.values():
        out.append(Stage(rn.id, {p.key: p.type for p, _ in rn.inputs.values()},
                         {p.key: p.type for p, _ in rn.outputs.values()}))
    return topological(out)


def stages_of_keys(keys: dict[str, str], namespace: str) -> list[Stage]:
    """Stages guessed from ``{key: type}`` alone (a recording with no graph): the node is the key's
    part after the namespace; order is first appearance (recordings list channels as they start)."""
    stages: dict[str, Stage] = {}
    prefix = namespace + "/"
    for key, typename in keys.items():
        if not key.startswith(prefix):
            continue
        rest = key[len(prefix):]
        if rest.split("/", 1)[0] in FRAMEWORK_CHUNKS + (MONITOR_CHUNK,) or rest.startswith("@"):
            continue
        node = rest.split("/", 1)[0] if "/" in rest else rest
        stages.setdefault(node, Stage(node)).outputs[key] = typename
    return list(stages.values())


def stage_views(s: Stage, namespace: str, robot: bool = False) -> rrb.Container | rrb.View:
    """The views of one stage (see the module docstring); ``robot``: joint states are drawn as links."""
    outs = s.outputs
    spatial = [k for k, t in outs.items() if t in SPATIAL_TYPES or (robot and t == JOINTS)]
    images = [k for k, t in outs.items() if t == IMAGE]
    series = [k for k, t in outs.items() if t in SERIES_TYPES]
    texts = [k for k, t in outs.items() if t in TEXT_TYPES]
    views: list = []
    if spatial:
        shown = spatial + images + [k for k, t in s.inputs.items() if t in SPATIAL_TYPES + (IMAGE,)]
        contents = [f"+ {entity(k)}/**" for k in dict.fromkeys(shown)] + [f"+ {entity(namespace)}/tf/**"]
        views.append(rrb.Spatial3DView(name=f"{s.node} (3D)", origin=entity(namespace), contents=contents))
    for k in images:
        views.append(rrb.Spatial2DView(name=k[len(namespace) + 1:], origin=entity(k)))
    if series:
        views.append(rrb.TimeSeriesView(name=f"{s.node} (series)", origin=entity(namespace),
                                        contents=[f"+ {entity(k)}/**" for k in series]))
    if texts:
        views.append(rrb.TextLogView(name=f"{s.node} (text)", origin=entity(namespace),
                                     contents=[f"+ {entity(k)}/**" for k in texts]))
    if not views:
        views.append(rrb.TimeSeriesView(name=f"{s.node} (health)", origin=entity(bus.health_key(namespace, s.node))))
    return views[0] if len(views) == 1 else rrb.Vertical(*views, name=s.node)


def build(stages: list[Stage], namespace: str = "laundry", robot: bool = False) -> rrb.Blueprint:
    ns = entity(namespace)
    health, logs = bus.health_key(namespace, "").rstrip("/"), bus.log_key(namespace, "").rstrip("/")
    flow = rrb.Horizontal(*[stage_views(s, namespace, robot) for s in stages], name="data flow") if stages else None
    bottom = rrb.Horizontal(
        rrb.TimeSeriesView(name="health", origin=entity(health)),
        rrb.TextLogView(name="logs", origin=ns, contents=[f"+ {entity(logs)}/**", f"+ {entity(health)}/**"]),
        rrb.TimeSeriesView(name="monitor skipped", origin=entity(f"{namespace}/{MONITOR_CHUNK}")),
        name="health and logs")
    root = rrb.Vertical(flow, bottom, row_shares=[3, 1]) if flow is not None else bottom
    # Follow the newest data: live, the views show the graph now; a saved .rrd opens at its end.
    return rrb.Blueprint(root, rrb.TimePanel(timeline="stamp", play_state="following"), collapse_panels=False)


def layout_summary(stages: list[Stage], namespace: str = "laundry") -> list[tuple[str, list[str]]]:
    """(stage, [view kinds]) in column order: what ``build`` lays out, for tests and logs."""
    out = []
    for s in stages:
        v = stage_views(s, namespace)
        views = v.contents if isinstance(v, rrb.Container) else [v]
        out.append((s.node, [type(x).__name__ for x in views]))
    return out
