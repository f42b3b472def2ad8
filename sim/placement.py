"""Towels placed on a table the way a person lays one down, then folded 0-2 times.

The paper's data set (hem detection, paper 000) is one hand towel *placed* on a table with variously
changed shape: mostly spread, hems visible. The crumple of ``sim.crumple`` gives piles instead; this
process gives placements like the paper's:

1. **Hold**: the flat cloth is held in the air at one point (a corner or a point on an edge) or two
   points (two adjacent corners, or two points of one edge at least half its length apart), the two
   grippers drawn together to ``hold_spread`` of the points' flat distance; the cloth hangs for
   ``hang_s``.
2. **Lay**: the grippers start with the lowest point of the hanging cloth ``touch_clearance_m`` above
   the table top and move down to ``release_height_m`` above it while moving sideways (horizontal
   direction ``d`` at ``side_speed_m_s``, travel ``travel_factor`` x the hanging length): the part on
   the table stays behind by friction, so the cloth is laid out along ``d``. The laid-out footprint is
   centred on the table's drop point (plus a jitter within ``drop_half_extent_m``); ``d`` is within
   ``direction_spread_rad`` of the table's long axis (either sign), so a bath towel fits on the top.
3. **Release**, then 0-2 **fold moves** (``fold_count_p``) from a small family, each a pinch of the
   lying cloth, an arc over and a release on the current vertex positions:
   ``half_fold`` (both corners of one edge onto the opposite edge's corners, ``half_fold_fraction`` of
   the way), ``corner_flap`` (one corner toward the cloth's centre, ``corner_flap_fraction``),
   ``edge_flap`` (both corners of one edge toward the opposite edge, ``edge_flap_fraction``); every
   target gets a horizontal Gaussian jitter ``fold_jitter_m``.
4. **Settle** and judge as ``sim.crumple`` does (same settle test, same rejection reasons).

``PlacementResult.drawn`` records what was drawn: the grasp (kind, vertex ids, material coordinates),
the sideways direction and speed, the travel, and every fold move with its vertices and targets.
Everything is drawn from ``numpy.random.default_rng([seed, 2])``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .cloth import ClothSpec, corner_vertex_ids, material_uv
from .crumple import settle_and_judge
from .geometry import projected_area_m2
from .physics import PINCH_SLOTS, ClothSim, SimParams
from .scenes import Scene

PLACEMENTS = ("crumpled", "placed")
GRASP_KINDS = ("one_corner", "one_edge_point", "two_corners", "two_edge_points")
FOLD_KINDS = ("half_fold", "corner_flap", "edge_flap")
# corner pairs of the four edges (corner ids of sim.cloth.corner_vertex_ids) and the opposite edge,
# corner by corner (a -> a', b -> b')
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0))
OPPOSITE = {(0, 1): (3, 2), (1, 2): (0, 3), (2, 3): (1, 0), (3, 0): (2, 1)}


@dataclass
class PlacementParams:
    grasp_p: tuple[float, ...] = (0.05, 0.05, 0.55, 0.35)      # probabilities of GRASP_KINDS
    hold_spread: tuple[float, float] = (0.9, 1.0)              # two-point hold: gripper gap / flat distance
    hang_s: float = 0.5
    hang_tilt_rad: float = 0.3          # the held sheet's start tilt out of the vertical, at most
    touch_clearance_m: float = 0.02      # lowest hanging point above the top when the lay starts
    release_height_m: tuple[float, float] = (0.01, 0.05)       # grippers above the top at release
    side_speed_m_s: tuple[float, float] = (0.3, 0.6)           # horizontal speed while lowering
    travel_factor: tuple[float, float] = (1.0, 1.3)            # horizontal travel / hanging length
    lay_overshoot_m: float = 0.15        # the laid cloth reaches about this far beyond the release point
    direction_spread_rad: float = 0.6    # sideways direction within this of the table's long axis
    fold_count_p: tuple[float, ...] = (0.3, 0.45, 0.25)        # probabilities of 0, 1, 2 fold moves
    fold_p: tuple[float, ...] = (0.4, 0.3, 0.3)                # probabilities of FOLD_KINDS
    half_fold_fraction: tuple[float, float] = (0.85, 1.0)
    corner_flap_fraction: tuple[float, float] = (0.4, 0.9)
    edge_flap_fraction: tuple[float, float] = (0.15, 0.4)
    fold_jitter_m: float = 0.02
    fold_lift_m: float = 0.03            # arc apex above half the fold distance
    fold_speed_m_s: float = 0.25         # along the arc
    fold_release_height_m: float = 0.02  # grippers above their start height at release
    between_moves_s: float = 0.4         # let the cloth drop before the next move
    pinch_radius_factor: float = 1.1     # pinch vertices within this many grid spacings of the point
    settle_window_s: float = 0.5
    settle_max_disp_m: float = 0.008
    settle_mean_disp_m: float = 0.002
    max_settle_s: float = 6.0


@dataclass
class PlacementResult:
    settled: bool
    reason: str              # "ok" or one of sim.crumple.REJECT_REASONS
    vertices: np.ndarray     # (V, 3) world, final state
    plastic: np.ndarray      # mjData.plastic at the end
    sim_time_s: float
    wall_time_s: float
    final_max_speed_m_s: float
    area_share: float        # top-down projected area / flat area (1 = fully spread, ~0.5 = folded in half)
    drawn: dict = field(default_factory=dict)


def top_area_share(spec: ClothSpec, vertices: np.ndarray, faces: np.ndarray, cell_m: float = 0.005) -> float:
    """Top-down projected area of the cloth (world x, y; layers counted once) / its flat area."""
    return projected_area_m2(vertices[:, :2], faces, cell_m) / spec.area_m2


def _near(verts: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    d = np.linalg.norm(verts - center, axis=1)
    ids = np.nonzero(d <= radius)[0]
    return ids[np.argsort(d[ids])][:PINCH_SLOTS]


def _edge_vertex_ids(spec: ClothSpec, edge: tuple[int, int]) -> np.ndarray:
    """Vertex ids along ``edge`` (corner ids), from its first corner to its second."""
    nx, ny = spec.count_x, spec.count_y
    ix = {0: 0, 1: nx - 1, 2: nx - 1, 3: 0}
    iy = {0: 0, 1: 0, 2: ny - 1, 3: ny - 1}
    a, b = edge
    n = max(abs(ix[b] - ix[a]), abs(iy[b] - iy[a])) + 1
    xs = np.linspace(ix[a], ix[b], n).round().astype(int)
    ys = np.linspace(iy[a], iy[b], n).round().astype(int)
    return xs * ny + ys


def draw_grasp(spec: ClothSpec, rng: np.random.Generator, params: PlacementParams) -> tuple[str, list[int]]:
    """The hold: (kind, vertex ids) of one or two points on the cloth's border."""
    kind = GRASP_KINDS[int(rng.choice(len(GRASP_KINDS), p=params.grasp_p))]
    corners = corner_vertex_ids(spec)
    edge = EDGES[int(rng.integers(4))]
    if kind == "one_corner":
        return kind, [int(corners[int(rng.integers(4))])]
    if kind == "two_corners":
        return kind, [int(corners[edge[0]]), int(corners[edge[1]])]
    ids = _edge_vertex_ids(spec, edge)
    if kind == "one_edge_point":
        return kind, [int(ids[int(rng.integers(1, len(ids) - 1))])]
    n = len(ids)
    gap = int(rng.integers(int(np.ceil(0.5 * (n - 1))), n))     # at least half the edge apart
    i0 = int(rng.integers(0, n - gap))
    return kind, [int(ids[i0]), int(ids[i0 + gap])]


