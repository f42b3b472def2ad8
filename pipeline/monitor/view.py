"""``laundry view FILE.mcap``: a recording in Rerun through the same mapping as the live monitor.

Our own MCAP -> Rerun conversion rather than ``rerun mcap convert``: it maps project types
(Health, Log, PoseArray grasps with ranks, score maps vs depth, TF placement) the way the live view
does, and lays the views out from the graph stored in the recording. Every message is logged (no
keep-latest here); ``stamp`` is ``header.stamp`` and ``log_time`` the MCAP log time.

The reader streams chunks without the summary section (``NonSeekingReader``, in file order), so a
recording whose writer was killed still converts up to its last complete chunk. Topics are keys
(``laundry/camera/depth``; a leading ``/`` is dropped); the namespace is the recording's
``laundry.recording`` metadata, else the most common first part of the topics.
"""

from __future__ import annotations

import collections
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import rerun as rr
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.records import DataEnd, Metadata
from mcap.stream_reader import StreamReader

from .. import msgs
from . import blueprint as bp
from .mapping import Mapper, MapperParams

META_RECORDING = "laundry.recording"


@dataclass
class ViewResult:
    messages: int = 0
    logged: int = 0
    by_topic: dict[str, int] = field(default_factory=dict)
    unsupported: dict[str, int] = field(default_factory=dict)
    decode_errors: int = 0
    namespace: str = "laundry"
    stages: list[bp.Stage] = field(default_factory=list)
    seconds: float = 0.0
    truncated: str = ""        # why the stream ended early (torn last chunk), "" when it did not


def _messages(path: Path, res: "ViewResult | None" = None):
    """(schema, channel, message) in file order, up to the last complete chunk: a torn end (writer
    killed) stops the stream instead of failing it, and is noted in ``res.truncated``."""
    with open(path, "rb") as f:
        try:
            yield from NonSeekingReader(f, record_size_limit=None).iter_messages(log_time_order=False)
        except (McapError, struct.error, ValueError) as exc:   # torn record / chunk
            if res is not None:
                res.truncated = f"{type(exc).__name__}: {exc}"


def scan(path: Path) -> tuple[dict[str, str], dict[str, dict[str, str]]]:
    """({topic: schema name} in order of first appearance, {metadata name: record})."""
    topics: dict[str, str] = {}
    meta: dict[str, dict[str, str]] = {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, record_size_limit=None).records:
                if isinstance(rec, Metadata):
                    meta[rec.name] = dict(rec.metadata)
                elif isinstance(rec, DataEnd):
                    break
        except (McapError, struct.error, ValueError):
            pass   # torn end: the metadata seen so far
    for sch, ch, _m in _messages(path):
        topics.setdefault(ch.topic.lstrip("/"), sch.name if sch else "")
    return topics, meta


def guess_namespace(topics) -> str:
    firsts = collections.Counter(t.split("/", 1)[0] for t in topics if "/" in t)
    return firsts.most_common(1)[0][0] if firsts else "laundry"


def stages_for(topics: dict[str, str], meta: dict[str, dict[str, str]], namespace: str) -> list[bp.Stage]:
    """Stages from the graph stored in the recording when it loads here, else from the topics."""
    text = meta.get(META_RECORDING, {}).get("graph_yaml", "")
    if text:
        try:
            from ..graph import loads

            g = loads(text, "<recording graph>")
            stages = bp.stages_of_graph(g)
            recorded = set(topics)
            if any(k in recorded for s in stages for k in s.outputs):
                return stages
        except Exception:
            pass   # operators of that graph not importable here: fall back to the topics
    return bp.stages_of_keys(topics, namespace)


def convert(path: str | Path, rec: rr.RecordingStream, params: MapperParams | None = None,
            namespace: str | None = None, robot=None, send_blueprint: bool = True) -> ViewResult:
    """Log every message of an MCAP recording into ``rec`` (which must already have its sink)."""
    path = Path(path)
    t0 = time.perf_counter()
    topics, meta = scan(path)
    ns = namespace or meta.get(META_RECORDING, {}).get("namespace") or guess_namespace(topics)
    res = ViewResult(namespace=ns, stages=stages_for(topics, meta, ns))
    if send_blueprint:
        rec.send_blueprint(bp.build(res.stages, ns, robot=robot is not None))
    rr.set_log_time_enabled(False, recording=rec)
    mapper = Mapper(rec, ns, params, robot=robot)
    for sch, ch, m in _messages(path, res):
        res.messages += 1
        topic = ch.topic.lstrip("/")
        typename = sch.name if sch else ""
        if not msgs.known(typename):
            k = f"{topic} ({typename or 'no schema'})"
            res.unsupported[k] = res.unsupported.get(k, 0) + 1
            continue
        try:
            msg = msgs.decode(m.data, typename)
        except msgs.DecodeError:
            res.decode_errors += 1
            continue
        if mapper.log(topic, typename, msg, log_time_ns=m.log_time):
            res.logged += 1
            res.by_topic[topic] = res.by_topic.get(topic, 0) + 1
    res.unsupported.update(mapper.stats.unsupported)
    res.seconds = time.perf_counter() - t0
    return res


def view(path: str | Path, mode: str = "spawn", arg: str | None = None, params: MapperParams | None = None,
         namespace: str | None = None, robot=None) -> ViewResult:
    """Open a recording in Rerun: ``save`` to an .rrd (headless), ``spawn`` a viewer, ``connect``."""
    from .sinks import open_sink

    rec = rr.RecordingStream("laundry", recording_id=f"view-{Path(path).stem}")
    child = open_sink(rec, mode, arg, None)
    try:
        res = convert(path, rec, params, namespace, robot)
        rec.flush()
        rec.disconnect()
    finally:
        if child is not None and mode != "serve":
            child.terminate()
    if child is not None:   # serve: keep serving until interrupted
        print("view: serving; Ctrl-C stops", flush=True)
        try:
            child.wait()
        except KeyboardInterrupt:
            child.terminate()
    return res
