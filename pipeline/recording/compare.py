"""Compare the outputs of a re-run with the recorded ones, key by key, message by message.

Messages are paired in order of arrival per key. A pair is *equal* when the CDR bytes are
identical; otherwise both are decoded and compared field by field: floating-point fields (and the
pixels of ``32FC1`` images) may differ by ``atol + rtol * |recorded|`` with NaN equal to NaN;
every other field must be identical. A key is ``equal``, ``close`` (every pair within the
tolerance, some not bytewise equal) or ``differs`` (a pair outside the tolerance, or different
counts); the first differences are listed with the message index and the field path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import msgs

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

    @property
    def status(self) -> str:
        if self.n_different or self.recorded != self.new:
            return "differs"
        return "close" if self.close else "equal"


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
        if kc.recorded != kc.new:
            kc.differences.append(f"count: recorded {kc.recorded}, new run {kc.new}")
        for i, (a, b) in enumerate(zip(a_list, b_list)):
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
    lines = [f"{'key':<44} {'recorded':>8} {'new':>6} {'equal':>6} {'close':>6} {'differ':>6}  status"]
    for r in rows:
        lines.append(f"{r.key:<44} {r.recorded:>8} {r.new:>6} {r.equal:>6} {r.close:>6} {r.n_different:>6}  {r.status}")
        for d in r.differences:
            lines.append(f"    {d}")
    ok = all(r.status != "differs" for r in rows)
    lines.append(f"{'all outputs equal the recording' if ok else 'outputs differ from the recording'} "
                 f"(floats within atol {tol.atol:g} + rtol {tol.rtol:g} x |recorded|)")
    return "\n".join(lines)
