"""``laundry eval NAME --data DIR [options]``: evaluations (table + one JSON line).

What NAME can be is whatever the installed packages register under ``laundry.evals``
(``pipeline.plugins``); the calling style they share is ``pipeline.measure``'s.
"""

from __future__ import annotations

from .measure import add_verb
from .plugins import EVALS


def register(sub) -> None:
    add_verb(sub, "eval", EVALS, "evaluate an operator on scenes (table + JSON line)")
