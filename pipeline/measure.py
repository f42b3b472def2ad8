"""One calling style for every benchmark and evaluation: ``laundry bench NAME`` and
``laundry eval NAME --data DIR``, each printing a table and ending with exactly one JSON line.

A benchmark or evaluation is a module (registered under ``laundry.benches`` / ``laundry.evals``, see
``pipeline.plugins``) with:

- a docstring whose first line is its one-line help;
- ``COMMON``: the names of the common options it takes (from :data:`OPTIONS`: ``data``, ``jobs``,
  ``seed``, ``repeats``, ``rows``); they are spelled, typed and explained the same everywhere, and a
  module sets its own defaults with ``parser.set_defaults``. ``--json-out`` is always there;
- ``add_arguments(parser)`` (optional): its own options;
- ``run(args) -> dict``: the result; the JSON line is ``{"eval" | "bench": NAME, **result}``;
- ``format_table(result) -> str`` (optional): the table printed before the JSON line (default:
  :func:`table` of the result's ``rows``, or of its scalar fields).

Progress lines may be printed while it runs; the table and the JSON line come last.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# name -> (flags, add_argument keywords): the common options
OPTIONS: dict[str, tuple[tuple[str, ...], dict]] = {
    "data": (("--data",), dict(nargs="+", action="extend", default=None, metavar="DIR",
                               help="folders of scenes (`laundry sim generate`), searched recursively")),
    "jobs": (("--jobs",), dict(type=int, default=1, metavar="N", help="worker processes (default %(default)s)")),
    "seed": (("--seed",), dict(type=int, default=0, metavar="N",
                               help="seed of every random choice it makes (default %(default)s)")),
    "repeats": (("--repeats",), dict(type=int, default=3, metavar="N",
                                     help="repetitions; medians are reported (default %(default)s)")),
    "rows": (("--rows",), dict(action="store_true", help="also print one line per scene or item")),
}
JSON_OUT = (("--json-out",), dict(default=None, metavar="PATH", help="also write the JSON line to PATH"))


def build_parser(kind: str, name: str, module) -> argparse.ArgumentParser:
    """The parser of ``laundry KIND NAME``: the common options ``module.COMMON`` names, ``--json-out``,
    then the module's own (``add_arguments``)."""
    from .plugins import headline

    p = argparse.ArgumentParser(prog=f"laundry {kind} {name}", description=headline(module.__doc__) or None)
    common = getattr(module, "COMMON", ())
    unknown = [c for c in common if c not in OPTIONS]
    if unknown:
        raise ValueError(f"{module.__name__}.COMMON names unknown common options {unknown} (known: {list(OPTIONS)})")
    for c in OPTIONS:                       # in one order everywhere
        if c in common:
            flags, kw = OPTIONS[c]
            p.add_argument(*flags, **kw)
    p.add_argument(*JSON_OUT[0], **JSON_OUT[1])
    if hasattr(module, "add_arguments"):
        module.add_arguments(p)
    return p


def execute(kind: str, name: str, module, argv: list[str]) -> int:
    """Parse ``argv`` for ``module``, run it, print its table and its JSON line."""
    args = build_parser(kind, name, module).parse_args(argv)
    result = module.run(args)
    if not isinstance(result, dict):
        raise TypeError(f"{module.__name__}.run returned {type(result).__name__}, not a dict")
    fmt = getattr(module, "format_table", None)
    text = fmt(result) if fmt is not None else table(result)
    if text:
        print(text)
    emit(kind, name, result, args.json_out)
    return 0


def json_line(kind: str, name: str, result: dict) -> str:
    """``{"eval" | "bench": NAME, **result}`` on one line (numpy scalars as floats)."""
    key = "eval" if kind == "eval" else "bench"
    return json.dumps({key: name, **result}, default=float)


def emit(kind: str, name: str, result: dict, json_out: str | None = None) -> None:
    line = json_line(kind, name, result)
    print(line, flush=True)
    if json_out:
        Path(json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(json_out).write_text(line + "\n")


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def table(result, columns: list[str] | None = None) -> str:
    """A plain text table: of ``result["rows"]`` (a list of dicts; columns = their keys in first-seen
    order, or ``columns``) when there is one, else of the result's scalar fields (name, value)."""
    rows = result.get("rows") if isinstance(result, dict) else result
    if isinstance(rows, list) and rows and all(isinstance(r, dict) for r in rows):
        cols = columns or list(dict.fromkeys(k for r in rows for k, v in r.items()
                                             if not isinstance(v, (dict, list))))
        cells = [[_cell(r.get(c, "")) for c in cols] for r in rows]
        widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
        lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
        lines += ["  ".join(x.rjust(w) for x, w in zip(row, widths)) for row in cells]
        return "\n".join(lines)
    if not isinstance(result, dict):
        return ""
    scalars = {k: v for k, v in result.items() if not isinstance(v, (dict, list))}
    if not scalars:
        return ""
    w = max(map(len, scalars))
    return "\n".join(f"{k:<{w}}  {_cell(v)}" for k, v in scalars.items())


# --- the verbs `laundry bench` and `laundry eval` -------------------------------------------------


class _ListHelp(argparse.Action):
    """``laundry bench --help``: the usage, then every registered name with its one-line help."""

    def __init__(self, option_strings, group: str, dest=argparse.SUPPRESS, **kw):
        super().__init__(option_strings, dest=dest, nargs=0, default=argparse.SUPPRESS, **kw)
        self.group = group

    def __call__(self, parser, namespace, values, option_string=None):
        from .plugins import registered, summary

        parser.print_help()
        eps = registered(self.group)
        print("\nregistered:" if eps else "\nnothing registered (is the project installed? pip install -e .)")
        for n, ep in eps.items():
            print(f"  {n:<12} {summary(ep)}")
        parser.exit()


def add_verb(sub, kind: str, group: str, help: str) -> None:
    """Add ``laundry KIND NAME [options]`` dispatching to the modules registered under ``group``."""
    from .plugins import registered

    names = sorted(registered(group))
    v = sub.add_parser(kind, help=help, add_help=False, description=help,
                       usage=f"laundry {kind} NAME [options]   (laundry {kind} NAME --help for its options)")
    v.add_argument("-h", "--help", action=_ListHelp, group=group, help="list what is registered and exit")
    v.add_argument("name", metavar="NAME", choices=names or None,
                   help="one of: " + (", ".join(names) or "(none registered)"))
    v.add_argument("argv", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    v.set_defaults(func=lambda args: _dispatch(kind, group, args))


def _dispatch(kind: str, group: str, args) -> int:
    from .plugins import load

    try:
        module = load(group, args.name)
    except KeyError as exc:
        print(f"error: {exc.args[0]}", file=sys.stderr)
        return 2
    return execute(kind, args.name, module, list(args.argv))
