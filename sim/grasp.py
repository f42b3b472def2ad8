"""Physics grasp check: pinch the settled cloth at one or two gripper poses, lift, (spread), judge.

Gripper model: ``geometry.gripper.ParallelGripper`` (``GraspCheckParams.gripper``). A pose ``T`` (4x4,
world) has its fingertip centre at ``p = T[:3, 3]``, x = sliding axis (along the hem / wrinkle), z =
approach direction, y = the direction the jaws close along. Each pad is ``pad_width_m`` (2 cm) along x,
``finger_thickness_m`` (8 mm) along y and ``pad_length_m`` (3 cm) along z back from the tip; open,
the inner pad faces are ``opening_m`` (4 cm) apart, centred on ``p``.

Pinch rule (``pinch_analysis``; all distances along the approach z measured from ``p``):

1. On the cloth: ``p`` within ``on_cloth_tol_m`` (1.5 cm) of the cloth mesh, else ``off_cloth``.
2. Approach: the open gripper travels along +z from far behind ``p`` (``approach_standoff_m``, 0.3 m).
   The fingertips stop at the first of
   - ``max_insertion_m`` (2 cm) beyond ``p`` (a limited fingertip depth below the surface point),
   - ``static_clearance_m`` (1 mm) short of static geometry (bin floor, walls and rim, table) under
     either pad: rays cast along z over each pad's footprint; a pad landing on a wall's rim stops the
     whole gripper there (the jaws are rigid),
   - ``cloth_compression_m`` (4 mm) into the cloth under either pad (fabric under a pad is soft, but a
     pile does not let fingers sink in freely: a force-limited descent stops after a few mm).
3. Close: the jaws close along y and squeeze whatever fabric is between the pads above the tips. The
   pinch holds if either
   - a fold: the cloth surface between the pads (|x| <= width / 2, |y| <= opening / 2) rises at least
     the gripper's ``min_fold_height_m`` (1 cm) above the fingertips: a wrinkle or fold the pads can close on (the
     pads' lower edge is rounded: material flush with the tips slides out beneath them), or
   - an edge: a free edge of the cloth (a mesh boundary edge) crosses the gap between the pads at
     more than ``min_edge_angle_rad`` (45 deg) to y and lies at least ``edge_catch_m`` (1.5 mm) above
     the tips: a closing finger running under its level pushes the edge against the other pad (the
     hem / corner pinch of paper 000).
   Flat cloth has no fold and no edge between the pads: the tips stop on the support (or 4 mm into the
   cloth) level with the fabric, and closing slides over it: ``no_fold_between_fingers``. If the pads
   are stopped by static geometry before the tips get down to the fabric under the gap, the reason is
   ``fingers_blocked``. Across a ridge the pads land on the crest and nothing rises between them.
   The rule is judged on the continuous cloth surface (triangles sampled every ``sample_spacing_m``,
   3 mm; the simulated mesh's 1.5-2.8 cm edges are far coarser than a pad).
4. Weld (no slip): only fabric squeezed between the pads is attached, i.e. the cloth vertices of the
   triangles whose surface is between the pads at least ``edge_catch_m`` above the tips (fold) or of the
   boundary edges caught (edge), nearest the fingertip centre first, at most ``sim.physics.PINCH_SLOTS``,
   rigidly to the gripper's mocap body with ``connect`` equality constraints where they are (the
   jaws close on them without dragging cloth in). Coulomb friction does not depend on the pad area and
   a 10-20 N squeeze holds far more than a towel weighs (3.4 N for the bath towel), so squeezed fabric
   is taken as held; fabric not squeezed is never attached. If any pose fails the rule, nothing is
   simulated: the outcome carries the first failure as ``reason`` and ``lifted`` / ``fabric_held``
   False, and ``pinch`` the per-pose analysis.

Motion. One pose: pinch, lift straight up until the cloth can hang free (pinch point to
``support + cloth diagonal + 0.1 m``), hold. Two poses: pinch both, lift both to that height, then
spread them apart horizontally (symmetrically about their midpoint, along the line between them)
until their distance is ``spread_fraction`` (0.95) of the distance between the nearest pinched
material points on the flat cloth, or until the cloth is taut (a pinched vertex lags its anchor by
more than ``taut_error_m`` = 5 mm; then back off 1 cm: a force-limited spread), hold.

Outcome. ``lifted``: every gripper pinched and the pinched vertices ended within 1 cm of their anchors.
``held_fraction``: fraction of cloth vertices hanging free (more than 1 cm above the support and in
contact with no static geometry); ``fabric_held``: held_fraction >= 0.98. For two poses ``coverage`` =
area of the cloth seen from the side (projected on the vertical plane through both grippers,
rasterised at 5 mm) / flat area, and ``width_m`` = the cloth's extent along the gripper line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from geometry.gripper import ParallelGripper
from geometry.raycast import RayCaster

from .cloth import ClothSpec, material_uv
from .geometry import merge_convex_parts, projected_area_m2
from .physics import PINCH_SLOTS, ClothSim, SimParams
from .scenes import scene_from_meta


@dataclass
class GraspCheckParams:
    gripper: ParallelGripper = field(default_factory=ParallelGripper)
    cloth_compression_m: float = 0.004
    static_clearance_m: float = 0.001
    edge_catch_m: float = 0.0015
    min_edge_angle_rad: float = float(np.deg2rad(45.0))
    sample_spacing_m: float = 0.003
    on_cloth_tol_m: float = 0.015
    lift_s: float = 1.2
    spread_s: float = 1.0
    hold_s: float = 1.0
    spread_fraction: float = 0.95
    taut_error_m: float = 0.005
    coverage_cell_m: float = 0.005


@dataclass
class PinchAnalysis:
    """What the pinch rule saw at one pose (distances along the approach from the pose origin)."""
    vertex_ids: np.ndarray        # welded vertices, nearest the fingertip centre first
    reason: str                   # "ok", "off_cloth", "no_fold_between_fingers", "fingers_blocked"
    tip_depth_m: float = float("nan")       # where the fingertips stopped (+ = beyond the pose origin)
    stopped_by: str = ""                    # "insertion", "static", "cloth"
    fold_height_m: float = 0.0              # highest fabric between the pads above the tips
    edge_caught: bool = False
    distance_to_cloth_m: float = float("nan")


@dataclass
class GraspOutcome:
    pinched: list                 # per pose: the pinch rule held
    pinched_vertices: list        # per pose: attached vertex ids
    lifted: bool
    fabric_held: bool
    held_fraction: float
    coverage: float | None = None
    width_m: float | None = None
    reason: str = "ok"            # "ok", "off_cloth", "no_fold_between_fingers", "fingers_blocked", "unstable"
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    pinch: list = field(default_factory=list)   # per pose: PinchAnalysis


def scene_arrays(scene) -> tuple[dict, dict]:
    """(arrays, meta) of a scene given as a stored ``.npz`` path, an (arrays, meta) pair or a
    ``SceneSample``: what every check here takes as ``scene``."""
    if isinstance(scene, (str, Path)):
        from .dataset import load_sample
        return load_sample(scene)
    if isinstance(scene, tuple):
        return scene
    return scene.arrays, scene.meta  # SceneSample


def static_raycaster(scene) -> RayCaster:
    """Ray caster of a ``sim.scenes.Scene``'s static parts (floor, bin, table, washer)."""
    return RayCaster([merge_convex_parts(scene.parts)])


