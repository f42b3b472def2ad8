"""What the installed packages add to ``laundry``: verbs, benchmarks and evaluations (entry points).

The framework names no application. A package registers itself in its ``pyproject.toml``::

    [project.entry-points."laundry.verbs"]
    sim = "sim.cli:register"                   # register(subparsers) adds the verb `laundry sim`
    [project.entry-points."laundry.benches"]
    sim = "evaluation.sim.bench"               # `laundry bench sim`: see pipeline.measure
    [project.entry-points."laundry.evals"]
    wrinkles = "evaluation.wrinkles.evaluate"  # `laundry eval wrinkles`: see pipeline.measure

The name of a ``laundry.verbs`` entry point is the verb it adds (one ``register`` may add several
verbs: list each under its own name, pointing at the same callable). Nothing is imported before it is
used: ``laundry run`` loads no application, ``laundry eval wrinkles`` only that evaluation. Entry points
live in the installed metadata: after adding one, install the project again (``pip install -e .``).
"""

from __future__ import annotations

import ast
import importlib.util
import re
from functools import lru_cache
from importlib.metadata import EntryPoint, entry_points

VERBS = "laundry.verbs"
BENCHES = "laundry.benches"
EVALS = "laundry.evals"


@lru_cache(maxsize=None)
def registered(group: str) -> dict[str, EntryPoint]:
    """The entry points of ``group`` by name, sorted by name (read from the metadata, nothing imported)."""
    return {ep.name: ep for ep in sorted(entry_points(group=group), key=lambda e: e.name)}


def summary(ep: EntryPoint) -> str:
    """First line of the docstring of the module an entry point names, read without running it
    (what ``--help`` lists); empty when the module has none or cannot be found."""
    try:
        spec = importlib.util.find_spec(ep.module)
        if spec is None or not spec.origin or not spec.origin.endswith(".py"):
            return ""
        with open(spec.origin, encoding="utf-8") as fh:
            doc = ast.get_docstring(ast.parse(fh.read())) or ""
    except (ImportError, OSError, SyntaxError, ValueError):
        return ""
    return headline(doc)


def headline(doc: str | None) -> str:
    """The first sentence of a docstring's first paragraph, on one line, without a leading
    ````laundry ...``: `` (the command it documents)."""
    para = " ".join((doc or "").strip().split("\n\n")[0].split())
    if para.startswith("``laundry ") and "``: " in para:
        para = para.split("``: ", 1)[1]
    for m in re.finditer(r"\. ", para):
        word = para[:m.start()].rsplit(" ", 1)[-1].lower().lstrip("(")
        if word not in _ABBREVIATIONS:
            return para[:m.start() + 1]
    return para


_ABBREVIATIONS = {"sec", "secs", "eq", "eqs", "fig", "ref", "refs", "e.g", "i.e", "vs", "cf", "no"}


def load(group: str, name: str):
    """The object entry point ``name`` of ``group`` names (importing its module now)."""
    eps = registered(group)
    if name not in eps:
        known = ", ".join(eps) or "none (is the project installed? pip install -e .)"
        raise KeyError(f"{name!r} is not registered in {group} (registered: {known})")
    return eps[name].load()
