"""Controller tick p50/p99 against pink on the same moving target (``evaluation.robot.bench``)."""

from __future__ import annotations

COMMON = ("repeats",)


def add_arguments(parser) -> None:
    from evaluation.robot import bench

    parser.add_argument("--arm", default="baxter_left", help="arm model (default baxter_left)")
    parser.add_argument("--ticks", type=int, default=600, help="controller ticks per controller and round (default 600)")
    parser.set_defaults(repeats=bench.DEFAULT_REPEATS)


def run(args) -> dict:
    """``laundry bench control``: ``evaluation.robot.bench.run`` (which prints its table and verdicts as it ends),
    ``--repeats`` interleaved rounds."""
    from evaluation.robot import bench

    return {"results": bench.run(arm_name=args.arm, ticks=args.ticks, verbose=True, repeats=args.repeats)}


def format_table(result: dict) -> str:
    return ""          # printed by evaluation.robot.bench.run