def lay_down(sim: ClothSim, rng: np.random.Generator, params: PlacementParams) -> dict:
    """Hold, hang, lower while moving sideways, release (steps 1-3 of the module docstring, without
    the folds). Returns what was drawn."""
    sc, spec = sim.scene, sim.spec
    top = sc.support_z_m
    kind, vids = draw_grasp(spec, rng, params)
    # the cloth starts hanging as a sheet below the grip line (along e, chosen below), tilted by a small random
    # angle about it out of the vertical so it swings a little, as a held towel does
    uv = material_uv(spec)
    flat = np.stack([uv[:, 0] * spec.size_x_m, uv[:, 1] * spec.size_y_m], axis=1)
    grip_flat = flat[vids]
    if len(vids) == 2:
        a_hat = grip_flat[1] - grip_flat[0]
        flat_dist = float(np.linalg.norm(a_hat))
        a_hat = a_hat / flat_dist
        c = grip_flat.mean(axis=0)
        b_hat = np.array([-a_hat[1], a_hat[0]])
        if np.mean((flat - c) @ b_hat) < 0:
            b_hat = -b_hat
    else:
        flat_dist = 0.0
        c = grip_flat[0]
        b_hat = flat.mean(axis=0) - c
        b_hat = b_hat / np.linalg.norm(b_hat)
        a_hat = np.array([b_hat[1], -b_hat[0]])
    sa, sb = (flat - c) @ a_hat, (flat - c) @ b_hat
    hang_est = float(sb.max())
    spread = rng.uniform(*params.hold_spread) if len(vids) == 2 else 1.0
    # sideways direction d: the laid cloth spans about hang_est along d and its width (sa) across it;
    # its longer extent goes along the table's longer side
    R_t = sc.T_world_object[:3, :3]
    top_size = sc.params.get("top_size_m", [1.0, 1.0])
    long_axis, short_axis = (R_t[:, 1], R_t[:, 0]) if top_size[1] >= top_size[0] else (R_t[:, 0], R_t[:, 1])
    width = float(sa.max() - sa.min()) * (spread if len(vids) == 2 else 1.0)
    base = long_axis if hang_est >= width else short_axis
    ang = np.arctan2(base[1], base[0]) + rng.uniform(-1, 1) * params.direction_spread_rad
    ang += np.pi * int(rng.integers(2))
    d = np.array([np.cos(ang), np.sin(ang), 0.0])
    e = np.array([-d[1], d[0], 0.0])                     # the grip line, across the motion
    tilt = rng.uniform(-1, 1) * params.hang_tilt_rad
    down = np.array([0.0, 0.0, -1.0]) * np.cos(tilt) - d * np.sin(tilt)
    local = sa[:, None] * e + sb[:, None] * down
    travel = hang_est * rng.uniform(*params.travel_factor)
    jitter = np.r_[rng.uniform(-1, 1, 2) * sc.drop_half_extent_m * 0.5, 0.0]
    centre = sc.drop_center_world + jitter
    start = centre - d * (travel + params.lay_overshoot_m) / 2   # centre the footprint, not the travel
    z0 = top + hang_est + params.touch_clearance_m + 0.02
    sim.set_vertices(local + [start[0], start[1], z0])
    verts = sim.vertices()
    pos = verts[vids]
    r = params.pinch_radius_factor * max(spec.spacing_m)
    per = PINCH_SLOTS if len(vids) == 1 else PINCH_SLOTS // 2
    for g, v in enumerate(vids):
        sim.set_gripper(g, pos[g], np.eye(3))
        sim.pinch(g, _near(verts, verts[v], r)[:per])
    mid = pos.mean(axis=0)
    targets = {g: (mid + (pos[g] - mid) * spread, None) for g in range(len(vids))}
    sim.move_grippers(targets, 0.3)
    sim.step(params.hang_s)
    v = sim.vertices()
    gz = sim.gripper_pose(0)[0][2]
    hang = float(gz - v[:, 2].min())
    # start the lay with the lowest point just above the top
    lift = (top + params.touch_clearance_m) - v[:, 2].min()
    speed = rng.uniform(*params.side_speed_m_s)
    z_rel = rng.uniform(*params.release_height_m)
    t = travel / speed
    p_now = {g: sim.gripper_pose(g)[0] for g in range(len(vids))}
    sim.move_grippers({g: (p + [0, 0, lift], None) for g, p in p_now.items()}, 0.2)
    p_now = {g: sim.gripper_pose(g)[0] for g in range(len(vids))}
    down = {g: top + z_rel - p[2] for g, p in p_now.items()}
    sim.move_grippers({g: (p + d * travel + [0, 0, down[g]], None) for g, p in p_now.items()}, t)
    for g in range(len(vids)):
        sim.release(g)
    uvl = material_uv(spec)[vids].tolist()
    return {"grasp": {"kind": kind, "vertex_ids": vids, "uv": uvl, "hold_spread": round(float(spread), 4),
                      "flat_distance_m": round(flat_dist, 4)},
            "direction_world": d[:2].round(4).tolist(), "side_speed_m_s": round(float(speed), 4),
            "travel_m": round(float(travel), 4), "hanging_length_m": round(hang, 4),
            "release_height_m": round(float(z_rel), 4), "lay_s": round(float(t), 3),
            "centre_world": centre.round(4).tolist()}


