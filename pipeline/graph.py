"""The graph file: schema, loading with YAML line numbers, and validation.

A graph (``pipeline.yaml``)::

    name: demo
    namespace: laundry            # default
    zenoh: {}                     # overrides passed through to every Zenoh config (json5 paths)
    record: {path: ..., include: [...], exclude: [...], compression: lz4}   # see pipeline.record
    nodes:
      - id: camera
        operator: operators.camera:Camera
        params: {rate_hz: 5}
        restart: on-failure        # never | on-failure | always, or {policy, max_restarts, backoff_s}
      - id: wrinkles
        operator: operators.wrinkles.node:WrinkleGrasps
        inputs: {depth: camera/depth, camera_info: camera/camera_info}

Inputs name a source as ``<node id>/<output>`` or as an absolute key ``/<key>``.
Every problem found is reported with the file, line, node and field it concerns.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .node import Input, Output, OperatorSpec, load_operator

TOP_FIELDS = {"name", "namespace", "zenoh", "nodes", "record", "rerun", "hosts", "security"}
NODE_FIELDS = {"id", "operator", "inputs", "outputs", "params", "restart", "host", "doc"}
RESTART_POLICIES = ("never", "on-failure", "always")
ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")   # not "_...": those are the framework's keys


class GraphError(Exception):
    """One or more problems in a graph file; ``problems`` lists them, each already located."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


@dataclass
class Restart:
    policy: str = "on-failure"
    max_restarts: int = 5
    backoff_s: float = 0.5


@dataclass
class NodeDecl:
    id: str
    operator: str
    inputs: dict[str, str] = field(default_factory=dict)   # local input -> source as written
    outputs: list[str] | None = None
    params: dict[str, Any] = field(default_factory=dict)
    restart: Restart = field(default_factory=Restart)
    host: str | None = None
    line: int = 0


@dataclass
class Port:
    key: str
    type: str


@dataclass
class ResolvedNode:
    """A node with its operator imported, params checked, and ports bound to Zenoh keys."""

    decl: NodeDecl
    spec: OperatorSpec
    params: dict[str, Any]
    inputs: dict[str, tuple[Port, Input]]
    outputs: dict[str, tuple[Port, Output]]

    @property
    def id(self) -> str:
        return self.decl.id


@dataclass
class Graph:
    name: str
    namespace: str
    nodes: list[NodeDecl]
    zenoh: dict[str, Any] = field(default_factory=dict)
    record: dict[str, Any] | None = None
    rerun: dict[str, Any] | None = None
    hosts: dict[str, Any] = field(default_factory=dict)
    security: dict[str, Any] = field(default_factory=dict)
    source: str = "<graph>"
    text: str = ""
    resolved: dict[str, ResolvedNode] = field(default_factory=dict)

    def node(self, node_id: str) -> NodeDecl:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    def key(self, *parts: str) -> str:
        return "/".join((self.namespace,) + parts)

    def output_keys(self) -> dict[str, tuple[str, str]]:
        """{key: (node id, type)} of every output of the resolved graph."""
        out = {}
        for rn in self.resolved.values():
            for port, _ in rn.outputs.values():
                out[port.key] = (rn.id, port.type)
        return out


# --- loading with line numbers -------------------------------------------------------------------


class _Located:
    """Maps a path of keys/indices in the YAML document to its 1-based line."""

    def __init__(self):
        self.lines: dict[tuple, int] = {}

    def line(self, *path) -> int:
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return self.lines.get((), 1)


def _to_python(node: yaml.Node, path: tuple, loc: _Located, problems: list[str], source: str) -> Any:
    loc.lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        out: dict = {}
        for knode, vnode in node.value:
            key = _scalar(knode)
            if key in out:
                problems.append(f"{source}:{knode.start_mark.line + 1}: duplicate key {key!r}")
            loc.lines[path + (key,)] = knode.start_mark.line + 1
            out[key] = _to_python(vnode, path + (key,), loc, problems, source)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_to_python(v, path + (i,), loc, problems, source) for i, v in enumerate(node.value)]
    return _scalar(node)


def _scalar(node: yaml.Node) -> Any:
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_object(node, deep=True)
    finally:
        loader.dispose()


