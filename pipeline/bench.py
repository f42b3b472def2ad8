"""``laundry bench NAME [options]``: benchmarks that print a table and end with one JSON line, with a
same-run baseline.

Benchmarks are not tests: speed and memory targets live here, never in timed tests. What NAME can be
is whatever the installed packages register under ``laundry.benches`` (``pipeline.plugins``); the
calling style they share is ``pipeline.measure``'s.
"""

from __future__ import annotations

from .measure import add_verb
from .plugins import BENCHES


def register(sub) -> None:
    add_verb(sub, "bench", BENCHES, "run a benchmark (table + JSON line, same-run baseline and ratio)")
