"""Printing a graph: plain text for the terminal, Mermaid for documentation."""

from __future__ import annotations

from .graph import Graph


def _edges(g: Graph):
    outs = {}
    for rn in g.resolved.values():
        for oname, (port, _) in rn.outputs.items():
            outs[port.key] = (rn.id, oname)
    for rn in g.resolved.values():
        for iname, (port, _) in rn.inputs.items():
            yield outs.get(port.key), port, rn.id, iname


def text(g: Graph) -> str:
    lines = [f"graph {g.name!r} (namespace {g.namespace!r}, {len(g.nodes)} nodes)"]
    for rn in g.resolved.values():
        lines.append(f"  {rn.id}  [{rn.decl.operator}]  restart={rn.decl.restart.policy}")
        for iname, (port, spec) in rn.inputs.items():
            lines.append(f"    <- {iname}: {port.key}  ({port.type}, queue {spec.queue} {spec.policy})")
        for oname, (port, _) in rn.outputs.items():
            lines.append(f"    -> {oname}: {port.key}  ({port.type})")
        for k, v in rn.params.items():
            lines.append(f"    {k} = {v!r}")
    return "\n".join(lines)


def mermaid(g: Graph) -> str:
    lines = ["flowchart LR"]
    for rn in g.resolved.values():
        lines.append(f'  {rn.id.replace("-", "_")}["{rn.id}<br/><small>{rn.decl.operator}</small>"]')
    for src, port, dst, iname in _edges(g):
        label = port.key.split("/")[-1] if src else port.key
        if src:
            lines.append(f'  {src[0].replace("-", "_")} -- "{label}" --> {dst.replace("-", "_")}')
        else:
            ext = "ext_" + port.key.replace("/", "_").replace("-", "_")
            lines.append(f'  {ext}(["{port.key}"]) --> {dst.replace("-", "_")}')
    return "\n".join(lines)
