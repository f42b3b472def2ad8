"""Keep-latest slots per key: the monitor's DROP semantics, so it never holds the graph back.

The Zenoh callback only ``put``s (a dict lookup and an append under a lock, no decoding, no copy of
the payload); one logging thread ``take``s. A slot holds at most ``depth`` items (1 for data, more
for log lines, which should not be lost in a burst); a ``put`` into a full slot drops the oldest
item and counts it as skipped for that key.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any


class Slots:
    def __init__(self, depth_for: "callable[[str], int]" = lambda key: 1):
        self._depth_for = depth_for
        self._items: dict[str, collections.deque] = {}
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)
        self.received: dict[str, int] = collections.Counter()
        self.skipped: dict[str, int] = collections.Counter()
        self.taken: dict[str, int] = collections.Counter()

    def put(self, key: str, item: Any) -> None:
        with self._lock:
            q = self._items.get(key)
            if q is None:
                q = self._items[key] = collections.deque(maxlen=max(1, self._depth_for(key)))
            if len(q) == q.maxlen:
                self.skipped[key] += 1   # the deque drops the oldest on append
            q.append(item)
            self.received[key] += 1
            self._ready.notify()

    def skip(self, key: str, n: int) -> None:
        """Count ``n`` items of ``key`` skipped before they reached the slot (a tap's decimation)."""
        with self._lock:
            self.skipped[key] += n

    def take(self, key: str) -> Any | None:
        """The oldest pending item of ``key`` (the only one for depth-1 slots), or None."""
        with self._lock:
            q = self._items.get(key)
            if not q:
                return None
            self.taken[key] += 1
            return q.popleft()

    def pending(self) -> list[str]:
        with self._lock:
            return [k for k, q in self._items.items() if q]

    def wait(self, timeout_s: float) -> bool:
        """Wait until some slot holds an item (or ``timeout_s``); True when one does."""
        t_end = time.monotonic() + timeout_s
        with self._lock:
            while not any(self._items.values()):
                left = t_end - time.monotonic()
                if left <= 0:
                    return False
                self._ready.wait(left)
            return True

    def drop_pending(self) -> int:
        """Count what is still pending as skipped (at shutdown); returns how many."""
        with self._lock:
            n = 0
            for k, q in self._items.items():
                self.skipped[k] += len(q)
                n += len(q)
                q.clear()
            return n