def fold_move(sim: ClothSim, rng: np.random.Generator, params: PlacementParams, kind: str) -> dict:
    """One fold move of ``kind`` (FOLD_KINDS) on the lying cloth; returns what was drawn."""
    spec = sim.spec
    corners = corner_vertex_ids(spec)
    verts = sim.vertices()
    if kind == "corner_flap":
        c = int(rng.integers(4))
        vids = [int(corners[c])]
        f = rng.uniform(*params.corner_flap_fraction)
        tgt = [verts[vids[0]] + f * (verts.mean(axis=0) - verts[vids[0]])]
    else:
        edge = EDGES[int(rng.integers(4))]
        opp = OPPOSITE[edge]
        vids = [int(corners[edge[0]]), int(corners[edge[1]])]
        rng_f = params.half_fold_fraction if kind == "half_fold" else params.edge_flap_fraction
        f = rng.uniform(*rng_f)
        tgt = [verts[v] + f * (verts[int(corners[o])] - verts[v]) for v, o in zip(vids, opp)]
    tgt = [t + np.r_[rng.normal(0, params.fold_jitter_m, 2), 0.0] for t in tgt]
    r = params.pinch_radius_factor * max(spec.spacing_m)
    per = PINCH_SLOTS if len(vids) == 1 else PINCH_SLOTS // 2
    start = [verts[v].copy() for v in vids]
    for g, v in enumerate(vids):
        sim.set_gripper(g, start[g], np.eye(3))
        sim.pinch(g, _near(verts, verts[v], r)[:per])
    dist = max(float(np.linalg.norm((t - s)[:2])) for s, t in zip(start, tgt))
    apex = dist / 2 + params.fold_lift_m
    half_s = max(0.25, (np.pi / 2 * dist / 2) / params.fold_speed_m_s)
    sim.move_grippers({g: ((s + t) / 2 + [0, 0, apex], None) for g, (s, t) in enumerate(zip(start, tgt))}, half_s)
    ends = [np.r_[t[:2], s[2] + params.fold_release_height_m] for s, t in zip(start, tgt)]
    sim.move_grippers({g: (p, None) for g, p in enumerate(ends)}, half_s)
    for g in range(len(vids)):
        sim.release(g)
    sim.step(params.between_moves_s)
    return {"kind": kind, "vertex_ids": vids, "fraction": round(float(f), 4),
            "targets_world": [np.round(t, 4).tolist() for t in tgt]}


