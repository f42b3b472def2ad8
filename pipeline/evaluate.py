"""``laundry eval WHAT --data DIR``: evaluations of the perception operators on simulated scenes."""

from __future__ import annotations

import importlib
import importlib.util

# name -> (module:function taking the parsed args, help)
EVALS = {
    "wrinkles": ("operators.wrinkles.evaluate:main", "wrinkle grasp poses: physics and geometric success vs baselines"),
    "hems": ("operators.hems.evaluate:main", "towel grasp points: our Table I (leave-one-out)"),
    "washer": ("operators.washer.evaluate:main", "washer recovery: registration, segmentation IoU, no-cloth"),
}


def _available(target: str) -> bool:
    try:
        return importlib.util.find_spec(target.split(":")[0]) is not None
    except ModuleNotFoundError:
        return False


def cmd_eval(args) -> int:
    mod, _, fn = EVALS[args.what][0].partition(":")
    return getattr(importlib.import_module(mod), fn)(args) or 0


def register(sub) -> None:
    e = sub.add_parser("eval", help="evaluate an operator on simulated scenes (table + JSON line)")
    whats = {k: v for k, v in EVALS.items() if _available(v[0])}
    e.add_argument("what", choices=sorted(whats) or ["(none landed yet)"],
                   help="; ".join(f"{k}: {v[1]}" for k, v in sorted(whats.items())))
    e.add_argument("--data", required=False, default=None, help="directory of scenes from `laundry sim generate`")
    e.add_argument("--limit", type=int, default=None, help="use at most this many scenes")
    e.set_defaults(func=cmd_eval)
