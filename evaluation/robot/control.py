"""Controller tick p50/p99 against pink on the same moving target (``robot.bench``)."""

from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("--arm", default="baxter_left", help="arm model (default baxter_left)")
    parser.add_argument("--ticks", type=int, default=2000, help="controller ticks per controller (default 2000)")


def run(args) -> dict:
    """``laundry bench control``: ``robot.bench.run`` (which prints its table as it ends)."""
    from robot import bench

    return {"results": bench.run(arm_name=args.arm, ticks=args.ticks, verbose=True)}


def format_table(result: dict) -> str:
    return ""          # printed by robot.bench.run
