"""Physics judge of "the towel spreads" from two grasp points (paper 000, sec. VI-A), on the simulator.

The paper's judge is a person: "target cloth can be spread by picking two grasp points out of five
candidates" (into "a planar state", sec. II).  ``sim.grasp.check_grasp`` (its pinch rule, lift,
pull apart, side coverage >= 0.8) spread only about a third of the towels even from the perfect
label pair (two visible adjacent corners; docs/experiments/hems.md).  This judge uses ``sim.grasp``'s
pinch rule, ``ClothSim`` and ``side_coverage`` unchanged and changes how they are called, each
step measured on label pairs of the sim table towels:

1. **Approach.**  A hem element's z axis is the minor axis of its PCA ellipsoid; at corners and on
   folds it is tilted by up to 50 deg, and the jaws (closing along the element's y) did not close
   across the free edge for 5 of the first 8 label pairs (``no_fold_between_fingers``,
   ``fingers_blocked``).  A robot picks a hem point from above and turns its jaws across the edge:
   the approach is vertical (z = -world z, x = the element's hem direction made horizontal); jaw
   turns ``yaws_deg`` and fingertip shifts ``offsets_m`` along x and y (smallest first) are tried
   until ``sim.grasp.pinch_analysis`` holds.  Shifts were needed next to piles (scene 00020: the
   pads land on the pile beside the corner); a shifted pinch counts only when the vertex it holds
   is within ``same_layer_m`` on the flat cloth of the material under the candidate (otherwise it
   grasps a neighbouring fold: 0.44 m apart on the flat cloth instead of 0.30).
2. **Holding.**  ``check_grasp`` welds up to 16 pinched vertices rigidly to each gripper, which keeps
   each corner patch at its crumpled orientation: the hanging towel stays twisted (t2_scene_00008,
   short edge: coverage 0.72-0.74 with 2-6 s of hold).  Holding one vertex per gripper (the
   nearest, ``attach_vertices``; a pinch the cloth can swivel in) gives 0.95.
3. **Shake-out.**  Lifted by two corners, a folded towel stayed folded: scene 00004 coverage 0.42
   after 4 s, also with its creases reset (0.43), shaken 3 x 5 cm (0.44) or with cloth friction
   0.05 (0.43); with self-collision off once it hangs free 0.80 after 1 s, 0.84 after 4 s: the
   layers of the coarse flex mesh (1.6 cm cells, 3 mm radius) lock into each other, which a real
   towel held up by a person does not.  So once both grippers hold the towel in the air,
   self-collision is switched off and the creases (plastic state) are reset (``shake_out``).
   Tried and not kept: laying the hanging towel down on the table by dragging (scene 00020:
   0.53 -> 0.40) and shaking (no change).
4. **Spread and coverage** as ``check_grasp``: lift to support + cloth diagonal + 0.1 m, pull apart
   horizontally to ``spread_fraction`` of the flat-cloth distance between the held points (back
   off 1 cm when taut), hold ``hold_s``; coverage = side-projected area / flat area >= 0.8.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SpreadJudgeParams:
    min_coverage: float = 0.8
    yaws_deg: tuple = (0.0, 90.0, 30.0, 60.0, 120.0, 150.0)
    offsets_m: tuple = (0.0, 0.01, 0.02)
    """Shifts of the fingertip centre along x and y (both signs), tried nearest first."""
    vertical_approach: bool = True
    shake_out: bool = True
    attach_vertices: int = 1
    same_layer_m: float = 0.03
    lift_s: float = 1.2
    spread_s: float = 1.0
    hold_s: float = 2.0
    spread_fraction: float = 0.95
    taut_error_m: float = 0.005


@dataclass
class SpreadOutcome:
    spreads: bool
    coverage: float = 0.0
    reason: str = "ok"                 # "ok", a pinch failure of sim.grasp, "other_layer", "unstable"
    poses_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    material_distance_m: float = 0.0   # flat-cloth distance between the two pinched points
    width_m: float = 0.0
    wall_s: float = 0.0
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # cloth at the end


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pinch_pose(T: np.ndarray, verts, faces, static, p: SpreadJudgeParams, grasp_params, material_m=None):
    """The first pose near ``T`` (world) that pinches under ``sim.grasp``'s rule: vertical approach
    (when ``p.vertical_approach``), jaws turned by ``yaws_deg``, fingertip centre shifted by
    ``offsets_m`` along x and y (smallest shift first).
    With ``material_m`` ((V,2) flat-cloth positions of the vertices) a pinch only counts when the
    vertex it holds is within ``same_layer_m`` of the material under ``T`` (its nearest vertex):
    the same layer, not a neighbouring fold of the pile.
    Returns ``(pose, PinchAnalysis, reason)``; the first candidate and its failure when none
    pinches ("other_layer": it pinched, but another layer)."""
    from sim.grasp import pinch_analysis

    T = np.asarray(T, float)
    R0 = T[:3, :3]
    if p.vertical_approach:
        x = T[:3, 0].copy()
        x[2] = 0.0
        x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
        z = np.array([0.0, 0.0, -1.0])
        R0 = np.stack([x, np.cross(z, x), z], axis=1)
    target = None
    if material_m is not None:
        target = material_m[int(np.argmin(np.linalg.norm(verts - T[:3, 3], axis=1)))]
    shifts = sorted({(sx * dx, sy * dy) for dx in p.offsets_m for dy in p.offsets_m
                     for sx in (1, -1) for sy in (1, -1)}, key=lambda d: (np.hypot(*d), d))
    first = None
    for dx, dy in shifts:
        for yaw in p.yaws_deg:
            R = R0 @ _rot_z(np.deg2rad(yaw))
            Tc = np.eye(4)
            Tc[:3, :3] = R
            Tc[:3, 3] = T[:3, 3] + dx * R[:, 0] + dy * R[:, 1]
            a = pinch_analysis(Tc, verts, faces, grasp_params, static)
            same = a.reason != "ok" or target is None or bool(
                np.linalg.norm(material_m[a.vertex_ids[0]] - target) <= p.same_layer_m)
            if first is None:
                first = (Tc, a, a.reason if same else "other_layer")
            if a.reason == "ok" and same:
                return Tc, a, "ok"
    return first


def judge_spread(scene, poses_world: np.ndarray, params: SpreadJudgeParams = SpreadJudgeParams()) -> SpreadOutcome:
    """Pinch the settled towel of ``scene`` (sim npz path or (arrays, meta)) at two poses, lift,
    pull apart, shake out, hold; spreads when the side coverage is at least ``min_coverage``."""
    import time

    from sim.cloth import ClothSpec, material_uv
    from sim.grasp import GraspCheckParams, scene_arrays, side_coverage, spread_apart, static_raycaster
    from sim.physics import ClothSim
    from sim.scenes import scene_from_meta

    t0 = time.perf_counter()
    arrays, meta = scene_arrays(scene)
    spec = ClothSpec(**meta["cloth"])
    sc = scene_from_meta(dict(meta, has_cloth=True))
    verts, faces = arrays["mesh_vertices"], arrays["mesh_faces"]
    gp = GraspCheckParams()
    static = static_raycaster(sc)
    uv = material_uv(spec)
    size = np.array([spec.size_x_m, spec.size_y_m])
    chosen = [pinch_pose(T, verts, faces, static, params, gp, uv * size)
              for T in np.asarray(poses_world, float).reshape(2, 4, 4)]
    G = np.stack([c[0] for c in chosen])
    picks = [c[1].vertex_ids[:params.attach_vertices] for c in chosen]
    bad = [c[2] for c in chosen if c[2] != "ok"]
    if bad:
        return SpreadOutcome(False, 0.0, bad[0], G, wall_s=time.perf_counter() - t0)
    mat_dist = float(np.linalg.norm((uv[picks[0][0]] - uv[picks[1][0]]) * size))
    sim = ClothSim(sc, spec)
    sim.set_vertices(verts, arrays.get("plastic"))
    for g, T in enumerate(G):
        sim.set_gripper(g, T[:3, 3], T[:3, :3])
        sim.pinch(g, picks[g])
    z_lift = max(sc.support_z_m + float(np.hypot(*size)) + 0.1, float(G[:, 2, 3].max()) + 0.1)
    sim.move_grippers({g: (np.r_[T[:2, 3], z_lift], None) for g, T in enumerate(G)}, params.lift_s)
    if params.shake_out:
        sim.model.flex_selfcollide[:] = 0
        if sim.model.nplastic:
            sim.data.plastic[:] = 0.0
    spread_apart(sim, picks, mat_dist, params.spread_fraction, params.spread_s, params.taut_error_m)
    sim.step(params.hold_s)
    if not sim.ok():
        return SpreadOutcome(False, 0.0, "unstable", G, mat_dist, wall_s=time.perf_counter() - t0)
    v = sim.vertices()
    area, width = side_coverage(v, faces, sim.gripper_pose(0)[0], sim.gripper_pose(1)[0], gp.coverage_cell_m)
    cov = area / spec.area_m2
    return SpreadOutcome(bool(cov >= params.min_coverage), float(cov), "ok", G, mat_dist, float(width),
                         time.perf_counter() - t0, v)


def judge_spread_check(params: SpreadJudgeParams = SpreadJudgeParams()):
    """``spread_check`` hook for ``evaluation.hems.evaluate``: ``(scene dict, poses (2,4,4)) -> bool``."""
    def check(scene: dict, poses_world: np.ndarray) -> bool:
        return judge_spread(scene["path"], poses_world, params).spreads
    return check
