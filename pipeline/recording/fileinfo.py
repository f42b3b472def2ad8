"""Reading recordings back: ``laundry info`` and ``laundry recover``.

A file with a summary is inspected from its summary, chunk indexes and message indexes (no chunk
is decompressed). A file without one (the recorder was killed, or stopped on a full disk) is
scanned linearly up to its last complete chunk; ``recover`` writes such a file out again, indexed.
"""

from __future__ import annotations

import io
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Header, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.data_stream import ReadDataStream
from mcap.writer import CompressionType, Writer

# The file format's facts, shared by the writer and the readers here.
COMPRESSIONS = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
MCAP_MAGIC = b"\x89MCAP0\r\n"


class BadRecording(Exception):
    """Not an MCAP file, or too damaged to read; the message says which and why."""


@dataclass
class ChannelInfo:
    topic: str
    typename: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    received: int | None = None    # from laundry.stats, when the recorder closed the file
    missed: int | None = None

    @property
    def rate_hz(self) -> float:
        if self.count < 2 or self.first_ns is None or self.last_ns == self.first_ns:
            return 0.0
        return (self.count - 1) / ((self.last_ns - self.first_ns) / 1e9)


@dataclass
class RecordingInfo:
    path: Path
    size_bytes: int
    indexed: bool                   # has a summary with chunk indexes
    profile: str = ""
    library: str = ""
    messages: int = 0
    chunks: int = 0
    compression: str = ""
    start_ns: int | None = None
    end_ns: int | None = None
    channels: dict[str, ChannelInfo] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    problem: str = ""               # why a linear scan stopped early

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) / 1e9

    @property
    def graph_yaml(self) -> str:
        return self.metadata.get("laundry.recording", {}).get("graph_yaml", "")


