"""Static scenes the cloth falls into: ``bin``, ``table`` and ``washer``.

Every static object is a list of convex parts (vertex sets in the world frame). The same parts are
MuJoCo convex mesh geoms for the physics and, triangulated, the Open3D mesh the camera renders, so what
the camera sees is exactly what the cloth collides with. World frame: robot base at the origin, z up,
the floor is the plane z = 0, the scenes sit in front of the robot (+x).

Randomised per scene from a seed (ranges are choices, meant to cover the papers' set-ups):

- ``bin``: open box, inner size x 0.40-0.60 m, y 0.30-0.45 m by default (``bin_inner_range_m``: bins
  vary, e.g. ``((0.50, 0.70), (0.40, 0.55))`` so a shirt fits), depth 0.15-0.30 m, walls 12 mm, centre at
  x 0.55-0.70 m, y -0.10..0.10 m, yaw -30..30 deg, standing on the floor (paper 001's laundry bin). The
  size is drawn as ``lo + (hi - lo) u`` from the same random stream whatever the range, so a seed's other
  draws (depth, pose) do not depend on it and the default range remakes every earlier scene exactly.
- ``bin`` with ``randomize="wide"`` (``make_bin_wide``): a user's set-up rather than the tuned one:
  inner size 0.30-0.80 m per axis (``WIDE_BIN_INNER_RANGE_M``), depth 0.12-0.40 m, any yaw, standing
  on the floor (half the scenes) or on a table top 0.40-0.80 m high and 0.15-0.40 m larger than the
  bin each way; 0-3 boxes (0.08-0.40 m, 0.05-0.45 m high, any yaw) on the same support around it,
  3-25 cm from the bin's outer walls. Every drawn value is in ``Scene.params`` (``surround``,
  ``table``, ``objects``). Drawn from its own stream (``[seed, 1, 1]``), so the tuned default's
  scenes stay what they were.
- ``table``: table top 1.2 x 0.8 m at 0.70-0.78 m height, centre x 0.65-0.75 m, yaw -10..10 deg
  (paper 000: clothing on a horizontal plane under a fixed camera).
- ``washer``: a front-loader (geometry.washer) at 0.85-0.95 m, yaw 170-190 deg so its door faces the robot,
  with the cloth hanging partly out of the door (paper 001's recovery task), or empty (``has_cloth``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import box_vertices, pose, rot_z, transform
from geometry import washer as washer_mod

SCENE_KINDS = ("bin", "table", "washer")
RANDOMIZE = ("tuned", "wide")   # tuned: the ranges the wrinkle detector was tuned on; wide: a user's set-ups
BIN_INNER_RANGE_M = ((0.40, 0.60), (0.30, 0.45))  # default inner size ranges of a bin: (x lo, hi), (y lo, hi)
WIDE_BIN_INNER_RANGE_M = ((0.30, 0.80), (0.30, 0.80))
WIDE_BIN_DEPTH_M = (0.12, 0.40)


@dataclass
class Scene:
    """Static world of one scene plus where to put the cloth and where to look from.

    ``T_world_object`` is the pose of the scene's main object (bin / table top / washer front) in the
    world: it maps object-frame points to world, like ``T_world_camera``.
    """

    kind: str
    seed: int
    parts: list[np.ndarray]
    T_world_object: np.ndarray
    support_z_m: float
    drop_center_world: np.ndarray
    drop_half_extent_m: np.ndarray
    camera_target_world: np.ndarray
    has_cloth: bool = True
    params: dict = field(default_factory=dict)

    @property
    def bin_T_world(self) -> np.ndarray | None:
        return self.T_world_object if self.kind == "bin" else None

    @property
    def bin_size_m(self) -> np.ndarray | None:
        return np.array(self.params["inner_size_m"]) if self.kind == "bin" else None


def floor_part() -> np.ndarray:
    return box_vertices([0.6, 0.0, -0.05], [2.0, 2.0, 0.05])


def bin_inner_range(r=None) -> tuple[tuple[float, float], tuple[float, float]]:
    """``r`` as ((x lo, x hi), (y lo, y hi)) metres, checked; ``None`` = ``BIN_INNER_RANGE_M``.
    Also takes the flat form (x lo, x hi, y lo, y hi) of the CLI's ``--bin-size``."""
    if r is None:
        return BIN_INNER_RANGE_M
    a = np.asarray(r, float).reshape(2, 2)
    if not (np.all(a > 0.05) and np.all(a[:, 0] <= a[:, 1]) and np.all(a < 2.0)):
        raise ValueError(f"bin inner size range {a.tolist()} must be 0.05 < lo <= hi < 2 m per axis")
    return (float(a[0, 0]), float(a[0, 1])), (float(a[1, 0]), float(a[1, 1]))


