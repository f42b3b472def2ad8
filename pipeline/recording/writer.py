"""The recording core: (key, type, CDR bytes, times, attachment) in, MCAP files out.

Files are written for other tools to read (DESIGN.md, "Messages"): profile ``ros2``, one channel
per key (topic = the key), schema = the full ``ros2msg`` definition of the type (name = the type),
message encoding ``cdr``, ``log_time`` = receive time, ``publish_time`` = ``header.stamp`` (or a
top-level ``stamp``), falling back to the receive time. A metadata record ``laundry.recording``
holds the graph, package versions and host; ``laundry.stats`` (written at close) holds, per key,
the messages received and the messages missed according to the publishers' sequence numbers.

Crash safety: the chunk in progress is closed and handed to the OS at least every
``flush_period_s`` (0.5 s by default), so a SIGKILL of the recorder loses at most that much; the
file can then be re-indexed with ``laundry recover``. Writes go straight to the file descriptor
(no user-space buffer), so a written chunk survives the death of the process.

Failure: when a write fails (disk full, file-size limit, I/O error) the file is cut back to the
end of the last complete chunk and closed with its summary (``fileinfo.index_in_place``), or, when
even that does not fit, with a bare Data End and Footer, so it stays a valid MCAP file up to that
point (``laundry recover`` re-indexes it), and :class:`RecordingError` says what happened.
"""

from __future__ import annotations

import json
import os
import re
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer, Metadata
from mcap.writer import CompressionType, Writer
from mcap.well_known import MessageEncoding, SchemaEncoding

from .. import msgs
from .defaults import DEFAULT_COMPRESSION
from .fileinfo import COMPRESSIONS, MCAP_MAGIC, index_in_place

PROFILE = "ros2"
LIBRARY = "laundry-pipeline recorder"


class RecordingError(Exception):
    """The recording cannot go on (unwritable path, disk full ...); the message says what is kept."""


@dataclass
class WriterParams:
    """How recordings are written.

    ``chunk_size_bytes``: a chunk is closed when it holds this much (or at the flush period);
    ``flush_period_s``: longest time a received message stays in memory only;
    ``split_size_mb`` / ``split_duration_s``: start a new file after this much (0 = never).
    """

    compression: str = DEFAULT_COMPRESSION
    chunk_size_bytes: int = 4 * 1024 * 1024
    flush_period_s: float = 0.5
    split_size_mb: float = 0.0
    split_duration_s: float = 0.0

    def __post_init__(self):
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}, not {self.compression!r}")


@dataclass
class ChannelStats:
    """Per-key counts. ``missed`` counts holes in each publisher's sequence numbers (per epoch)."""

    topic: str
    typename: str
    received: int = 0
    missed: int = 0
    bytes: int = 0
    publishers: int = 0
    last_seq: dict[int, int] = field(default_factory=dict, repr=False)

    def note(self, size: int, attachment: tuple[int, int, int] | None, count_leading: bool) -> None:
        self.received += 1
        self.bytes += size
        if attachment is None:
            return
        seq, _send_ns, epoch = attachment
        last = self.last_seq.get(epoch)
        if last is None:
            self.publishers += 1
            if count_leading and seq > 1:
                self.missed += seq - 1   # the recorder started first: seq 1 should have arrived
        elif seq > last + 1:
            self.missed += seq - last - 1
        if last is None or seq > last:
            self.last_seq[epoch] = seq

    def as_dict(self) -> dict:
        return {"type": self.typename, "received": self.received, "missed": self.missed,
                "bytes": self.bytes, "publishers": self.publishers}


def stamp_reader(typename: str) -> Callable[[bytes], int | None]:
    """A function reading ``header.stamp`` (or a leading ``stamp``) from CDR bytes in O(1).

    Both are the message's first field, a ``builtin_interfaces/Time`` (int32 sec, uint32 nanosec)
    right after the 4-byte CDR encapsulation header; the encapsulation says the byte order.
    Types that start otherwise give None (the caller falls back to the receive time).
    """
    try:
        fields = msgs.TYPESTORE.fielddefs[typename][1]
    except KeyError:
        return lambda data: None
    if not fields:
        return lambda data: None
    name, (_kind, sub) = fields[0]
    first = sub if isinstance(sub, str) else None
    if not ((name == "header" and first == "std_msgs/msg/Header")
            or (name == "stamp" and first == "builtin_interfaces/msg/Time")):
        return lambda data: None
    le, be = struct.Struct("<iI"), struct.Struct(">iI")

    def read(data: bytes) -> int | None:
        if len(data) < 12:
            return None
        sec, nsec = (le if data[1] == 1 else be).unpack_from(data, 4)
        t = sec * 1_000_000_000 + nsec
        return t if t > 0 else None

    return read