def _check_magic(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BadRecording(f"{path}: cannot read: {exc.strerror or exc}") from None
    if head != MCAP_MAGIC:
        raise BadRecording(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")


def _summary(f):
    """The file's summary, or None when it has none or its end is damaged."""
    try:
        f.seek(0)
        s = SeekingReader(f).get_summary()
    except Exception:
        return None
    if s is None or not s.chunk_indexes and (s.statistics is None or s.statistics.message_count):
        return None
    return s


def read_info(path: str | Path) -> RecordingInfo:
    """Describe a recording; raises :class:`BadRecording` for anything that is not a readable MCAP."""
    path = Path(path)
    _check_magic(path)
    info = RecordingInfo(path, path.stat().st_size, indexed=False)
    with open(path, "rb") as f:
        try:
            f.seek(0)
            header = SeekingReader(f).get_header()
            info.profile, info.library = header.profile, header.library
        except Exception as exc:
            raise BadRecording(f"{path}: damaged MCAP header: {exc}") from None
        s = _summary(f)
        if s is not None:
            _from_summary(f, s, info)
        else:
            f.seek(0)
            _from_scan(f, info)
    for name, rec in info.metadata.items():
        if name == "laundry.stats":
            for topic, raw in rec.items():
                c = info.channels.get(topic)
                try:
                    st = json.loads(raw)
                except ValueError:
                    continue
                if c is not None:
                    c.received, c.missed = st.get("received"), st.get("missed")
    return info


def _from_summary(f, s, info: RecordingInfo) -> None:
    info.indexed = True
    st = s.statistics
    if st is not None:
        info.messages = st.message_count
        info.chunks = st.chunk_count
        if st.message_count:
            info.start_ns, info.end_ns = st.message_start_time, st.message_end_time
    comps = sorted({ci.compression or "none" for ci in s.chunk_indexes})
    info.compression = ", ".join(comps)
    for cid, ch in s.channels.items():
        sch = s.schemas.get(ch.schema_id)
        info.channels[ch.topic] = ChannelInfo(ch.topic, sch.name if sch else "", st.channel_message_counts.get(cid, 0)
                                              if st else 0)
    by_id = {cid: info.channels[ch.topic] for cid, ch in s.channels.items()}
    # First/last time per channel from the message indexes (no decompression).
    for ci in s.chunk_indexes:
        for cid, off in ci.message_index_offsets.items():
            f.seek(off)
            stream = ReadDataStream(f)
            if stream.read1() != Opcode.MESSAGE_INDEX:
                continue
            stream.read8()
            mi = MessageIndex.read(stream)
            if not mi.records:
                continue
            c = by_id.get(cid)
            if c is None:
                continue
            times = [t for t, _ in mi.records]
            lo, hi = min(times), max(times)
            c.first_ns = lo if c.first_ns is None else min(c.first_ns, lo)
            c.last_ns = hi if c.last_ns is None else max(c.last_ns, hi)
    f.seek(0)
    for m in SeekingReader(f).iter_metadata():
        info.metadata[m.name] = dict(m.metadata)


def scan(f, on_message=None, on_record=None) -> tuple[int, str]:
    """Read records linearly, chunk by chunk, up to the first damaged or missing one.

    ``on_record(record, chunk_compression)`` sees every Header/Schema/Channel/Message/Metadata.
    Returns (complete chunks read, why the scan stopped early or "").
    """
    reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
    chunks = 0
    try:
        for rec in reader.records:
            if isinstance(rec, Chunk):
                inner = breakup_chunk(rec, validate_crc=True)   # raises on a damaged chunk
                chunks += 1
                for r in inner:
                    on_record(r, rec.compression)
            else:
                on_record(rec, None)
    except (McapError, EOFError, struct.error, ValueError, OSError, IndexError) as exc:
        return chunks, f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    except Exception as exc:  # the mcap library raises a few other types on garbage
        return chunks, f"{type(exc).__name__}: {exc}"
    return chunks, ""


def _from_scan(f, info: RecordingInfo) -> None:
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    comps: set[str] = set()

    def on_record(r, compression):
        if compression is not None:
            comps.add(compression or "none")
        if isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
            sch = schemas.get(r.schema_id)
            info.channels.setdefault(r.topic, ChannelInfo(r.topic, sch.name if sch else ""))
        elif isinstance(r, Message):
            ch = channels.get(r.channel_id)
            if ch is None:
                return
            c = info.channels[ch.topic]
            c.count += 1
            c.first_ns = r.log_time if c.first_ns is None else min(c.first_ns, r.log_time)
            c.last_ns = r.log_time if c.last_ns is None else max(c.last_ns, r.log_time)
            info.messages += 1
            info.start_ns = r.log_time if info.start_ns is None else min(info.start_ns, r.log_time)
            info.end_ns = r.log_time if info.end_ns is None else max(info.end_ns, r.log_time)
        elif isinstance(r, Metadata):
            info.metadata[r.name] = dict(r.metadata)

    info.chunks, info.problem = scan(f, on_record=on_record)
    info.compression = ", ".join(sorted(comps))
    if info.chunks == 0 and info.problem and not info.channels:
        raise BadRecording(f"{info.path}: damaged MCAP file, nothing readable ({info.problem})")


def format_info(info: RecordingInfo) -> str:
    import datetime as dt

    def when(ns):
        return dt.datetime.fromtimestamp(ns / 1e9, dt.timezone.utc).isoformat(timespec="milliseconds")

    lines = [f"file:        {info.path} ({info.size_bytes / 1e6:.1f} MB)"]
    if not info.indexed:
        lines.append("index:       none (the recorder did not close this file); "
                     f"{info.messages} messages readable up to the last complete chunk"
                     + (f" (scan stopped: {info.problem})" if info.problem else "")
                     + f"; `laundry recover {info.path} -o OUT` rebuilds an indexed file")
    lines.append(f"profile:     {info.profile or '-'}   writer: {info.library or '-'}")
    if info.start_ns is not None:
        lines.append(f"duration:    {info.duration_s:.3f} s   ({when(info.start_ns)} .. {when(info.end_ns)})")
    lines.append(f"messages:    {info.messages} in {info.chunks} chunks, compression {info.compression or '-'}")
    meta = info.metadata.get("laundry.recording", {})
    if meta:
        lines.append(f"recorded:    graph {meta.get('graph_name') or '-'!s} on {meta.get('host', '-')} "
                     f"at {meta.get('started_utc', '-')}")
    err = info.metadata.get("laundry.error")
    if err:
        lines.append(f"stopped by:  a write error ({err.get('error', '?')}); {err.get('messages_kept', '?')} "
                     "messages kept, received counts below include the lost last chunk")
    has_stats = "laundry.stats" in info.metadata
    lines.append("")
    lines.append(f"{'key':<44} {'type':<32} {'count':>7} {'rate Hz':>8} {'missed':>7}")
    for t, c in sorted(info.channels.items()):
        missed = str(c.missed) if c.missed is not None else ("?" if not has_stats else "0")
        lines.append(f"{t:<44} {c.typename:<32} {c.count:>7} {c.rate_hz:>8.1f} {missed:>7}")
    total_missed = sum(c.missed or 0 for c in info.channels.values())
    lines.append(f"missed messages (publisher sequence gaps): {total_missed if has_stats else 'unknown (no laundry.stats)'}")
    if info.graph_yaml:
        lines.append("")
        lines.append("graph:")
        lines.extend("  " + l for l in info.graph_yaml.rstrip().splitlines())
    return "\n".join(lines)


# --- recovery ------------------------------------------------------------------------------------


@dataclass
class RecoverResult:
    source: Path
    out: Path
    messages: int
    channels: int
    chunks: int
    last_log_ns: int | None
    stopped: str          # why reading stopped before the end ("" when the input ended cleanly)


def recover(src: str | Path, out: str | Path, compression: str | None = None) -> RecoverResult:
    """Rewrite every message of every complete chunk of ``src`` into an indexed file ``out``.

    Schemas, channels and metadata records are kept; the compression of the input's chunks is kept
    unless ``compression`` names another. A ``laundry.recovery`` metadata record says what was done.
    """
    src, out = Path(src), Path(out)
    _check_magic(src)
    if out.resolve() == src.resolve():
        raise BadRecording("recover writes a new file: OUT must differ from IN")
    state = {"writer": None, "profile": "", "messages": 0, "last": None, "comp": None}
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    pending: list = []     # records before the first chunk tells the compression
    out.parent.mkdir(parents=True, exist_ok=True)
    fout = open(out, "wb")

    def writer(comp_name: str | None):
        if state["writer"] is None:
            name = compression or (comp_name if comp_name in ("lz4", "zstd") else "none")
            w = Writer(fout, chunk_size=4 * 1024 * 1024, compression=COMPRESSIONS[name])
            w.start(profile=state["profile"], library="laundry recover")
            state["writer"], state["comp"] = w, name
        return state["writer"]

    def emit(r, w):
        if isinstance(r, Schema):
            schema_map[r.id] = w.register_schema(r.name, r.encoding, r.data)
        elif isinstance(r, Channel):
            channel_map[r.id] = w.register_channel(r.topic, r.message_encoding, schema_map.get(r.schema_id, 0),
                                                   dict(r.metadata))
        elif isinstance(r, Message):
            cid = channel_map.get(r.channel_id)
            if cid is None:
                return
            w.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
            state["messages"] += 1
            state["last"] = r.log_time if state["last"] is None else max(state["last"], r.log_time)
        elif isinstance(r, Metadata):
            w.add_metadata(r.name, dict(r.metadata))

    def on_record(r, comp):
        if isinstance(r, Header):
            state["profile"] = r.profile
            return
        if comp is None and state["writer"] is None:
            pending.append(r)          # metadata before the first chunk
            return
        w = writer(comp)
        while pending:
            emit(pending.pop(0), w)
        emit(r, w)

    try:
        with open(src, "rb") as f:
            chunks, stopped = scan(f, on_record=on_record)
        w = writer(None)
        while pending:
            emit(pending.pop(0), w)
        w.add_metadata("laundry.recovery", {"source": str(src), "messages_kept": str(state["messages"]),
                                            "chunks_kept": str(chunks), "stopped": stopped})
        w.finish()
    finally:
        fout.close()
    return RecoverResult(src, out, state["messages"], len(channel_map), chunks, state["last"], stopped)


# --- closing a cut-short file in place --------------------------------------------------------------


def index_in_place(path: str | Path) -> int:
    """Give a file that ends after complete chunks (no Data End yet) its summary, in place.

    Walks the top-level records from the start; stops at the first incomplete or damaged record
    (or at a Data End / Footer already there), cuts the file there, and appends Data End, the
    summary (schemas, channels, statistics, chunk and metadata indexes, summary offsets) and the
    footer, as ``mcap.writer.Writer.finish`` would. Used when a write error stopped the recorder:
    the space of the partial chunk is freed first, and the summary is small. Returns the number of
    messages indexed. Raises OSError when even that cannot be written.
    """
    import zlib

    from mcap.data_stream import RecordBuilder
    from mcap.records import ChunkIndex, DataEnd, Footer, MetadataIndex, Statistics, SummaryOffset

    path = Path(path)
    size = path.stat().st_size
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    chunk_indexes: list = []
    metadata_indexes: list = []
    counts: dict[int, int] = {}
    times = [None, None]
    n_messages = 0
    with open(path, "r+b") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BadRecording(f"{path}: not an MCAP file")
        pos = len(MCAP_MAGIC)
        last_chunk = None
        while pos + 9 <= size:
            f.seek(pos)
            op, length = struct.unpack("<BQ", f.read(9))
            end = pos + 9 + length
            if end > size or op in (Opcode.DATA_END, Opcode.FOOTER):
                break
            body = f.read(length)
            stream = ReadDataStream(io.BytesIO(body))
            try:
                if op == Opcode.CHUNK:
                    chunk = Chunk.read(stream)
                    inner = breakup_chunk(chunk, validate_crc=True)
                    ci = ChunkIndex(chunk_length=9 + length, chunk_start_offset=pos, compression=chunk.compression,
                                    compressed_size=len(chunk.data), message_end_time=chunk.message_end_time,
                                    message_index_length=0, message_index_offsets={},
                                    message_start_time=chunk.message_start_time,
                                    uncompressed_size=chunk.uncompressed_size)
                    for r in inner:
                        if isinstance(r, Schema):
                            schemas[r.id] = r
                        elif isinstance(r, Channel):
                            channels[r.id] = r
                        elif isinstance(r, Message):
                            counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
                            n_messages += 1
                            times[0] = r.log_time if times[0] is None else min(times[0], r.log_time)
                            times[1] = r.log_time if times[1] is None else max(times[1], r.log_time)
                    chunk_indexes.append(ci)
                    last_chunk = ci
                elif op == Opcode.MESSAGE_INDEX and last_chunk is not None:
                    mi = MessageIndex.read(stream)
                    last_chunk.message_index_offsets[mi.channel_id] = pos
                    last_chunk.message_index_length += 9 + length
                elif op == Opcode.METADATA:
                    md = Metadata.read(stream)
                    metadata_indexes.append(MetadataIndex(offset=pos, length=9 + length, name=md.name))
                    last_chunk = None
                elif op == Opcode.SCHEMA:
                    r = Schema.read(stream)
                    schemas[r.id] = r
                elif op == Opcode.CHANNEL:
                    r = Channel.read(stream)
                    channels[r.id] = r
            except Exception:      # a damaged record: the file ends before it
                break
            pos = end
        f.truncate(pos)
        f.seek(pos)
        rb = RecordBuilder()
        DataEnd(0).write(rb)
        head = rb.end()
        summary_start = pos + len(head)
        sb = RecordBuilder()
        offsets = []

        def group(opcode, records):
            start = sb.count
            for r in records:
                r.write(sb)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=sb.count - start))

        group(Opcode.SCHEMA, schemas.values())
        group(Opcode.CHANNEL, channels.values())
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(channels), channel_message_counts=counts,
            chunk_count=len(chunk_indexes), message_count=n_messages, message_end_time=times[1] or 0,
            message_start_time=times[0] or 0, metadata_count=len(metadata_indexes), schema_count=len(schemas))])
        group(Opcode.CHUNK_INDEX, chunk_indexes)
        group(Opcode.METADATA_INDEX, metadata_indexes)
        summary_offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start), crc)
        fb = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(fb)
        f.write(head + summary + fb.end() + MCAP_MAGIC)
    return n_messages
