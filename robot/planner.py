"""Way-points of one grasp (paper 001's Fig. 5 / Fig. 8) and the pose helpers the executive moves along.

Sequence (paper 001, sec. V and VI-A): pre-grasp above the grasp pose, approach along the approach
axis, close the gripper, lift (1 m in the bin-picking experiment), move over the drum (or back over
the bin), release, retreat. Between way-points the end-effector target moves along a straight line
with a slerp of orientation (``interpolate_pose``; the paper: "the end-effector trajectory is
generated in the operational space by interpolating the current pose and the grasp pose"); the
executive (``robot.executive``) times it.

Grasp poses follow the project convention: x = gripper sliding axis, z = approach direction; the
arm's end-effector frame uses the same convention, so a grasp pose is an end-effector target as is.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.placements import Scene


DESTINATIONS = ("drum", "bin", "outside", "basket")


class Phase(str, enum.Enum):
    """The phases of a grasp: the way-points' and, with idle / return_home / done / failed, the executive's."""

    IDLE = "idle"
    PRE_GRASP = "pre_grasp"
    APPROACH = "approach"
    CLOSE = "close"
    LIFT = "lift"
    PULL = "pull"  # washer recovery: out of the door along the drum axis, toward the robot
    TRANSFER = "transfer"
    RELEASE = "release"
    RETREAT = "retreat"
    RETURN_HOME = "return_home"  # after a way-point not reached: back to the home posture in joint space
    DONE = "done"
    FAILED = "failed"


@dataclass
class PlanParams:
    pre_grasp_distance_m: float = 0.15  # back off along -approach
    lift_height_m: float | None = None  # None: the scene's (paper 001, sec. VI-A: "lift the item 1 meter")
    release_height_m: float = 0.35  # above the bin centre when placing back in the bin
    drum_insert_m: float = 0.10  # past the door plane along the drum axis
    retreat_distance_m: float = 0.20
    # The gripper closes where the approach ends: it ends within this of the grasp pose, not within the
    # executive's looser tolerance (the arm lags its moving target by ~1 cm along the approach, and a
    # fingertip 1 cm short leaves a low fold below the pads); if the arm cannot settle that close, it
    # closes within ``grasp_fallback_tolerance_m`` after ``ExecutiveParams.best_effort_s``.
    grasp_position_tolerance_m: float = 0.002
    grasp_fallback_tolerance_m: float = 0.01
    # Releasing over a bin (or outside it) need not be exact: a transfer that cannot settle on the
    # release point (an arm at a joint limit) releases where it got, if this close; the retreat after it
    # likewise.
    release_tolerance_m: float = 0.05
    # Washer recovery (destination "basket"): after the close, the gripper pulls the cloth straight out of
    # the door along the drum axis (toward the robot) by ``pull_distance_m`` (a choice: the hanging cloths
    # reach at most 0.30 m into the drum, sim.crumple), then carries it over the basket and releases it
    # ``basket_release_height_m`` above the basket's floor.
    pull_distance_m: float = 0.45
    basket_release_height_m: float = 0.35


@dataclass
class Waypoint:
    phase: Phase
    T_world_ee: np.ndarray  # 4x4 target at the end of the phase
    gripper_closed: bool  # gripper command during the phase
    position_tolerance_m: float | None = None  # None: the executive's
    accept_within_m: float | None = None  # not settled ``best_effort_s`` after the interpolation: ends if this close


def grasp_in_world(T_camera_grasp: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """``T_world_grasp = T_world_camera T_camera_grasp`` (poses as 4x4)."""
    return np.asarray(T_world_camera, float) @ np.asarray(T_camera_grasp, float)


def _frame_with_z(z_axis: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation whose z is ``z_axis`` and whose x is ``x_hint`` made orthogonal to it."""
    z = z_axis / np.linalg.norm(z_axis)
    x = x_hint - (x_hint @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def nearest_symmetric_grasp(T_world_grasp: np.ndarray, T_world_ee: np.ndarray) -> np.ndarray:
    """The grasp pose or its half-turn about its approach axis, whichever is closer in orientation
    to ``T_world_ee``: a parallel gripper closes the same either way, and the wrist turns less."""
    G = np.asarray(T_world_grasp, float)
    flipped = G.copy()
    flipped[:3, :2] *= -1.0
    return flipped if pose_error(flipped, T_world_ee)[1] < pose_error(G, T_world_ee)[1] else G.copy()


def plan_grasp(T_world_grasp: np.ndarray, scene: Scene, destination: str = "drum",
               params: PlanParams | None = None, T_world_ee: np.ndarray | None = None) -> list[Waypoint]:
    """Way-points for one grasp (Fig. 5a / 5b and Fig. 8 of paper 001).

    With the current end-effector pose ``T_world_ee`` given, the grasp is first replaced by its
    symmetric twin if that is closer (``nearest_symmetric_grasp``).

    ``destination`` ``"drum"``: lift, then into the drum door along ``scene.drum_axis`` and release
    (bin to washer; also the washer recovery of sec. IV, where the cloth is moved to the drum centre).
    ``"bin"``: lift and release over the bin (the bin-picking experiment of sec. VI-A).
    ``"outside"``: lift, move over ``scene.outside_center_m`` (a place on the floor beside the bin) and
    release there (emptying a bin, sec. VI-A's second experiment).
    ``"basket"``: the washer recovery (sec. IV) with the arm: no lift; the cloth is pulled out of the door
    along ``-scene.drum_axis`` by ``pull_distance_m`` (phase ``pull``, the grasp's orientation kept), then
    carried over ``scene.basket_center_m`` (orientation still the grasp's: the wrist does not turn with
    the cloth in it) and released there.
    """
    if destination not in DESTINATIONS:
        raise ValueError(f"destination must be one of {DESTINATIONS}, not {destination!r}")
    if destination == "outside" and scene.outside_center_m is None:
        raise ValueError("this scene has no 'outside' destination")
    if destination == "basket" and scene.basket_center_m is None:
        raise ValueError("this scene has no basket beside the washer")
    p = params or PlanParams()
    G = np.asarray(T_world_grasp, float)
    if T_world_ee is not None:
        G = nearest_symmetric_grasp(G, T_world_ee)
    approach = G[:3, 2]
    pre = G.copy()
    pre[:3, 3] -= p.pre_grasp_distance_m * approach
    lift = G.copy()
    lift[:3, 3] += np.array([0.0, 0.0, scene.lift_height_m if p.lift_height_m is None else p.lift_height_m])
    place = np.eye(4)
    if destination == "drum":
        axis = np.asarray(scene.drum_axis, float)
        place[:3, :3] = _frame_with_z(axis, G[:3, 0])
        place[:3, 3] = np.asarray(scene.drum_door_center_m) + p.drum_insert_m * axis / np.linalg.norm(axis)
    else:
        place[:3, :3] = _frame_with_z(np.array([0.0, 0.0, -1.0]), G[:3, 0])
        centre = scene.bin_center_m if destination == "bin" else scene.outside_center_m
        place[:3, 3] = np.asarray(centre) + np.array([0.0, 0.0, p.release_height_m if destination == "bin" else 0.0])
    if destination == "basket":
        return _basket_plan(G, pre, scene, p)
    retreat = place.copy()
    retreat[:3, 3] -= p.retreat_distance_m * place[:3, 2]
    release_m = None if destination == "drum" else p.release_tolerance_m
    return [
        Waypoint(Phase.PRE_GRASP, pre, False),
        Waypoint(Phase.APPROACH, G, False, p.grasp_position_tolerance_m, p.grasp_fallback_tolerance_m),
        Waypoint(Phase.CLOSE, G, True),
        Waypoint(Phase.LIFT, lift, True),
        Waypoint(Phase.TRANSFER, place, True, None, release_m),
        Waypoint(Phase.RELEASE, place, False),
        Waypoint(Phase.RETREAT, retreat, False, None, release_m),
    ]


def _basket_plan(G: np.ndarray, pre: np.ndarray, scene: Scene, p: PlanParams) -> list[Waypoint]:
    """Way-points of the washer recovery to the basket (``plan_grasp``'s ``"basket"``)."""
    axis = np.asarray(scene.drum_axis, float)
    axis /= np.linalg.norm(axis)
    pull = G.copy()
    pull[:3, 3] -= p.pull_distance_m * axis
    place = G.copy()
    place[:3, 3] = np.asarray(scene.basket_center_m, float) + [0.0, 0.0, p.basket_release_height_m]
    retreat = place.copy()
    retreat[:3, 3] += [0.0, 0.0, p.retreat_distance_m / 2]
    retreat[:3, 3] -= (p.retreat_distance_m / 2) * place[:3, 2]
    return [
        Waypoint(Phase.PRE_GRASP, pre, False),
        Waypoint(Phase.APPROACH, G, False, p.grasp_position_tolerance_m, p.grasp_fallback_tolerance_m),
        Waypoint(Phase.CLOSE, G, True),
        Waypoint(Phase.PULL, pull, True),
        Waypoint(Phase.TRANSFER, place, True, None, p.release_tolerance_m),
        Waypoint(Phase.RELEASE, place, False),
        Waypoint(Phase.RETREAT, retreat, False, None, p.release_tolerance_m),
    ]


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """Straight line in position, slerp in orientation, ``s`` in [0, 1]."""
    T = np.eye(4)
    T[:3, 3] = (1.0 - s) * T0[:3, 3] + s * T1[:3, 3]
    T[:3, :3] = T0[:3, :3] @ pin.exp3(s * pin.log3(T0[:3, :3].T @ T1[:3, :3]))
    return T


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(position error m, orientation error rad) between two 4x4 poses."""
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dr = float(np.linalg.norm(pin.log3(T_a[:3, :3].T @ T_b[:3, :3])))
    return dp, dr
