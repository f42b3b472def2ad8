"""``laundry eval WHAT --data DIR``: evaluations of the perception operators on simulated scenes."""

from __future__ import annotations

import argparse
import importlib

from .bench import _available

# name -> (module:function, help, how --data reaches its own argv: "positional" = [DATA, ...],
# "flag" = ["--data", DATA, ...]; further options after WHAT pass through)
EVALS = {
    "wrinkles": ("operators.wrinkles.evaluate:main", "wrinkle grasp poses: physics and geometric success vs baselines",
                 "positional"),
    "hems": ("operators.hems.evaluate:main", "towel grasp points: our Table I (leave-one-out)", "positional"),
    "washer": ("operators.washer.evaluate:main", "washer recovery: registration, segmentation IoU, no-cloth", "flag"),
}


def cmd_eval(args) -> int:
    target, _, style = EVALS[args.what]
    mod, _, fn = target.partition(":")
    func = getattr(importlib.import_module(mod), fn)
    data = [] if args.data is None else ([args.data] if style == "positional" else ["--data", args.data])
    return func(data + list(args.extra)) or 0


def register(sub) -> None:
    e = sub.add_parser("eval", help="evaluate an operator on simulated scenes (table + JSON line)")
    whats = {k: v for k, v in EVALS.items() if _available(v[0])}
    e.add_argument("what", choices=sorted(whats) or ["(none landed yet)"],
                   help="; ".join(f"{k}: {v[1]}" for k, v in sorted(whats.items())))
    e.add_argument("--data", required=False, default=None, help="directory of scenes from `laundry sim generate`")
    e.add_argument("extra", nargs=argparse.REMAINDER, help="further options of that evaluation (see its --help)")
    e.set_defaults(func=cmd_eval)