class _RawFile:
    """A write-only file without user-space buffering that knows its position."""

    def __init__(self, path: Path):
        self.f = open(path, "wb", buffering=0)
        self.pos = 0

    def write(self, data) -> int:
        mv = memoryview(data)
        while mv:
            n = self.f.write(mv)
            if not n:
                raise OSError("short write")
            self.pos += n
            mv = mv[n:]
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.f.close()


@dataclass
class FileSummary:
    path: Path
    messages: int
    bytes: int
    complete: bool          # False when the file was cut short by a write error


class RecordingWriter:
    """Writes messages to one MCAP file, or to ``<stem>_<i>.mcap`` files when splitting.

    ``metadata`` (str -> str) goes into each file's ``laundry.recording`` record.
    ``count_leading_gaps``: the recorder was started before every publisher, so a publisher whose
    first message has sequence number n > 1 lost n - 1 messages (True under ``laundry run``; False
    when attaching to a running graph).
    """

    def __init__(self, path: str | Path, params: WriterParams | None = None,
                 metadata: dict[str, str] | None = None, count_leading_gaps: bool = False,
                 clock: Callable[[], float] = time.monotonic):
        self.base = Path(path)
        self.params = params or WriterParams()
        self.metadata = dict(metadata or {})
        self.count_leading = count_leading_gaps
        self.clock = clock
        self.splitting = bool(self.params.split_size_mb or self.params.split_duration_s)
        self.totals: dict[str, ChannelStats] = {}
        self.files: list[FileSummary] = []
        self.error: str | None = None
        self._stamp_readers: dict[str, Callable[[bytes], int | None]] = {}
        self._w: Writer | None = None
        self._open_next()

    # --- files ---------------------------------------------------------------------------------
    def _path(self, index: int) -> Path:
        if not self.splitting:
            return self.base
        return self.base.with_name(f"{self.base.stem}_{index}{self.base.suffix or '.mcap'}")

    def _open_next(self) -> None:
        path = self._path(len(self.files))
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._f = _RawFile(path)
        except OSError as exc:
            self.error = f"cannot create recording {path}: {exc.strerror or exc}"
            raise RecordingError(self.error) from exc
        self._path_now = path
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._file_stats: dict[str, ChannelStats] = {}
        self._messages = 0
        self._durable_messages = 0
        self._good_pos = 0
        self._pending_bytes = 0         # message bytes in the chunk in progress (not yet in the file)
        self._opened_at = self.clock()
        self._last_flush = self._opened_at
        self._w = Writer(self._f, chunk_size=self.params.chunk_size_bytes,
                         compression=COMPRESSIONS[self.params.compression])
        self._guard(lambda: self._w.start(profile=PROFILE, library=LIBRARY))
        meta = dict(self.metadata, file_index=str(len(self.files)), compression=self.params.compression)
        self._guard(lambda: self._w.add_metadata("laundry.recording", meta))

    def _guard(self, op: Callable[[], None], adds_message: bool = False) -> None:
        """Run a Writer call; on a write error cut the file back to its last complete record."""
        before = self._f.pos
        try:
            op()
        except OSError as exc:
            self._fail(exc)
        if adds_message:
            self._messages += 1
        if self._f.pos != before:       # something reached the file: everything so far is durable
            self._good_pos = self._f.pos
            self._durable_messages = self._messages
            self._pending_bytes = 0

    def _fail(self, exc: OSError) -> None:
        """Cut the file back to its last complete chunk and close it as well as the disk allows:
        with a full summary (every reader opens it), else with a bare Data End and Footer (a valid
        file that readers stream; ``laundry recover`` indexes it)."""

        path, kept = self._path_now, self._durable_messages
        reason = exc.strerror or str(exc)
        indexed = False
        try:
            self._f.f.truncate(self._good_pos)
            self._f.close()
            if self._good_pos > 0:
                stats = {t: json.dumps(s.as_dict()) for t, s in self._file_stats.items()}
                note = {"error": reason, "messages_kept": str(kept),
                        "note": "laundry.stats counts what was received, including the messages lost "
                                "with the chunk the write error cut short"}
                rb = RecordBuilder()
                Metadata(name="laundry.stats", metadata=stats).write(rb)
                Metadata(name="laundry.error", metadata=note).write(rb)
                try:
                    with open(path, "r+b") as f:
                        f.seek(self._good_pos)
                        f.write(rb.end())
                except OSError:
                    with open(path, "r+b") as f:
                        f.truncate(self._good_pos)
                try:
                    index_in_place(path)
                    indexed = True
                except OSError:
                    with open(path, "r+b") as f:
                        f.truncate(self._good_pos)
                        f.seek(self._good_pos)
                        rb = RecordBuilder()
                        DataEnd(0).write(rb)
                        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(rb)
                        f.write(rb.end() + MCAP_MAGIC)
        except OSError:
            pass
        finally:
            try:
                self._f.close()
            except OSError:
                pass
        self._w = None
        self.files.append(FileSummary(path, kept, path.stat().st_size if path.exists() else 0, complete=False))
        how = ("closed with its index" if indexed else
               f"valid MCAP without index: `laundry recover {path} -o OUT` re-indexes it")
        self.error = (f"cannot write recording {path}: {reason}; the file keeps the {kept} messages "
                      f"written before ({how}); the recording stopped")
        raise RecordingError(self.error) from exc

    def _finish_file(self) -> None:
        stats = {t: json.dumps(s.as_dict()) for t, s in self._file_stats.items()}
        self._guard(lambda: self._w.add_metadata("laundry.stats", stats))
        self._guard(self._w.finish)
        self._f.close()
        self.files.append(FileSummary(self._path_now, self._messages, self._f.pos, complete=True))
        self._w = None

    # --- messages ------------------------------------------------------------------------------
    def _channel(self, topic: str, typename: str) -> int:
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        sid = self._schemas.get(typename)
        if sid is None:
            data = msgs.msgdef(typename).encode()
            box: list[int] = []
            self._guard(lambda: box.append(self._w.register_schema(typename, SchemaEncoding.ROS2, data)))
            sid = self._schemas[typename] = box[0]
        box = []
        self._guard(lambda: box.append(self._w.register_channel(topic, MessageEncoding.CDR, sid)))
        cid = self._channels[topic] = box[0]
        return cid

    def write(self, topic: str, typename: str, data: bytes, log_time_ns: int,
              attachment: tuple[int, int, int] | None = None) -> None:
        """Add one message (``typename`` must be known to ``pipeline.msgs``)."""
        if self._w is None:
            raise RecordingError(self.error or "recording is closed")
        if self.splitting and self._split_due(len(data)):
            self._finish_file()
            self._open_next()
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channel(topic, typename)
        reader = self._stamp_readers.get(typename)
        if reader is None:
            reader = self._stamp_readers[typename] = stamp_reader(typename)
        publish = reader(data) or log_time_ns
        seq = attachment[0] & 0xFFFFFFFF if attachment else 0
        self._pending_bytes += len(data)
        # _guard(add_message) inlined: this is the per-message path
        f = self._f
        before = f.pos
        try:
            self._w.add_message(cid, log_time_ns, data, publish, seq)
        except OSError as exc:
            self._fail(exc)
        self._messages += 1
        if f.pos != before:
            self._good_pos = f.pos
            self._durable_messages = self._messages
            self._pending_bytes = 0
        tot = self.totals.get(topic)
        if tot is None:
            tot = self.totals[topic] = ChannelStats(topic, typename)
        missed_before = tot.missed
        tot.note(len(data), attachment, self.count_leading)
        fil = self._file_stats.get(topic)
        if fil is None:
            fil = self._file_stats[topic] = ChannelStats(topic, typename)
        fil.received += 1
        fil.bytes += len(data)
        fil.missed += tot.missed - missed_before
        fil.publishers = tot.publishers
        if self.clock() - self._last_flush >= self.params.flush_period_s:   # tick(), inlined
            self.tick()

    def _split_due(self, incoming: int) -> bool:
        if self._messages == 0:
            return False
        p = self.params
        if p.split_size_mb and self._f.pos + self._pending_bytes + incoming > p.split_size_mb * 1e6:
            return True
        return bool(p.split_duration_s and self.clock() - self._opened_at >= p.split_duration_s)

    def tick(self) -> None:
        """Close the chunk in progress when the flush period has passed (call it when idle too)."""
        if self._w is None:
            return
        now = self.clock()
        if now - self._last_flush >= self.params.flush_period_s:
            self._last_flush = now
            self._guard(self._w.flush)

    def close(self) -> list[FileSummary]:
        """Finish the current file (summary, indexes, statistics, ``laundry.stats``)."""
        if self._w is not None:
            self._finish_file()
        return self.files

    @property
    def path(self) -> Path:
        return self._path_now


def select_topics(include: list[str] | None, exclude: list[str] | None) -> Callable[[str], bool]:
    """A predicate on keys: matches any ``include`` regex (all when empty) and no ``exclude`` one.

    Regexes are searched with ``re.fullmatch``; the result is cached per key.
    """
    inc = [re.compile(r) for r in include or []]
    exc = [re.compile(r) for r in exclude or []]
    cache: dict[str, bool] = {}

    def ok(key: str) -> bool:
        v = cache.get(key)
        if v is None:
            v = cache[key] = ((not inc or any(r.fullmatch(key) for r in inc))
                              and not any(r.fullmatch(key) for r in exc))
        return v

    return ok
