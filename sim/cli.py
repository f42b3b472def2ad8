"""Command line: ``laundry sim generate ...`` and ``laundry sim record ...`` (entry point ``laundry.verbs``: sim).

Standalone: ``python -m sim.cli generate --scene bin --cloth hand_towel --count 10 --out data/bin``.
"""

from __future__ import annotations

import argparse
import json

from .camera import PROFILES
from .cloth import CLOTHS
from .scenes import BIN_INNER_RANGE_M, RANDOMIZE, SCENE_KINDS, bin_inner_range


def _generate(args: argparse.Namespace) -> int:
    from .dataset import generate
    if args.bin_size and args.scene != "bin":
        raise SystemExit("--bin-size is for --scene bin")
    if args.randomize != "tuned" and args.scene != "bin":
        raise SystemExit(f"--randomize {args.randomize} is for --scene bin")
    if args.placement == "placed" and args.scene != "table":
        raise SystemExit("--placement placed is for --scene table")
    summary = generate(args.scene, args.cloth, args.count, args.out, seed=args.seed, jobs=args.jobs,
                       profile=args.camera, grid=tuple(args.grid) if args.grid else None,
                       bin_inner_range_m=bin_inner_range(args.bin_size) if args.bin_size else None,
                       randomize=args.randomize, placement=args.placement)
    print(summary.table())
    print(json.dumps({k: v for k, v in summary.__dict__.items() if k != "files"}))
    return 0 if summary.kept == args.count else 1


def _record(args: argparse.Namespace) -> int:
    from .record import record
    summary = record(args.out, args.scene, args.cloth, args.frames, seed=args.seed, rate_hz=args.rate,
                     profile=args.camera, grid=tuple(args.grid) if args.grid else None)
    print(json.dumps(summary))
    return 0


def add_subcommands(subparsers) -> None:
    """Register ``generate`` and ``record`` on an ``argparse`` subparsers object."""
    g = subparsers.add_parser("generate", help="simulate, render and store N scenes (npz + JSON)")
    g.add_argument("--scene", choices=SCENE_KINDS, required=True)
    g.add_argument("--cloth", choices=sorted(CLOTHS) + ["none"], default="hand_towel",
                   help="'none' gives the empty scene (e.g. the washer without cloth)")
    g.add_argument("--count", type=int, default=1)
    g.add_argument("--out", required=True, help="output folder")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--jobs", type=int, default=1, help="worker processes")
    g.add_argument("--camera", choices=sorted(PROFILES), default=None,
                   help="camera profile (default: picoflexx for bin/washer, xtion for table)")
    g.add_argument("--grid", type=int, nargs=2, metavar=("NX", "NY"), default=None,
                   help="cloth grid resolution (default: the cloth's own, e.g. 20 32)")
    g.add_argument("--bin-size", type=float, nargs=4, metavar=("XMIN", "XMAX", "YMIN", "YMAX"), default=None,
                   help="bin scenes: range of the bin's inner size, metres (default %s %s %s %s; "
                   "e.g. 0.50 0.70 0.40 0.55 for shirts)" % tuple(x for r in BIN_INNER_RANGE_M for x in r))
    g.add_argument("--placement", choices=("crumpled", "placed"), default="crumpled",
                   help="crumpled: pinch-lift-drop pile (default); placed (table): laid down by one or two "
                   "held points while moving sideways, then 0-2 fold moves (sim/placement.py)")
    g.add_argument("--randomize", choices=RANDOMIZE, default="tuned",
                   help="bin scenes: 'tuned' (default) the ranges the wrinkle detector was tuned on; 'wide' a "
                   "user's set-ups: camera 0.4-1.2 m above the rim, tilted 0-15 deg, any yaw; bins 0.3-0.8 m "
                   "across, 0.12-0.40 m deep, on the floor or a table, boxes around; cloth size, grid and "
                   "stiffness drawn (sim/README.md)")
    g.set_defaults(func=_generate)
    r = subparsers.add_parser("record", help="simulate one scene and write its camera stream to MCAP "
                              "(depth, camera_info, tf as a Camera node publishes them) + ground truth")
    r.add_argument("--scene", choices=SCENE_KINDS, default="bin")
    r.add_argument("--cloth", choices=sorted(CLOTHS) + ["none"], default="hand_towel")
    r.add_argument("--frames", type=int, default=20)
    r.add_argument("--rate", type=float, default=5.0, help="frame rate of the stamps (Hz)")
    r.add_argument("--out", required=True, help="output .mcap path")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--camera", choices=sorted(PROFILES), default=None)
    r.add_argument("--grid", type=int, nargs=2, metavar=("NX", "NY"), default=None)
    r.set_defaults(func=_record)


def register(sub) -> None:
    """``laundry sim ...``: the ``pipeline.cli`` extension hook (adds the ``sim`` verb)."""
    s = sub.add_parser("sim", help="simulated world: generate scenes (npz + JSON), record a camera stream (MCAP)")
    add_subcommands(s.add_subparsers(dest="sim_command", required=True))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sim")
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
