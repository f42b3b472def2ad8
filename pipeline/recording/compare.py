"""Compare the outputs of a re-run with the recorded ones, key by key, message by message.

Pairing, per key: messages with a ``header.stamp`` are paired by stamp (every output derived from
a camera frame carries the frame's stamp), in order within one stamp; messages without one are
paired in order after aligning the two sequences on identical messages (``difflib``), the
stretches between aligned runs paired one to one. Alignment matters: a node of the recorded run
may have missed inputs (its producer's first ones while routes were set up at start-up, measured:
the first 3 of a 50 Hz counter before the framework waited for consumers; its last ones at
shutdown; drops of a keep-latest input), while the replayer waits for every subscriber and paces
itself; the new run then has outputs the recording lacks. They are reported as ``extra`` and do
not make a key differ; a recorded message without a counterpart does. Nodes driven by their own
timers (a controller at 100 Hz) do not repeat their outputs from the same inputs: under
``laundry replay --graph`` the keys of live nodes with timers, and of the nodes they feed, are
marked ``timed``, shown, and do not decide the outcome.

A pair is *equal* when the CDR bytes are identical; otherwise both are decoded and compared field
by field: floating-point fields (and the pixels of ``32FC1`` images) may differ by
``atol + rtol * |recorded|`` with NaN equal to NaN; every other field must be identical. A key is
``equal``, ``close`` (every pair within the tolerance, some not bytewise equal) or ``differs`` (a
pair outside the tolerance, or a recorded message missing); the first differences are listed with
the message index and the field path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import msgs
from .writer import stamp_reader

MAX_LISTED = 5


@dataclass
class Tolerance:
    atol: float = 1e-6
    rtol: float = 1e-6


@dataclass
class KeyComparison:
    key: str
    typename: str
    recorded: int
    new: int
    equal: int = 0          # bytewise identical pairs
    close: int = 0          # pairs within the tolerance, not identical
    differences: list[str] = field(default_factory=list)
    n_different: int = 0
    missing: int = 0        # recorded messages without a counterpart in the new run
    extra: int = 0          # new messages without a counterpart in the recording
    pairing: str = ""
    timed: bool = False     # produced by a node on timers, or fed by one: not determined by the recording

    @property
    def status(self) -> str:
        if self.n_different or self.missing:
            return "differs"
        return "close" if self.close else "equal"

    @property
    def counts(self) -> bool:
        """Whether this key's status decides the comparison (keys of timed nodes are shown only)."""
        return not self.timed


def _read(path: Path, keys: set[str]) -> dict[str, tuple[str, list[bytes]]]:
    from mcap.reader import SeekingReader

    out: dict[str, tuple[str, list[bytes]]] = {}
    with open(path, "rb") as f:
        for sch, ch, m in SeekingReader(f).iter_messages(topics=list(keys), log_time_order=True):
            out.setdefault(ch.topic, (sch.name if sch else "", []))[1].append(m.data)
    return out