def load(path: str | Path, overrides: list[str] | None = None) -> Graph:
    """Read and validate a graph file; raises GraphError listing every problem found."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise GraphError([f"{path}: cannot read graph file: {exc.strerror}"]) from None
    return loads(text, str(path), overrides)


def loads(text: str, source: str = "<graph>", overrides: list[str] | None = None) -> Graph:
    problems: list[str] = []
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{source}:{mark.line + 1}" if mark else source
        raise GraphError([f"{where}: YAML syntax error: {getattr(exc, 'problem', exc)}"]) from None
    loc = _Located()
    doc = _to_python(root, (), loc, problems, source) if root is not None else None
    if not isinstance(doc, dict):
        raise GraphError([f"{source}:1: a graph file is a mapping with at least 'name' and 'nodes'"])

    def err(msg: str, *p):
        problems.append(f"{source}:{loc.line(*p)}: {msg}")

    for k in doc:
        if k not in TOP_FIELDS:
            err(f"unknown top-level field {k!r} (known: {', '.join(sorted(TOP_FIELDS))})", k)
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        err("'name' must be a non-empty string", "name")
        name = "graph"
    namespace = doc.get("namespace", "laundry")
    if not isinstance(namespace, str) or not re.match(r"^[A-Za-z0-9_\-/]+$", namespace):
        err(f"'namespace' must be a key prefix of letters, digits, _ - /, not {namespace!r}", "namespace")
        namespace = "laundry"
    zcfg = doc.get("zenoh") or {}
    if not isinstance(zcfg, dict):
        err("'zenoh' must be a mapping of Zenoh config paths to values", "zenoh")
        zcfg = {}
    raw_nodes = doc.get("nodes")
    if not isinstance(raw_nodes, list) or not raw_nodes:
        err("'nodes' must be a non-empty list of nodes", "nodes")
        raw_nodes = []

    nodes: list[NodeDecl] = []
    seen: dict[str, int] = {}
    for i, rn in enumerate(raw_nodes):
        where = ("nodes", i)
        if not isinstance(rn, dict):
            err(f"node #{i + 1} must be a mapping", *where)
            continue
        nid = rn.get("id")
        label = f"node {nid!r}" if isinstance(nid, str) else f"node #{i + 1}"
        for k in rn:
            if k not in NODE_FIELDS:
                err(f"{label}: unknown field {k!r} (known: {', '.join(sorted(NODE_FIELDS))})", *where, k)
        if not isinstance(nid, str) or not ID_RE.match(nid):
            err(f"{label}: 'id' must start with a letter, then letters, digits, _ and - (got {nid!r})", *where, "id")
            continue
        if nid in seen:
            err(f"{label}: duplicate id (first defined at line {seen[nid]})", *where, "id")
            continue
        seen[nid] = loc.line(*where)
        op = rn.get("operator")
        if not isinstance(op, str) or ":" not in op:
            err(f"{label}: 'operator' must be 'module:Class' (got {op!r})", *where, "operator")
            op = ""
        inputs = rn.get("inputs") or {}
        if not isinstance(inputs, dict) or not all(isinstance(v, str) for v in inputs.values()):
            err(f"{label}: 'inputs' must map input names to '<node id>/<output>' or '/<key>'", *where, "inputs")
            inputs = {}
        outputs = rn.get("outputs")
        if outputs is not None and not (isinstance(outputs, list) and all(isinstance(o, str) for o in outputs)):
            err(f"{label}: 'outputs' must be a list of output names", *where, "outputs")
            outputs = None
        params = rn.get("params") or {}
        if not isinstance(params, dict):
            err(f"{label}: 'params' must be a mapping", *where, "params")
            params = {}
        restart = _restart(rn.get("restart"), lambda m: err(f"{label}: {m}", *where, "restart"))
        host = rn.get("host")
        if host is not None and not isinstance(host, str):
            err(f"{label}: 'host' must be a host name", *where, "host")
            host = None
        nodes.append(NodeDecl(nid, op, dict(inputs), outputs, dict(params), restart, host, loc.line(*where)))

    hosts = _hosts(doc.get("hosts"), nodes, err)
    from .security import check_section

    security = check_section(doc.get("security"), hosts, {n.id for n in nodes},
                             lambda m: err(m, "security"))
    g = Graph(name, namespace, nodes, zcfg, doc.get("record"), doc.get("rerun"), hosts, security, source, text)
    _apply_overrides(g, overrides or [], problems)
    _resolve(g, loc, problems, source)
    if problems:
        raise GraphError(problems)
    return g


ENDPOINT_RE = re.compile(r"^(tcp|tls|quic)/(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):\d{1,5}$")


def _hosts(value: Any, nodes: list[NodeDecl], err) -> dict[str, dict[str, Any]]:
    """``hosts: {NAME: {endpoint: tcp/ADDR:PORT}}``: where each host's hub listens for the others.

    When a graph names hosts, every node must name the host it runs on.
    """
    if value is None:
        for n in nodes:
            if n.host is not None:
                err(f"node {n.id!r}: 'host' is {n.host!r} but the graph has no 'hosts' section", "nodes")
        return {}
    if not isinstance(value, dict) or not value:
        err("'hosts' must map host names to {endpoint: tcp/ADDR:PORT}", "hosts")
        return {}
    out = {}
    for name, h in value.items():
        if not isinstance(name, str) or not ID_RE.match(name):
            err(f"host name {name!r} must be letters, digits, _ and -", "hosts", name)
            continue
        if not isinstance(h, dict) or "endpoint" not in h:
            err(f"host {name!r}: needs 'endpoint: tcp/ADDR:PORT'", "hosts", name)
            continue
        for k in h:
            if k not in ("endpoint",):
                err(f"host {name!r}: unknown field {k!r} (known: endpoint)", "hosts", name, k)
        ep = h["endpoint"]
        if not isinstance(ep, str) or not ENDPOINT_RE.match(ep):
            err(f"host {name!r}: endpoint {ep!r} is not PROTO/ADDR:PORT (tcp, tls or quic)", "hosts", name, "endpoint")
            continue
        out[name] = {"endpoint": ep}
    for n in nodes:
        if n.host is None:
            err(f"node {n.id!r}: the graph has hosts ({', '.join(out)}); name the one it runs on in 'host'", "nodes")
        elif out and n.host not in out:
            err(f"node {n.id!r}: host {n.host!r} is not in 'hosts' ({', '.join(out)})", "nodes")
    return out


def _restart(value: Any, err) -> Restart:
    if value is None:
        return Restart()
    if isinstance(value, str):
        if value not in RESTART_POLICIES:
            err(f"'restart' must be one of {', '.join(RESTART_POLICIES)} (got {value!r})")
            return Restart()
        return Restart(policy=value)
    if isinstance(value, dict):
        r = Restart()
        for k, v in value.items():
            if k == "policy":
                if v not in RESTART_POLICIES:
                    err(f"'restart.policy' must be one of {', '.join(RESTART_POLICIES)} (got {v!r})")
                else:
                    r.policy = v
            elif k == "max_restarts":
                if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                    err(f"'restart.max_restarts' must be a whole number >= 0 (got {v!r})")
                else:
                    r.max_restarts = v
            elif k == "backoff_s":
                if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
                    err(f"'restart.backoff_s' must be a number of seconds >= 0 (got {v!r})")
                else:
                    r.backoff_s = float(v)
            else:
                err(f"unknown field 'restart.{k}' (known: policy, max_restarts, backoff_s)")
        return r
    err(f"'restart' must be a policy name or a mapping (got {value!r})")
    return Restart()


def _apply_overrides(g: Graph, overrides: list[str], problems: list[str]) -> None:
    """``NODE.PARAM=VALUE`` (VALUE parsed as YAML) from ``laundry run --set``."""
    for ov in overrides:
        m = re.match(r"^([A-Za-z0-9_\-]+)\.([A-Za-z0-9_]+)=(.*)$", ov, re.S)
        if not m:
            problems.append(f"--set {ov!r}: expected NODE.PARAM=VALUE")
            continue
        nid, param, raw = m.groups()
        try:
            node = g.node(nid)
        except KeyError:
            problems.append(f"--set {ov!r}: no node {nid!r} in {g.source}")
            continue
        try:
            node.params[param] = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError as exc:
            problems.append(f"--set {ov!r}: value is not valid YAML: {exc}")


def _resolve(g: Graph, loc: _Located, problems: list[str], source: str) -> None:
    """Import operators, check params, bind every port to a key, and type-check every edge."""
    idx = {n.id: i for i, n in enumerate(g.nodes)}
    specs: dict[str, OperatorSpec] = {}
    for n in g.nodes:
        i = idx[n.id]
        if not n.operator:
            continue
        try:
            specs[n.id] = OperatorSpec.of(load_operator(n.operator))
        except Exception as exc:  # ImportError, SyntaxError in the module, ValueError ...
            problems.append(f"{source}:{loc.line('nodes', i, 'operator')}: node {n.id!r}: operator "
                            f"{n.operator!r} does not import: {type(exc).__name__}: {exc}")

    # Outputs first, so inputs can be checked against them.
    for n in g.nodes:
        spec = specs.get(n.id)
        if spec is None:
            continue
        i = idx[n.id]
        outs = {}
        names = n.outputs if n.outputs is not None else list(spec.outputs)
        for o in names:
            if o not in spec.outputs:
                problems.append(f"{source}:{loc.line('nodes', i, 'outputs')}: node {n.id!r}: output {o!r} is not "
                                f"declared by {n.operator} (declared: {', '.join(spec.outputs) or 'none'})")
                continue
            decl = spec.outputs[o]
            key = g.key(decl.key) if decl.key else g.key(n.id, o)
            outs[o] = (Port(key, decl.type), decl)
        params = {}
        for pname, value in n.params.items():
            if pname not in spec.params:
                problems.append(f"{source}:{loc.line('nodes', i, 'params', pname)}: node {n.id!r}: unknown param "
                                f"{pname!r} (known: {', '.join(spec.params) or 'none'})")
                continue
            try:
                params[pname] = spec.params[pname].check(value)
            except (TypeError, ValueError) as exc:
                problems.append(f"{source}:{loc.line('nodes', i, 'params', pname)}: node {n.id!r}: param "
                                f"{pname!r}: {exc}")
        g.resolved[n.id] = ResolvedNode(n, spec, params, {}, outs)

    keys = g.output_keys()
    for n in g.nodes:
        rn = g.resolved.get(n.id)
        if rn is None:
            continue
        i = idx[n.id]
        for local, src in n.inputs.items():
            line = loc.line("nodes", i, "inputs", local)
            if local not in rn.spec.inputs:
                problems.append(f"{source}:{line}: node {n.id!r}: unknown input {local!r} (declared: "
                                f"{', '.join(rn.spec.inputs) or 'none'})")
                continue
            want = rn.spec.inputs[local]
            if src.startswith("/"):
                key = src.strip("/")
                producer = keys.get(key)
            else:
                src_node, _, out = src.partition("/")
                if not out or "/" in out:
                    problems.append(f"{source}:{line}: node {n.id!r}: input {local!r}: source {src!r} is not "
                                    f"'<node id>/<output>' or '/<absolute key>'")
                    continue
                if src_node not in idx:
                    problems.append(f"{source}:{line}: node {n.id!r}: input {local!r} names missing node "
                                    f"{src_node!r}")
                    continue
                src_rn = g.resolved.get(src_node)
                if src_rn is None:
                    continue  # its own problem is already reported
                if out not in src_rn.outputs:
                    problems.append(f"{source}:{line}: node {n.id!r}: input {local!r} names missing output "
                                    f"{out!r} of node {src_node!r} (outputs: {', '.join(src_rn.outputs) or 'none'})")
                    continue
                key = src_rn.outputs[out][0].key
                producer = (src_node, src_rn.outputs[out][0].type)
            if producer is not None and producer[1] != want.type:
                problems.append(f"{source}:{line}: node {n.id!r}: input {local!r} wants {want.type} but "
                                f"{src!r} (node {producer[0]!r}) publishes {producer[1]}")
                continue
            rn.inputs[local] = (Port(key, want.type), want)
        for local in rn.inputs:
            lacking = [p for p in rn.spec.inputs[local].pair_with if p not in rn.inputs]
            if lacking:
                problems.append(f"{source}:{loc.line('nodes', i, 'inputs')}: node {n.id!r}: input {local!r} is "
                                f"handled together with {', '.join(map(repr, lacking))}, which is not connected")
