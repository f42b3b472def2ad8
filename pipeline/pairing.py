"""Paired inputs: messages of inputs that belong together are handed to the operator together, so
that none is lost to the order in which they arrive.

An operator declares the pairing on the primary input (``pipeline.node.Input``)::

    inputs = {"depth": Input("sensor_msgs/msg/Image", pair_with=("camera_info",), pair_by="latest"),
              "camera_info": Input("sensor_msgs/msg/CameraInfo")}

    def on_input(self, name, msg, meta):          # name == "depth"
        K = msgs.intrinsics(meta.paired["camera_info"])

- ``pair_by="latest"``: a primary goes with the newest message of each partner received so far.
- ``pair_by="stamp"``: a primary goes with the partner message of the same ``header.stamp``
  (within ``pair_slop_s``); a primary without a stamp goes with the newest partner.

A primary whose partners are not all there yet is *held* (not dropped) and handed over as soon as
they are: a depth frame that arrives before the first camera_info is answered once it comes. At
most ``queue`` primaries are held per input (the oldest goes first, counted as dropped). Under
``stamp``, a held primary whose partner stream has moved past its stamp without a match is
dropped and counted (``unpaired``): the partner for it is not coming (a key's messages arrive in
the order they were sent). Partner inputs are not handed to ``on_input`` on their own: they arrive
in ``meta.paired`` of their primary.

``Pairer`` is the pure mechanism (no Zenoh); ``pipeline.runtime`` feeds it each decoded message.
"""

from __future__ import annotations

import collections
from dataclasses import replace
from typing import Any, Callable

PAIR_BY = ("latest", "stamp")
PARTNER_KEEP = 32        # partner messages kept per input for matching by stamp


def check_declaration(inputs: dict[str, Any], where: str = "operator") -> None:
    """``ValueError`` naming the operator and input when a pairing names no input, itself, or a
    primary (partners of partners are not followed)."""
    for name, i in inputs.items():
        for p in getattr(i, "pair_with", ()):
            if p == name:
                raise ValueError(f"{where}: input {name!r} cannot be paired with itself")
            if p not in inputs:
                raise ValueError(f"{where}: input {name!r} is paired with {p!r}, which is not an input "
                                 f"(inputs: {', '.join(inputs)})")
            if getattr(inputs[p], "pair_with", ()):
                raise ValueError(f"{where}: input {name!r} is paired with {p!r}, which is itself paired")


def partners_of(inputs: dict[str, Any]) -> set[str]:
    return {p for i in inputs.values() for p in getattr(i, "pair_with", ())}


class Pairer:
    """Holds primaries until their partners are there (see the module docstring).

    ``offer(name, msg, meta)`` takes one decoded message of any input and returns the
    ``(name, msg, meta)`` deliveries now due, in order, each primary's ``meta.paired`` filled in;
    inputs that take part in no pairing come straight back. ``on_drop(name, n, reason)`` is told
    of every primary given up."""

    def __init__(self, inputs: dict[str, Any], on_drop: Callable[[str, int, str], None] | None = None):
        self.inputs = inputs
        self.primaries = {n: i for n, i in inputs.items() if getattr(i, "pair_with", ())}
        self.partners = partners_of(inputs)
        self.on_drop = on_drop or (lambda name, n, reason: None)
        self.latest: dict[str, tuple[Any, Any]] = {}
        self.recent: dict[str, collections.deque] = {p: collections.deque(maxlen=PARTNER_KEEP) for p in self.partners}
        self.held: dict[str, collections.deque] = {n: collections.deque() for n in self.primaries}

    @property
    def active(self) -> bool:
        return bool(self.primaries)

    def offer(self, name: str, msg: Any, meta: Any) -> list[tuple[str, Any, Any]]:
        if name in self.primaries:
            return self._primary(name, msg, meta)
        if name in self.partners:
            self.latest[name] = (msg, meta)
            self.recent[name].append((meta.stamp_ns, msg))
            return self._release()
        return [(name, msg, meta)]

    # --- inside -------------------------------------------------------------------------------
    def _match(self, name: str, meta: Any) -> dict[str, Any] | None:
        i = self.primaries[name]
        out = {}
        for p in i.pair_with:
            if p not in self.latest:
                return None
            if i.pair_by == "stamp" and meta.stamp_ns is not None:
                slop = int(getattr(i, "pair_slop_s", 0.0) * 1e9)
                hit = next((m for st, m in reversed(self.recent[p])
                            if st is not None and abs(st - meta.stamp_ns) <= slop), None)
                if hit is None:
                    return None
                out[p] = hit
            else:
                out[p] = self.latest[p][0]
        return out

    def _passed(self, name: str, meta: Any) -> bool:
        """Under ``stamp``: a partner stream has gone past this primary's stamp without a match."""
        i = self.primaries[name]
        if i.pair_by != "stamp" or meta.stamp_ns is None:
            return False
        slop = int(getattr(i, "pair_slop_s", 0.0) * 1e9)
        for p in i.pair_with:
            last = self.latest.get(p)
            st = last[1].stamp_ns if last is not None else None
            if st is not None and st > meta.stamp_ns + slop and self._match(name, meta) is None:
                return True
        return False

    def _primary(self, name: str, msg: Any, meta: Any) -> list[tuple[str, Any, Any]]:
        held = self.held[name]
        if not held:
            paired = self._match(name, meta)
            if paired is not None:
                return [(name, msg, replace(meta, paired=paired))]
        if self._passed(name, meta):
            self.on_drop(name, 1, "unpaired")
            return []
        held.append((msg, meta))
        depth = max(1, int(getattr(self.primaries[name], "queue", 1)))
        while len(held) > depth:
            held.popleft()
            self.on_drop(name, 1, "held")
        return self._release()

    def _release(self) -> list[tuple[str, Any, Any]]:
        out = []
        for name, held in self.held.items():
            while held:
                msg, meta = held[0]
                paired = self._match(name, meta)
                if paired is not None:
                    held.popleft()
                    out.append((name, msg, replace(meta, paired=paired)))
                elif self._passed(name, meta):
                    held.popleft()
                    self.on_drop(name, 1, "unpaired")
                else:
                    break
        return out