def place(scene: Scene, spec: ClothSpec, seed: int, params: PlacementParams = PlacementParams(),
          sim_params: SimParams = SimParams()) -> tuple[ClothSim, PlacementResult]:
    """Build the world, lay the cloth on the table from ``seed``, fold, settle and judge it."""
    if scene.kind != "table":
        raise ValueError(f"placement 'placed' is for --scene table, not {scene.kind!r}")
    rng = np.random.default_rng([seed, 2])
    sim = ClothSim(scene, spec, sim_params)
    drawn = lay_down(sim, rng, params)
    sim.step(params.between_moves_s)
    n_folds = int(rng.choice(len(params.fold_count_p), p=params.fold_count_p))
    drawn["folds"] = []
    for _ in range(n_folds):
        kind = FOLD_KINDS[int(rng.choice(len(FOLD_KINDS), p=params.fold_p))]
        drawn["folds"].append(fold_move(sim, rng, params, kind))
    settled, reason = settle_and_judge(sim, params)
    v = sim.vertices()
    speeds = sim.vertex_speeds()
    share = top_area_share(spec, v, sim.faces) if np.all(np.isfinite(v)) else 0.0
    res = PlacementResult(settled=settled, reason=reason, vertices=v, plastic=sim.plastic_state(),
                          sim_time_s=sim.sim_time_s, wall_time_s=sim.wall_time_s,
                          final_max_speed_m_s=float(np.nan_to_num(speeds.max(), nan=np.inf)),
                          area_share=round(float(share), 4), drawn=drawn)
    return sim, res
