"""Physics grasp check: pinch the settled cloth at one or two gripper poses, lift, (spread), judge.

Pinch rule. A gripper pose ``T`` (4x4, world) has its fingertip centre at ``p = T[:3, 3]``, x = sliding
axis (along the hem / wrinkle), z = approach direction, y = the direction the jaws close along. The
pinch succeeds only if

1. the pose is on the cloth: ``p`` is within ``on_cloth_tol_m`` (1.5 cm) of the cloth surface
   (exact point-to-mesh distance), and
2. fabric lies between the fingers: at least one cloth vertex ``v`` has, with ``o = v - p``,
   ``|o . y| <= jaw_opening_m / 2`` (1 cm: between the jaws as they close), ``|o . x| <=
   finger_width_m / 2`` (1 cm: under the finger pads) and ``-pad_length_m <= o . z <= overreach_m`` (from
   2 cm behind the tips to 1 cm beyond them along the approach). Every layer of fabric in that box is
   pinched (a crumpled corner may give several).

Those vertices (nearest first, at most ``sim.physics.PINCH_SLOTS``) are then attached rigidly to the
gripper's mocap body with ``connect`` equality constraints where they are: the jaws close on them
without dragging cloth in. If any pose fails the rule, nothing is simulated: the outcome carries the first failure as
``reason`` and ``lifted`` / ``fabric_held`` False.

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
import open3d as o3d

from .cloth import ClothSpec, material_uv
from .physics import ClothSim, SimParams
from .scenes import make_scene


@dataclass
class GraspCheckParams:
    jaw_opening_m: float = 0.02
    finger_width_m: float = 0.02
    pad_length_m: float = 0.02
    overreach_m: float = 0.01
    on_cloth_tol_m: float = 0.015
    lift_s: float = 1.2
    spread_s: float = 1.0
    hold_s: float = 1.0
    spread_fraction: float = 0.95
    taut_error_m: float = 0.005
    coverage_cell_m: float = 0.005


@dataclass
class GraspOutcome:
    pinched: list                 # per pose: the pinch rule held
    pinched_vertices: list        # per pose: attached vertex ids
    lifted: bool
    fabric_held: bool
    held_fraction: float
    coverage: float | None = None
    width_m: float | None = None
    reason: str = "ok"            # "ok", "off_cloth", "no_fabric_between_fingers", "unstable"
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0


def _load(scene) -> tuple[dict, dict]:
    if isinstance(scene, (str, Path)):
        from .dataset import load_sample
        return load_sample(scene)
    if isinstance(scene, tuple):
        return scene
    return scene.arrays, scene.meta  # SceneSample


def pinch_vertices(T: np.ndarray, verts: np.ndarray, faces: np.ndarray,
                   p: GraspCheckParams) -> tuple[np.ndarray, str]:
    """Vertex ids the gripper at ``T`` pinches (nearest first) and "ok", or an empty array and why."""
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(verts.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    pos = T[:3, 3]
    dist = float(rs.compute_distance(o3d.core.Tensor(pos[None].astype(np.float32))).numpy()[0])
    if dist > p.on_cloth_tol_m:
        return np.zeros(0, int), "off_cloth"
    o = verts - pos
    ox, oy, oz = o @ T[:3, 0], o @ T[:3, 1], o @ T[:3, 2]
    inside = ((np.abs(oy) <= p.jaw_opening_m / 2) & (np.abs(ox) <= p.finger_width_m / 2)
              & (oz >= -p.pad_length_m) & (oz <= p.overreach_m))
    ids = np.nonzero(inside)[0]
    if len(ids) == 0:
        return ids, "no_fabric_between_fingers"
    return ids[np.argsort(np.linalg.norm(o[ids], axis=1))], "ok"


def side_coverage(verts: np.ndarray, faces: np.ndarray, a: np.ndarray, b: np.ndarray, cell_m: float) -> tuple[float, float]:
    """Area (m^2) of the cloth projected on the vertical plane through gripper points ``a``, ``b``,
    and the cloth's extent (m) along the horizontal line a -> b."""
    d = b - a
    d[2] = 0.0
    d /= max(np.linalg.norm(d), 1e-9)
    s = (verts - a) @ d
    z = verts[:, 2]
    s0, z0 = s.min(), z.min()
    ns, nz = int((s.max() - s0) / cell_m) + 2, int((z.max() - z0) / cell_m) + 2
    grid = np.zeros((nz, ns), bool)
    P = np.stack([(s - s0) / cell_m, (z - z0) / cell_m], axis=1)
    for f in faces:
        t = P[f]
        lo = np.floor(t.min(0)).astype(int)
        hi = np.ceil(t.max(0)).astype(int)
        xs, ys = np.meshgrid(np.arange(lo[0], hi[0] + 1) + 0.5, np.arange(lo[1], hi[1] + 1) + 0.5)
        q = np.stack([xs.ravel(), ys.ravel()], axis=1)
        e0, e1 = t[1] - t[0], t[2] - t[0]
        den = e0[0] * e1[1] - e0[1] * e1[0]
        if abs(den) < 1e-12:
            continue
        r = q - t[0]
        l1 = (r[:, 0] * e1[1] - r[:, 1] * e1[0]) / den
        l2 = (e0[0] * r[:, 1] - e0[1] * r[:, 0]) / den
        ok = (l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1)
        qi = np.floor(q[ok]).astype(int)
        qi = qi[(qi[:, 0] < ns) & (qi[:, 1] < nz)]
        grid[qi[:, 1], qi[:, 0]] = True
    return float(grid.sum() * cell_m**2), float(s.max() - s.min())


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