def make_bin(rng: np.random.Generator, seed: int, inner_range_m=None) -> Scene:
    (x0, x1), (y0, y1) = bin_inner_range(inner_range_m)
    inner = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(0.15, 0.30)])
    wall = 0.012
    center = np.array([rng.uniform(0.55, 0.70), rng.uniform(-0.10, 0.10), 0.0])
    yaw = rng.uniform(-np.pi / 6, np.pi / 6)
    T = pose(rot_z(yaw), center + [0, 0, wall])  # bin frame: centre of the inner bottom face
    parts = [floor_part()] + _bin_parts(T, inner, wall)
    top = transform(T, np.array([[0, 0, inner[2]]]))[0]
    return Scene("bin", seed, parts, T, support_z_m=float(T[2, 3]),
                 drop_center_world=top, drop_half_extent_m=inner[:2] / 4,
                 camera_target_world=transform(T, np.array([[0, 0, 0.0]]))[0],
                 params={"inner_size_m": inner.tolist(), "wall_m": wall, "yaw_rad": float(yaw),
                         "center_m": center.tolist(),
                         "inner_range_m": [list(r) for r in bin_inner_range(inner_range_m)]})


def _bin_parts(T: np.ndarray, inner: np.ndarray, wall: float) -> list[np.ndarray]:
    """Bottom and four walls of an open box, world frame (bin frame ``T``: centre of the inner bottom)."""
    hx, hy, hz = inner / 2
    local = [
        box_vertices([0, 0, -wall / 2], [hx + wall, hy + wall, wall / 2]),
        box_vertices([hx + wall / 2, 0, hz], [wall / 2, hy + wall, hz]),
        box_vertices([-hx - wall / 2, 0, hz], [wall / 2, hy + wall, hz]),
        box_vertices([0, hy + wall / 2, hz], [hx, wall / 2, hz]),
        box_vertices([0, -hy - wall / 2, hz], [hx, wall / 2, hz]),
    ]
    return [transform(T, p) for p in local]


def make_bin_wide(rng: np.random.Generator, seed: int, inner_range_m=None) -> Scene:
    """A bin as users set it up (module docstring, ``randomize="wide"``)."""
    (x0, x1), (y0, y1) = bin_inner_range(inner_range_m or WIDE_BIN_INNER_RANGE_M)
    inner = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(*WIDE_BIN_DEPTH_M)])
    wall = 0.012
    yaw = rng.uniform(-np.pi, np.pi)
    centre_xy = np.array([rng.uniform(0.55, 0.75), rng.uniform(-0.10, 0.10)])
    on_table = bool(rng.uniform() < 0.5)
    parts = [floor_part()]
    params: dict = {"randomize": "wide", "surround": "table" if on_table else "floor"}
    support_z = 0.0
    R = rot_z(yaw)
    outer_half = inner[:2] / 2 + wall
    if on_table:
        height = rng.uniform(0.40, 0.80)
        margin = rng.uniform(0.15, 0.40, 2)
        top_half = outer_half + margin
        t_off = rng.uniform(-0.5, 0.5, 2) * margin          # the bin need not sit in the table's centre
        t_yaw = yaw + rng.uniform(-np.pi / 12, np.pi / 12)
        Tt = pose(rot_z(t_yaw), np.r_[centre_xy + R[:2, :2] @ t_off, height])
        local = [box_vertices([0, 0, -0.015], [top_half[0], top_half[1], 0.015])]
        for sx in (-1, 1):
            for sy in (-1, 1):
                local.append(box_vertices([sx * (top_half[0] - 0.03), sy * (top_half[1] - 0.03), -(height + 0.03) / 2],
                                          [0.02, 0.02, (height - 0.03) / 2]))
        parts += [transform(Tt, p) for p in local]
        support_z = float(height)
        params["table"] = {"height_m": float(height), "top_half_size_m": top_half.tolist(),
                           "offset_m": t_off.tolist(), "yaw_rad": float(t_yaw)}
    T = pose(R, np.r_[centre_xy, support_z + wall])    # bin frame: centre of the inner bottom face
    parts += _bin_parts(T, inner, wall)
    objects = []
    for _ in range(int(rng.integers(0, 4))):
        half = np.r_[rng.uniform(0.04, 0.20, 2), rng.uniform(0.025, 0.225)]
        o_yaw = rng.uniform(-np.pi, np.pi)
        side = rng.uniform(-np.pi, np.pi)               # direction from the bin centre, bin frame
        gap = rng.uniform(0.03, 0.25)
        d = np.array([np.cos(side), np.sin(side)])
        # distance from the bin centre to its outer wall along d, plus the box's own radius and the gap
        reach = min(outer_half[0] / max(abs(d[0]), 1e-9), outer_half[1] / max(abs(d[1]), 1e-9))
        c_local = d * (reach + np.linalg.norm(half[:2]) + gap)
        if on_table and np.any(np.abs(c_local - params["table"]["offset_m"]) > top_half):
            continue                                    # would overhang the table: drawn, not placed
        c = centre_xy + R[:2, :2] @ c_local
        parts.append(box_vertices(np.r_[c, support_z + half[2]], half, rot_z(o_yaw)))
        objects.append({"center_m": np.r_[c, support_z + half[2]].tolist(), "half_size_m": half.tolist(),
                        "yaw_rad": float(o_yaw)})
    params.update(objects=objects, inner_size_m=inner.tolist(), wall_m=wall, yaw_rad=float(yaw),
                  center_m=[float(centre_xy[0]), float(centre_xy[1]), support_z],
                  inner_range_m=[list(r) for r in bin_inner_range(inner_range_m or WIDE_BIN_INNER_RANGE_M)])
    top = transform(T, np.array([[0, 0, inner[2]]]))[0]
    return Scene("bin", seed, parts, T, support_z_m=float(T[2, 3]),
                 drop_center_world=top, drop_half_extent_m=inner[:2] / 4,
                 camera_target_world=transform(T, np.array([[0, 0, 0.0]]))[0], params=params)