def _surface_samples(verts: np.ndarray, faces: np.ndarray, centre: np.ndarray, radius_m: float,
                     spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ~``spacing_m`` on the triangles near ``centre`` and the triangle of each point."""
    tri = verts[faces]                                            # (F, 3, 3)
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    near = np.nonzero(np.linalg.norm(tri.mean(axis=1) - centre, axis=1) <= radius_m + edge)[0]
    if len(near) == 0:
        return np.zeros((0, 3)), np.zeros(0, int)
    n = max(1, int(np.ceil(edge[near].max() / spacing_m)))
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    b1, b2 = i[keep] / n, j[keep] / n
    b = np.stack([1 - b1 - b2, b1, b2], axis=1)                   # (S, 3) barycentric
    pts = np.einsum("sk,fkd->fsd", b, tri[near]).reshape(-1, 3)
    return pts, np.repeat(near, len(b))


def _boundary_edges(faces: np.ndarray) -> np.ndarray:
    """(E, 2) vertex pairs of the edges used by exactly one triangle (the cloth's free edges)."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    return uniq[count == 1]


def pinch_analysis(T: np.ndarray, verts: np.ndarray, faces: np.ndarray, p: GraspCheckParams,
                   static=None) -> PinchAnalysis:
    """The pinch rule of the module docstring at pose ``T`` on the cloth mesh ``verts``, ``faces``;
    ``static``: the static world as a ``geometry.raycast.RayCaster``, a ``(vertices, faces)`` mesh or a
    ``sim.scenes.Scene`` (None: nothing static, only the cloth stops the fingers)."""
    T = np.asarray(T, float)
    verts, faces = np.asarray(verts, float), np.asarray(faces, np.int64)
    pos, X, Y, Z = T[:3, 3], T[:3, 0], T[:3, 1], T[:3, 2]
    cloth_rs = RayCaster([(verts, faces)])
    dist = float(cloth_rs.distance(pos[None])[0])
    if dist > p.on_cloth_tol_m:
        return PinchAnalysis(np.zeros(0, int), "off_cloth", distance_to_cloth_m=dist)
    if static is not None and not isinstance(static, RayCaster):
        static = static_raycaster(static) if hasattr(static, "parts") else RayCaster([static])
    # 2. approach: rays along z over both pads' footprints, from the standoff
    g = p.gripper
    half_gap = g.half_gap_m
    foot = g.pad_footprint(5, 3)
    origins = pos + np.outer(foot[:, 0], X) + np.outer(foot[:, 1], Y) - g.approach_standoff_m * Z
    stops = {"insertion": g.max_insertion_m}
    t_cloth = cloth_rs.first_hit(origins, Z)
    if np.isfinite(t_cloth).any():
        stops["cloth"] = float(t_cloth[np.isfinite(t_cloth)].min()) - g.approach_standoff_m + p.cloth_compression_m
    if static is not None:
        t_static = static.first_hit(origins, Z)
        if np.isfinite(t_static).any():
            stops["static"] = float(t_static[np.isfinite(t_static)].min()) - g.approach_standoff_m - p.static_clearance_m
    stopped_by = min(stops, key=stops.get)
    tip = stops[stopped_by]
    # 3. close: the fabric between the pads, above the tips
    reach = np.hypot(half_gap + g.finger_thickness_m, g.pad_width_m)
    pts, tri_of = _surface_samples(verts, faces, pos, reach, p.sample_spacing_m)
    o = pts - pos
    ox, oy, oz = o @ X, o @ Y, o @ Z
    column = g.in_gap(ox, oy)
    gap = g.between_pads(ox, oy, oz, tip)
    height = tip - oz
    fold_height = float(height[gap].max()) if gap.any() else 0.0
    squeezed = gap & (height >= p.edge_catch_m)
    ids = np.unique(faces[tri_of[squeezed]].ravel()) if fold_height >= g.min_fold_height_m else np.zeros(0, int)
    # edges: sample the free edges crossing the gap
    be = _boundary_edges(faces)
    edge_caught = False
    if len(be):
        a, b = verts[be[:, 0]], verts[be[:, 1]]
        d = b - a
        length = np.linalg.norm(d, axis=1)
        near = np.nonzero(np.minimum(np.linalg.norm(a - pos, axis=1), np.linalg.norm(b - pos, axis=1))
                          <= reach + length)[0]
        if len(near):
            n = max(1, int(np.ceil(length[near].max() / p.sample_spacing_m)))
            s = np.linspace(0.0, 1.0, n + 1)
            q = a[near, None, :] + s[None, :, None] * d[near, None, :] - pos       # (E, n+1, 3)
            qx, qy, qz = q @ X, q @ Y, q @ Z
            crossing = np.abs((d[near] / np.maximum(length[near, None], 1e-12)) @ Y) <= np.cos(p.min_edge_angle_rad)
            inside = g.between_pads(qx, qy, qz, tip, clearance_m=p.edge_catch_m)
            caught = near[inside.any(axis=1) & crossing]
            if len(caught):
                edge_caught = True
                ids = np.union1d(ids, be[caught].ravel())
    if len(ids) == 0:
        under = oz[column]
        blocked = stopped_by == "static" and (len(under) == 0 or tip < under.min() - p.edge_catch_m)
        return PinchAnalysis(np.zeros(0, int), "fingers_blocked" if blocked else "no_fold_between_fingers",
                             tip, stopped_by, fold_height, False, dist)
    ids = ids[np.argsort(np.linalg.norm(verts[ids] - (pos + tip * Z), axis=1))]
    return PinchAnalysis(ids[:PINCH_SLOTS], "ok", tip, stopped_by, fold_height, edge_caught, dist)


def pinch_vertices(T: np.ndarray, verts: np.ndarray, faces: np.ndarray,
                   p: GraspCheckParams, static=None) -> tuple[np.ndarray, str]:
    """Vertex ids the gripper at ``T`` pinches (nearest first) and "ok", or an empty array and why
    (the rule of ``pinch_analysis``; ``static`` as there)."""
    a = pinch_analysis(T, verts, faces, p, static)
    return a.vertex_ids, a.reason


def side_coverage(verts: np.ndarray, faces: np.ndarray, a: np.ndarray, b: np.ndarray, cell_m: float) -> tuple[float, float]:
    """Area (m^2) of the cloth projected on the vertical plane through gripper points ``a``, ``b``,
    and the cloth's extent (m) along the horizontal line a -> b."""
    d = b - a
    d[2] = 0.0
    d /= max(np.linalg.norm(d), 1e-9)
    s = (verts - a) @ d
    z = verts[:, 2]
    area = projected_area_m2(np.stack([s, z], axis=1), faces, cell_m)
    return area, float(s.max() - s.min())


def _static_contact_vertices(sim: ClothSim) -> np.ndarray:
    """Boolean (V,) cloth vertices touching a static geom (flex-geom contacts)."""
    m, d = sim.model, sim.data
    touch = np.zeros(len(sim.vert_body), bool)
    for i in range(d.ncon):
        c = d.contact[i]
        if c.flex[0] >= 0 and c.geom[1] >= 0:
            vs = c.vert[0]
        elif c.flex[1] >= 0 and c.geom[0] >= 0:
            vs = c.vert[1]
        else:
            continue
        if vs >= 0:
            touch[vs] = True
        elif c.elem[0] >= 0 or c.elem[1] >= 0:
            e = c.elem[0] if c.elem[0] >= 0 else c.elem[1]
            touch[sim.faces[e]] = True
    return touch


def _max_anchor_error(sim: ClothSim, picks) -> float:
    """Largest distance (m) between a pinched vertex and its anchor on the gripper."""
    v = sim.vertices()
    err = 0.0
    for g, ids in enumerate(picks):
        gp, gq = sim.gripper_pose(g)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, gq)
        R = R.reshape(3, 3)
        for k, vid in enumerate(ids[:len(sim.eq_ids[g])]):
            anchor = gp + R @ sim.model.eq_data[sim.eq_ids[g][k], 3:6]
            err = max(err, float(np.linalg.norm(v[vid] - anchor)))
    return err


def spread_apart(sim: ClothSim, picks, material_distance_m: float, spread_fraction: float, spread_s: float,
                 taut_error_m: float) -> None:
    """Move two lifted grippers apart horizontally, about their midpoint, in ``spread_s`` (20 ms
    steps) until ``spread_fraction`` of the pinched points' distance on the cloth
    (``material_distance_m``); stop 1 cm back as soon as a pinched vertex leaves its anchor by more
    than ``taut_error_m`` (taut, as a force-limited spread would)."""
    a, b = sim.gripper_pose(0)[0], sim.gripper_pose(1)[0]
    mid = (a + b) / 2
    d = b - a
    d[2] = 0
    n = np.linalg.norm(d)
    d = d / n if n > 1e-6 else np.array([1.0, 0, 0])
    half0 = np.linalg.norm(b - a) / 2
    half1 = max(half0, spread_fraction * material_distance_m / 2)
    n_steps = max(1, int(round(spread_s / 0.02)))
    for i in range(1, n_steps + 1):
        h = half0 + (half1 - half0) * i / n_steps
        sim.set_gripper(0, mid - d * h)
        sim.set_gripper(1, mid + d * h)
        sim.step(0.02)
        if _max_anchor_error(sim, picks) > taut_error_m:
            h -= 0.01
            sim.set_gripper(0, mid - d * h)
            sim.set_gripper(1, mid + d * h)
            break


def check_grasp(scene, grasps_world: np.ndarray, params: GraspCheckParams = GraspCheckParams(),
                sim_params: SimParams = SimParams()) -> GraspOutcome:
    """Simulate pinching the settled cloth of ``scene`` (npz path, (arrays, meta) or SceneSample) at
    one or two poses ``grasps_world`` ((4, 4), (1, 4, 4) or (2, 4, 4)) and return the outcome."""
    arrays, meta = scene_arrays(scene)
    G = np.asarray(grasps_world, float).reshape(-1, 4, 4)
    if len(G) not in (1, 2):
        raise ValueError("check_grasp takes one or two poses")
    spec = ClothSpec(**meta["cloth"])
    sc = scene_from_meta(dict(meta, has_cloth=True))
    verts, faces = arrays["mesh_vertices"], arrays["mesh_faces"]
    static = static_raycaster(sc)
    analyses = [pinch_analysis(T, verts, faces, params, static) for T in G]
    picks = [a.vertex_ids for a in analyses]
    pinched = [len(p) > 0 for p in picks]
    bad = [a.reason for a in analyses if a.reason != "ok"]
    if bad:
        return GraspOutcome(pinched=pinched, pinched_vertices=[p.tolist() for p in picks], lifted=False,
                            fabric_held=False, held_fraction=0.0, reason=bad[0], vertices=verts, pinch=analyses)
    sim = ClothSim(sc, spec, sim_params)
    sim.set_vertices(verts, arrays.get("plastic"))
    for g, T in enumerate(G):
        sim.set_gripper(g, T[:3, 3], T[:3, :3])
        sim.pinch(g, picks[g])
    hang = float(np.hypot(spec.size_x_m, spec.size_y_m)) + 0.1
    z_lift = max(sc.support_z_m + hang, float(G[:, 2, 3].max()) + 0.1)
    sim.move_grippers({g: (np.r_[T[:2, 3], z_lift], None) for g, T in enumerate(G)}, params.lift_s)
    coverage = width = None
    if len(G) == 2:
        uv = material_uv(spec)
        size = np.array([spec.size_x_m, spec.size_y_m])
        mat_dist = np.linalg.norm((uv[picks[0][0]] - uv[picks[1][0]]) * size)
        spread_apart(sim, picks, mat_dist, params.spread_fraction, params.spread_s, params.taut_error_m)
    sim.step(params.hold_s)
    v = sim.vertices()
    ok = sim.ok()
    # pinched vertices still at their anchors?
    lifted = ok and _max_anchor_error(sim, picks) < 0.01
    free = (v[:, 2] > sc.support_z_m + 0.01) & ~_static_contact_vertices(sim)
    held = float(free.mean()) if ok else 0.0
    if len(G) == 2 and ok:
        area, width = side_coverage(v, faces, sim.gripper_pose(0)[0], sim.gripper_pose(1)[0], params.coverage_cell_m)
        coverage = area / spec.area_m2
    return GraspOutcome(pinched=pinched, pinched_vertices=[p.tolist() for p in picks], lifted=bool(lifted),
                        fabric_held=bool(lifted and held >= 0.98), held_fraction=held, coverage=coverage,
                        width_m=width, reason="ok" if ok else "unstable", vertices=v,
                        sim_time_s=sim.sim_time_s, wall_time_s=sim.wall_time_s, pinch=analyses)
