"""Crumpling by a physical process, settle detection and rejection of bad states.

Process (as the robot of paper 001 re-randomises a cloth: "lift the item 1 meter and release it"):
for each of ``cycles`` cycles, pinch a random point of the cloth (first cycle: the flat cloth held in
the air with a random yaw), lift so the cloth hangs free, rotate the gripper about the vertical by a
random angle (the hanging cloth twists) while carrying it over a random drop point, lower it at
0.5 m/s (the hanging part piles up on the support) until the gripper is 0-15 cm above the bin's rim
or the table top, release, let it fall and settle. (Measured: releasing 5-30 cm above the rim put
2 of 4 hand towels over a shallow bin's wall.)

Washer: the cloth starts as a vertical sheet in front of the door, the gripper pinches it near its
inner top corner, lets it hang, carries it in through the opening to a random depth and releases;
the trailing part drapes over the door's lower rim (paper 001's "cloth partially hanging out").

Settled: over a 0.5 s window the 99th percentile of vertex displacements is below 8 mm and their
mean below 2 mm, within ``max_settle_s`` (choice: contacts and plastic hinges keep relaxing, a
settled bath-towel pile still creeps at a mean ~1.5 mm/s, so "no motion at all" never comes).

Rejections, counted by reason: ``unstable`` (NaN / bad accelerations), ``not_settled``,
``over_wall`` (bin: a vertex outside the inner footprint, i.e. on or over a wall; a pile higher than
the rim but inside is kept), ``off_table`` (table: a vertex below the top or beyond an edge),
``not_hanging_out`` (washer: cloth entirely inside or entirely outside the drum).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cloth import ClothSpec, material_uv
from .geometry import rot_z, transform
from .physics import ClothSim, SimParams
from .scenes import Scene

REJECT_REASONS = ("unstable", "not_settled", "over_wall", "off_table", "not_hanging_out")


@dataclass
class CrumpleParams:
    cycles: int = 1
    hang_s: float = 0.8
    carry_s: float = 0.8
    release_height_m: tuple[float, float] = (0.0, 0.15)  # gripper above the rim / table top
    pinch_radius_factor: float = 1.1   # pinch vertices within this many grid spacings of the point
    settle_window_s: float = 0.5
    settle_max_disp_m: float = 0.008
    settle_mean_disp_m: float = 0.002
    max_settle_s: float = 6.0
    between_cycles_settle_s: float = 1.5


@dataclass
class CrumpleResult:
    settled: bool
    reason: str              # "ok" or one of REJECT_REASONS
    vertices: np.ndarray     # (V, 3) world, final state
    plastic: np.ndarray      # mjData.plastic at the end (bending plastic state: the creases)
    sim_time_s: float
    wall_time_s: float
    final_max_speed_m_s: float


def _near(verts: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    d = np.linalg.norm(verts - center, axis=1)
    ids = np.nonzero(d <= radius)[0]
    return ids[np.argsort(d[ids])]


def _hang_height(spec: ClothSpec) -> float:
    return float(np.hypot(spec.size_x_m, spec.size_y_m)) + 0.05


def _pinch_random(sim: ClothSim, rng: np.random.Generator, params: CrumpleParams, g: int = 0) -> int:
    verts = sim.vertices()
    v = int(rng.integers(len(verts)))
    sim.set_gripper(g, verts[v], np.eye(3))
    return sim.pinch(g, _near(verts, verts[v], params.pinch_radius_factor * max(sim.spec.spacing_m)))


def crumple_into(sim: ClothSim, rng: np.random.Generator, params: CrumpleParams) -> None:
    """Drive the pinch-lift-rotate-drop cycles for a bin or table scene."""
    sc, spec = sim.scene, sim.spec
    hang = _hang_height(spec)
    top = sc.drop_center_world[2]
    sim.place_flat(sc.drop_center_world + [0, 0, hang + 0.1], rng.uniform(-np.pi, np.pi))
    for cycle in range(params.cycles):
        _pinch_random(sim, rng, params)
        p, _ = sim.gripper_pose(0)
        sim.move_grippers({0: (np.array([p[0], p[1], top + hang + 0.1]), None)}, 0.4)
        sim.step(params.hang_s)
        off = np.r_[rng.uniform(-1, 1, 2) * sc.drop_half_extent_m, 0.0]
        yaw = rng.uniform(-np.pi, np.pi)
        c = sc.drop_center_world
        target = np.array([c[0] + off[0], c[1] + off[1], top + hang + 0.1])
        sim.move_grippers({0: (target, rot_z(yaw))}, params.carry_s)
        # lower at 0.5 m/s, the hanging part piling up on the support, to the release height
        p, _ = sim.gripper_pose(0)
        z_release = top + rng.uniform(*params.release_height_m)
        down = max(0.0, p[2] - z_release)
        sim.move_grippers({0: (p - [0, 0, down], None)}, max(0.2, down / 0.5))
        sim.release(0)
        if cycle < params.cycles - 1:
            sim.step(params.between_cycles_settle_s)


def hang_into_washer(sim: ClothSim, rng: np.random.Generator, params: CrumpleParams) -> None:
    sc, spec = sim.scene, sim.spec
    w = sc.params["washer"]
    T = sc.T_world_object
    zc, r = w["door_center_height_m"], w["door_radius_m"]
    # the cloth starts as a vertical sheet in the washer's x-z plane in front of the door (clear of the
    # open door on the +y side): long side horizontal along x from 6 cm in front of the panel, top edge
    # 5 cm above the door centre; pinch near its inner top corner
    long_, short = max(spec.size_x_m, spec.size_y_m), min(spec.size_x_m, spec.size_y_m)
    uv = material_uv(spec)
    along = uv[:, 1] * spec.size_y_m if spec.size_y_m >= spec.size_x_m else uv[:, 0] * spec.size_x_m
    down = uv[:, 0] * spec.size_x_m if spec.size_y_m >= spec.size_x_m else uv[:, 1] * spec.size_y_m
    top = zc + 0.05
    y0 = rng.uniform(-0.05, 0.0)
    cos_a = min(1.0, (top - 0.02) / short)  # tilt the sheet toward -y where it is taller than the door
    sin_a = np.sqrt(1.0 - cos_a**2)
    local = np.stack([0.06 + along, y0 - down * sin_a, top - down * cos_a], axis=1)
    sim.set_vertices(transform(T, local))
    verts = sim.vertices()
    corner = (along < 0.25 * long_) & (down < 0.2 * short)
    v = int(rng.choice(np.nonzero(corner)[0]))
    sim.set_gripper(0, verts[v], np.eye(3))
    sim.pinch(0, _near(verts, verts[v], params.pinch_radius_factor * max(spec.spacing_m)))
    sim.step(params.hang_s)
    # into the drum through the opening, at door-centre height, to a random depth
    depth = rng.uniform(0.10, 0.30)
    y = rng.uniform(-0.4, 0.4) * r
    inside = transform(T, np.array([[-depth, y, zc + rng.uniform(-0.3, 0.3) * r]]))[0]
    sim.move_grippers({0: (inside, None)}, params.carry_s * 2)
    sim.release(0)


def reject_reason(sim: ClothSim) -> str:
    """Why the final state is unusable, or "ok" (see module docstring)."""
    return state_reject_reason(sim.scene, sim.vertices())


def state_reject_reason(sc: Scene, v: np.ndarray) -> str:
    """``reject_reason`` of cloth vertices ``v`` (world) in scene ``sc``."""
    T = sc.T_world_object
    local = (v - T[:3, 3]) @ T[:3, :3]
    if sc.kind == "bin":
        hx, hy, hz = np.array(sc.params["inner_size_m"]) / 2
        if np.any(np.abs(local[:, 0]) > hx) or np.any(np.abs(local[:, 1]) > hy):
            return "over_wall"
    elif sc.kind == "table":
        hx, hy = np.array(sc.params["top_size_m"]) / 2
        if np.any(local[:, 2] < -0.01) or np.any(np.abs(local[:, 0]) > hx) or np.any(np.abs(local[:, 1]) > hy):
            return "off_table"
    elif sc.kind == "washer":
        t = sc.params["washer"]["panel_thickness_m"]
        if not (np.any(local[:, 0] < -t) and np.any(local[:, 0] > 0.02)):
            return "not_hanging_out"
    return "ok"


def settle_and_judge(sim: ClothSim, params) -> tuple[bool, str]:
    """Settle (``params.settle_*``, ``max_settle_s``), then judge: ``unstable``, ``not_settled`` or
    ``reject_reason``'s verdict (empty when the scene is kept)."""
    settled = sim.settle(params.settle_window_s, params.settle_max_disp_m, params.settle_mean_disp_m,
                         params.max_settle_s)
    if not sim.ok():
        return settled, "unstable"
    if not settled:
        return settled, "not_settled"
    return settled, reject_reason(sim)


def crumple(scene: Scene, spec: ClothSpec, seed: int, params: CrumpleParams = CrumpleParams(),
            sim_params: SimParams = SimParams()) -> tuple[ClothSim, CrumpleResult]:
    """Build the world, run the process for ``scene.kind`` from ``seed``, settle and judge it."""
    rng = np.random.default_rng([seed, 2])
    sim = ClothSim(scene, spec, sim_params)
    if scene.kind == "washer":
        hang_into_washer(sim, rng, params)
    else:
        crumple_into(sim, rng, params)
    settled, reason = settle_and_judge(sim, params)
    speeds = sim.vertex_speeds()
    res = CrumpleResult(settled=settled, reason=reason, vertices=sim.vertices(), plastic=sim.plastic_state(),
                        sim_time_s=sim.sim_time_s, wall_time_s=sim.wall_time_s,
                        final_max_speed_m_s=float(np.nan_to_num(speeds.max(), nan=np.inf)))
    return sim, res