def make_table(rng: np.random.Generator, seed: int) -> Scene:
    height = rng.uniform(0.70, 0.78)
    size = np.array([0.8, 1.2, 0.03])
    center = np.array([rng.uniform(0.65, 0.75), rng.uniform(-0.05, 0.05), height])
    yaw = rng.uniform(-np.pi / 18, np.pi / 18)
    T = pose(rot_z(yaw), center)  # table frame: centre of the top face
    local = [box_vertices([0, 0, -size[2] / 2], size / 2)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            leg_c = [sx * (size[0] / 2 - 0.04), sy * (size[1] / 2 - 0.04), -(height + size[2]) / 2]
            local.append(box_vertices(leg_c, [0.02, 0.02, (height - size[2]) / 2]))
    parts = [floor_part()] + [transform(T, p) for p in local]
    return Scene("table", seed, parts, T, support_z_m=float(height),
                 drop_center_world=center.copy(), drop_half_extent_m=np.array([0.12, 0.15]),
                 camera_target_world=center.copy(),
                 params={"top_size_m": size[:2].tolist(), "height_m": float(height), "yaw_rad": float(yaw),
                         "center_m": center.tolist()})


def make_washer(rng: np.random.Generator, seed: int, has_cloth: bool = True) -> Scene:
    p = washer_mod.WasherParams(door_center_height_m=rng.uniform(0.48, 0.55),
                                door_radius_m=rng.uniform(0.15, 0.18),
                                door_open_rad=rng.uniform(np.deg2rad(95), np.deg2rad(130)))
    center = np.array([rng.uniform(0.85, 0.95), rng.uniform(-0.08, 0.08), 0.0])
    yaw = np.pi + rng.uniform(-np.pi / 18, np.pi / 18)
    T = pose(rot_z(yaw), center)  # washer frame: floor below the door centre, x out of the front face
    parts = [floor_part()] + [transform(T, q) for q in washer_mod.washer_parts(p)]
    door_c = transform(T, np.array([[0, 0, p.door_center_height_m]]))[0]
    return Scene("washer", seed, parts, T, support_z_m=0.0,
                 drop_center_world=door_c, drop_half_extent_m=np.zeros(2),
                 camera_target_world=door_c - [0, 0, 0.12], has_cloth=has_cloth,
                 params={"washer": p.__dict__, "yaw_rad": float(yaw), "center_m": center.tolist()})


def make_scene(kind: str, seed: int, has_cloth: bool = True, bin_inner_range_m=None,
               randomize: str = "tuned") -> Scene:
    """Scene ``kind`` randomised from ``seed`` (same seed and options, same scene).
    ``bin_inner_range_m``: bin scenes only, see ``bin_inner_range`` (default ``BIN_INNER_RANGE_M``, or
    ``WIDE_BIN_INNER_RANGE_M`` with ``randomize="wide"``). ``randomize``: one of ``RANDOMIZE``."""
    if randomize not in RANDOMIZE:
        raise ValueError(f"randomize {randomize!r}: expected one of {RANDOMIZE}")
    if kind == "bin" and randomize == "wide":
        return make_bin_wide(np.random.default_rng([seed, 1, 1]), seed, bin_inner_range_m)
    if randomize == "wide" and kind != "bin":
        raise ValueError(f"randomize 'wide' is for bin scenes, not {kind!r}")
    rng = np.random.default_rng([seed, 1])
    if kind == "bin":
        return make_bin(rng, seed, bin_inner_range_m)
    if bin_inner_range_m is not None:
        raise ValueError(f"bin_inner_range_m is for bin scenes, not {kind!r}")
    if kind == "table":
        return make_table(rng, seed)
    if kind == "washer":
        return make_washer(rng, seed, has_cloth)
    raise ValueError(f"unknown scene {kind!r}, expected one of {SCENE_KINDS}")


def scene_from_meta(meta: dict) -> Scene:
    """The static scene of a stored scene's JSON (``scene``, ``seed``, ``has_cloth``, the bin's
    ``scene_params.inner_range_m`` and ``scene_params.randomize``; files written before that key existed used the default range)."""
    sp = meta.get("scene_params", {})
    r = sp.get("inner_range_m") if meta["scene"] == "bin" else None
    return make_scene(meta["scene"], meta["seed"], has_cloth=meta.get("has_cloth", True), bin_inner_range_m=r,
                      randomize=sp.get("randomize", "tuned"))