def check_grasp(scene, grasps_world: np.ndarray, params: GraspCheckParams = GraspCheckParams(),
                sim_params: SimParams = SimParams()) -> GraspOutcome:
    """Simulate pinching the settled cloth of ``scene`` (npz path, (arrays, meta) or SceneSample) at
    one or two poses ``grasps_world`` ((4, 4), (1, 4, 4) or (2, 4, 4)) and return the outcome."""
    arrays, meta = _load(scene)
    G = np.asarray(grasps_world, float).reshape(-1, 4, 4)
    if len(G) not in (1, 2):
        raise ValueError("check_grasp takes one or two poses")
    spec = ClothSpec(**meta["cloth"])
    sc = make_scene(meta["scene"], meta["seed"], has_cloth=True)
    verts, faces = arrays["mesh_vertices"], arrays["mesh_faces"]
    picks, reasons = zip(*(pinch_vertices(T, verts, faces, params) for T in G))
    pinched = [len(p) > 0 for p in picks]
    bad = [r for r in reasons if r != "ok"]
    if bad:
        return GraspOutcome(pinched=pinched, pinched_vertices=[p.tolist() for p in picks], lifted=False,
                            fabric_held=False, held_fraction=0.0, reason=bad[0], vertices=verts)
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
        a, b = sim.gripper_pose(0)[0], sim.gripper_pose(1)[0]
        mid = (a + b) / 2
        d = b - a
        d[2] = 0
        n = np.linalg.norm(d)
        d = d / n if n > 1e-6 else np.array([1.0, 0, 0])
        half0 = np.linalg.norm(b - a) / 2
        half1 = max(half0, params.spread_fraction * mat_dist / 2)
        n_steps = max(1, int(round(params.spread_s / 0.02)))
        for i in range(1, n_steps + 1):
            h = half0 + (half1 - half0) * i / n_steps
            sim.set_gripper(0, mid - d * h)
            sim.set_gripper(1, mid + d * h)
            sim.step(0.02)
            if _max_anchor_error(sim, picks) > params.taut_error_m:
                h -= 0.01  # taut: back off 1 cm and stop, as a force-limited spread would
                sim.set_gripper(0, mid - d * h)
                sim.set_gripper(1, mid + d * h)
                break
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
                        sim_time_s=sim.sim_time_s, wall_time_s=sim.wall_time_s)
