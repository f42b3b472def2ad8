"""Where the bin, the washer drum and the release place outside the bin are, per arm (``SCENES``).

A ``Scene`` is in ``world`` (robot base, z up), metres; the placements are checked reachable by
tests/unit/test_robot_grasp.py (grasp in the bin, 1 m lift, release). The grasp planner
(``robot.planner.plan_grasp``) takes one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Scene:
    """Where the bin and the washer drum are in ``world`` (robot base, z up), metres.

    ``drum_axis`` points from the door into the drum (horizontal for a front loader).
    ``lift_height_m``: how far the grasped cloth is lifted (paper 001, sec. VI-A: 1 m on Baxter).
    """

    bin_center_m: tuple[float, float, float]
    bin_floor_z_m: float
    drum_door_center_m: tuple[float, float, float]
    drum_axis: tuple[float, float, float]
    lift_height_m: float = 1.0
    outside_center_m: tuple[float, float, float] | None = None  # a destination outside the bin (on the floor)
    basket_center_m: tuple[float, float, float] | None = None  # the basket beside the washer (its floor's centre)


OUTSIDE_LEFT = (0.15, 0.90, -0.30)
OUTSIDE_RIGHT = (0.15, -0.90, -0.30)

SCENES = {
    # Baxter's base is its torso (~0.93 m above the floor; left shoulder at (0.11, 0.31, 0.40)): the bin
    # stands on the floor in front, the washer door faces the robot, front-left. A 1 m lift with the
    # gripper pointing down needs the bin this low and close.
    # The "outside" destination (emptying a bin): beside the robot, clear of every bin the simulated
    # world draws (robot x 0.40-0.55, y 0.16-0.36 for the left arm, inner half-sizes up to 0.30 m).
    "baxter_left": Scene((0.50, 0.30, -0.50), -0.60, (0.75, 0.70, -0.10), (1.0, 0.0, 0.0), 1.0, OUTSIDE_LEFT),
    "baxter_right": Scene((0.50, -0.30, -0.50), -0.60, (0.75, -0.70, -0.10), (1.0, 0.0, 0.0), 1.0, OUTSIDE_RIGHT),
    # Panda's base is on a bench; shoulder at (0, 0, 0.33). Its 0.85 m reach does not allow a 1 m
    # vertical lift with the gripper down over a bin: it lifts 0.6 m.
    "panda": Scene((0.50, 0.0, -0.25), -0.35, (0.30, 0.40, 0.10), (0.0, 1.0, 0.0), 0.6),
}


def scene_with_washer(scene: Scene, T_world_door: np.ndarray, T_world_basket: np.ndarray | None = None) -> Scene:
    """``scene`` with the washer where ``T_world_door`` (the door frame from tf: origin at the door's
    centre, x out of the front face) puts it: the drum axis is ``-x`` (into the drum); the basket (its
    floor's centre, from tf) where ``T_world_basket`` puts it, when given."""
    D = np.asarray(T_world_door, float)
    basket = scene.basket_center_m if T_world_basket is None else tuple(np.asarray(T_world_basket, float)[:3, 3])
    return replace(scene, drum_door_center_m=tuple(D[:3, 3]), drum_axis=tuple(-D[:3, 0]), basket_center_m=basket)


def scene_with_bin(scene: Scene, T_world_bin: np.ndarray) -> Scene:
    """``scene`` with the bin where ``T_world_bin`` (the bin frame, its origin on the bin floor, from tf)
    puts it: floor at the frame's height, centre (releases over the bin) 0.10 m above its origin."""
    B = np.asarray(T_world_bin, float)
    return replace(scene, bin_center_m=tuple(B[:3, 3] + [0.0, 0.0, 0.10]), bin_floor_z_m=float(B[2, 3]))