def _diff(a, b, path: str, tol: Tolerance, out: list[str]) -> None:
    """Append 'path: a != b' lines for every difference outside the tolerance."""
    if len(out) >= MAX_LISTED:
        return
    if hasattr(a, "__msgtype__"):
        if getattr(a, "__msgtype__") == "sensor_msgs/msg/Image" and a.encoding == "32FC1" and b.encoding == "32FC1":
            for name in a.__dataclass_fields__:
                if name != "data":
                    _diff(getattr(a, name), getattr(b, name), f"{path}.{name}", tol, out)
            fa = np.asarray(a.data, np.uint8).view("<f4")
            fb = np.asarray(b.data, np.uint8).view("<f4") if len(b.data) % 4 == 0 else None
            _diff(fa, fb, f"{path}.data(float32)", tol, out)
            return
        for name in a.__dataclass_fields__:
            _diff(getattr(a, name), getattr(b, name), f"{path}.{name}", tol, out)
        return
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a_, b_ = np.asarray(a), np.asarray(b) if b is not None else None
        if b_ is None or a_.shape != b_.shape:
            out.append(f"{path}: shape {a_.shape} != {None if b_ is None else b_.shape}")
            return
        if a_.dtype.kind == "f":
            bad = ~np.isclose(b_, a_, rtol=tol.rtol, atol=tol.atol, equal_nan=True)
        else:
            bad = a_ != b_
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            out.append(f"{path}: {int(bad.sum())} of {a_.size} elements differ, first at [{i}]: "
                       f"{a_.flat[i]!r} != {b_.flat[i]!r}")
        return
    if isinstance(a, (list, tuple)):
        if len(a) != len(b):
            out.append(f"{path}: length {len(a)} != {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, f"{path}[{i}]", tol, out)
        return
    if isinstance(a, float) and isinstance(b, float):
        if not (np.isnan(a) and np.isnan(b)) and abs(a - b) > tol.atol + tol.rtol * abs(a):
            out.append(f"{path}: {a!r} != {b!r}")
        return
    if a != b:
        out.append(f"{path}: {a!r} != {b!r}")


def pair_messages(a: list[bytes], b: list[bytes], typename: str) -> tuple[list[tuple[int, int]], int, int, str]:
    """(index pairs, unpaired recorded, unpaired new, how) — see the module docstring."""
    read = stamp_reader(typename)
    sa, sb = [read(x) for x in a], [read(x) for x in b]
    if a and b and None not in sa and None not in sb:
        import collections

        where = collections.defaultdict(collections.deque)
        for j, st in enumerate(sb):
            where[st].append(j)
        pairs = [(i, where[st].popleft()) for i, st in enumerate(sa) if where[st]]
        return pairs, len(a) - len(pairs), len(b) - len(pairs), "header.stamp"
    # In order: align the two sequences on identical messages (difflib), so that a message
    # dropped anywhere (start-up, shutdown, a keep-latest input) shifts nothing after it; the
    # unaligned stretches are paired one to one where both sides have messages (and compared).
    import difflib

    ha, hb = [hash(bytes(x)) for x in a], [hash(bytes(x)) for x in b]
    pairs = []
    for op, i1, i2, j1, j2 in difflib.SequenceMatcher(None, ha, hb, autojunk=False).get_opcodes():
        n = min(i2 - i1, j2 - j1)
        pairs.extend((i1 + k, j1 + k) for k in range(n))
    return pairs, len(a) - len(pairs), len(b) - len(pairs), "order (aligned on identical messages)"


def compare(recorded: str | Path, new: str | Path, keys: list[str], tol: Tolerance | None = None
            ) -> list[KeyComparison]:
    """Compare ``keys`` of two recordings (see the module docstring)."""
    tol = tol or Tolerance()
    old_d = _read(Path(recorded), set(keys))
    new_d = _read(Path(new), set(keys))
    out = []
    for key in sorted(keys):
        typename, a_list = old_d.get(key, ("", []))
        t2, b_list = new_d.get(key, (typename, []))
        typename = typename or t2
        kc = KeyComparison(key, typename, len(a_list), len(b_list))
        pairs, kc.missing, kc.extra, kc.pairing = pair_messages(a_list, b_list, typename)
        if kc.missing:
            kc.differences.append(f"{kc.missing} recorded messages have no counterpart in the new run "
                                  f"(paired by {kc.pairing})")
        for i, j in pairs:
            a, b = a_list[i], b_list[j]
            if a == b:
                kc.equal += 1
                continue
            lines: list[str] = []
            try:
                _diff(msgs.decode(a, typename), msgs.decode(b, typename), "msg", tol, lines)
            except msgs.DecodeError as exc:
                lines.append(f"does not decode: {exc}")
            if lines:
                kc.n_different += 1
                if len(kc.differences) < MAX_LISTED:
                    kc.differences.extend(f"message {i}: {l}" for l in lines[: MAX_LISTED - len(kc.differences)])
            else:
                kc.close += 1
        out.append(kc)
    return out


def format_comparison(rows: list[KeyComparison], tol: Tolerance) -> str:
    lines = [f"{'key':<44} {'recorded':>8} {'new':>6} {'equal':>6} {'close':>6} {'differ':>6} {'missing':>7} "
             f"{'extra':>6}  status"]
    for r in rows:
        lines.append(f"{r.key:<44} {r.recorded:>8} {r.new:>6} {r.equal:>6} {r.close:>6} {r.n_different:>6} "
                     f"{r.missing:>7} {r.extra:>6}  {r.status}" + ("" if r.counts else " (timed, not counted)"))
        for d in r.differences:
            lines.append(f"    {d}")
        if r.extra:
            lines.append(f"    the new run has {r.extra} outputs the recording lacks (paired by {r.pairing})")
    ok = all(r.status != "differs" for r in rows if r.counts)
    timed = sorted({r.key for r in rows if not r.counts})
    if timed:
        lines.append(f"timed, not counted: {len(timed)} keys come from nodes that run on timers or are fed by one; "
                     "they follow wall-clock time, not only the recording")
    if any(r.extra for r in rows):
        lines.append("extra outputs: the recorded run's node missed some inputs (start-up, shutdown, keep-latest "
                     "drops) that the replay delivered; they do not count as differences")
    verdict = ("all outputs equal the recording" + (" (timed keys aside)" if timed else "")) if ok \
        else "outputs differ from the recording"
    lines.append(f"{verdict} "
                 f"(floats within atol {tol.atol:g} + rtol {tol.rtol:g} x |recorded|)")
    return "\n".join(lines)
