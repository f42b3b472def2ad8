"""Reachability of the bin-picking cycle over a bin's footprint: ``laundry eval reach`` (= ``python -m robot.reach``).

Paper 001, sec. VI-A: grasp in the bin, lift 1 m, release over the bin. For a grid of grasp points over
the bin's inner footprint (inset ``inset_m`` from the walls, where the fingers fit; heights above the
bottom from the bottom layer of a pile to its top) and gripper yaws, the whole cycle is run closed
loop without a bus (``robot.closed_loop.execute_in_sim``: simulated driver, task-priority controller,
executive, exactly the code the graph runs) and the lift reached is measured. The grasp frames are the
wrinkle operator's: approach straight down (-z of the bin bottom), sliding axis yawed.

The bin is the simulated world's (``sim.scenes.make_scene("bin", seed)``) moved into the robot's world by
``sim_origin_m`` and ``sim_yaw_rad`` (as ``sim.world_node:SimWorld`` does); ``--origin`` / ``--yaw`` default to
``pipeline.yaml``'s.

``--washer``: the washer recovery's cycle instead (paper 001 sec. IV with the arm: grasp at the door,
pull out along the drum axis, carry to the basket, release), over a grid of grasp points in the door
region (door frame: x out of the front face, from 10 cm inside the drum to 8 cm in front of it; across
the opening; from the door centre down to 22 cm below it, where the cloth hangs), approach horizontal
into the drum (the washer node's recovery poses), sliding axis horizontal or vertical. The washer is
``sim.scenes.make_scene("washer", seed)`` moved by ``--origin`` / ``--yaw`` (default:
``graphs/washer.yaml``'s world node), the basket where that node puts it (``basket_m``).

``--chain N``: N cycles chained instead (each starts from the joints where the previous one ended, as
in the graph), random grasps over the same inset footprint (heights 3-20 cm, any yaw, approach tilted
up to 25 deg from vertical; ``--chain-seed``): does the arm get caught (a run of way-points not
reached)? ``--no-return-home`` turns the executive's joint-space escape off (the arm then stays where a
failed execution left it).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot.closed_loop import execute_in_sim
from robot.executive import ExecutiveParams
from robot.placements import SCENES, Scene
from robot.planner import Phase


@dataclass
class ReachPoint:
    grasp_m: tuple          # grasp position in world
    bin_xy_fraction: tuple  # (fx, fy) of the half-sizes, bin frame
    height_m: float         # above the bin bottom
    yaw_rad: float
    success: bool           # every phase reached (the lift may end short: see lift_m)
    lift_m: float           # rise reached at the end of the lift (the target is the scene's lift height)
    message: str


def bin_in_robot_world(seed: int, sim_origin_m, sim_yaw_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(T_world_bin (centre of the inner bottom face), inner size (3,)) of the simulated world's bin
    ``seed``, in the robot's world (``sim.geometry.robot_from_sim(sim_origin_m, sim_yaw_rad)``)."""
    from sim.scenes import make_scene
    from sim.geometry import robot_from_sim

    s = make_scene("bin", seed)
    return robot_from_sim(sim_origin_m, sim_yaw_rad) @ s.T_world_object, np.asarray(s.params["inner_size_m"], float)


def top_grasp(T_world_bin: np.ndarray, offset_bin_m, yaw_rad: float) -> np.ndarray:
    """A grasp frame at ``offset_bin_m`` (bin frame): approach (z) straight down, x yawed by ``yaw_rad``."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    G = np.eye(4)
    G[:3, :3] = T_world_bin[:3, :3] @ np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    G[:3, 3] = T_world_bin[:3, :3] @ np.asarray(offset_bin_m, float) + T_world_bin[:3, 3]
    return G


def reach_grid(arm, T_world_bin: np.ndarray, inner_size_m, scene: Scene, fractions=(-1.0, 0.0, 1.0),
               heights_m=(0.03, 0.20), yaws_rad=(0.0, np.pi / 2), inset_m: float = 0.05,
               executive_params: ExecutiveParams | None = None, destination: str = "bin") -> list[ReachPoint]:
    """Run the cycle (release over the bin, or at ``destination``) from every grid point; see the module
    docstring. ``fractions`` of the inset half-sizes along the bin's x and y."""
    half = np.asarray(inner_size_m, float)[:2] / 2 - inset_m
    scene = dataclasses.replace(scene, bin_center_m=tuple(T_world_bin[:3, 3] + [0.0, 0.0, 0.10]),
                                bin_floor_z_m=float(T_world_bin[2, 3]))
    out = []
    for fx in fractions:
        for fy in fractions:
            for h in heights_m:
                for yaw in yaws_rad:
                    G = top_grasp(T_world_bin, (fx * half[0], fy * half[1], h), yaw)
                    r = execute_in_sim(arm, G, scene, destination, rate_hz=100.0, max_time_s=60.0,
                                       executive_params=executive_params)
                    lift = [p for p in r.history if p.phase == Phase.LIFT and p.position_error_m is not None]
                    lift_m = scene.lift_height_m - lift[0].position_error_m if lift else 0.0
                    out.append(ReachPoint(tuple(np.round(G[:3, 3], 3)), (fx, fy), h, float(yaw), r.success,
                                          round(float(lift_m), 3), r.message))
    return out


def washer_in_robot_world(seed: int, sim_origin_m, sim_yaw_rad: float = 0.0, basket_m=(0.40, -0.35)):
    """(T_world_door (door frame: origin the door's centre, x out of the front face), T_world_basket
    (the basket floor's centre)) of the simulated washer ``seed`` in the robot's world; the basket at
    ``basket_m`` (x, y) of the washer frame, on the floor (``sim.world.washer_frames``)."""
    from sim.geometry import robot_from_sim
    from sim.scenes import make_scene
    from sim.world import washer_frames

    T_door, T_basket = washer_frames(make_scene("washer", seed), basket_m)
    T = robot_from_sim(sim_origin_m, sim_yaw_rad)
    return T @ T_door, T @ T_basket


def door_grasp(T_world_door: np.ndarray, offset_door_m, roll_rad: float) -> np.ndarray:
    """A recovery grasp frame at ``offset_door_m`` (door frame): approach (z) horizontal into the drum
    (-x of the door frame), sliding axis (x) rolled by ``roll_rad`` from horizontal."""
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    z = np.array([-1.0, 0.0, 0.0])
    x = np.array([0.0, c, s])
    G = np.eye(4)
    G[:3, :3] = T_world_door[:3, :3] @ np.column_stack([x, np.cross(z, x), z])
    G[:3, 3] = T_world_door[:3, :3] @ np.asarray(offset_door_m, float) + T_world_door[:3, 3]
    return G


def washer_grid(arm, T_world_door: np.ndarray, T_world_basket: np.ndarray, scene: Scene,
                depths_m=(-0.10, 0.0, 0.08), across_m=(-0.10, 0.0, 0.10), heights_m=(-0.22, -0.11, 0.0),
                rolls_rad=(-np.pi / 6, 0.0, np.pi / 6)) -> list[ReachPoint]:
    """The washer cycle (destination ``basket``) from every grid point (module docstring); ``lift_m`` is
    the pull reached."""
    from robot.placements import scene_with_washer
    from robot.planner import PlanParams

    scene = scene_with_washer(scene, T_world_door, T_world_basket)
    pull = PlanParams().pull_distance_m
    out = []
    for dx in depths_m:
        for dy in across_m:
            for dz in heights_m:
                for roll in rolls_rad:
                    G = door_grasp(T_world_door, (dx, dy, dz), roll)
                    r = execute_in_sim(arm, G, scene, "basket", rate_hz=100.0, max_time_s=60.0)
                    ph = [p for p in r.history if p.phase == Phase.PULL and p.position_error_m is not None]
                    pulled = pull - ph[0].position_error_m if ph else 0.0
                    out.append(ReachPoint(tuple(np.round(G[:3, 3], 3)), (dx, dy), dz, float(roll), r.success,
                                          round(float(pulled), 3), r.message))
    return out


def chain_cycles(arm, T_world_bin: np.ndarray, inner_size_m, scene: Scene, n: int, seed: int = 0,
                 inset_m: float = 0.05, return_home: bool = True, progress=None) -> list[dict]:
    """``n`` chained cycles from random grasps (module docstring); one dict per cycle."""
    import pinocchio as pin

    scene = dataclasses.replace(scene, bin_center_m=tuple(T_world_bin[:3, 3] + [0.0, 0.0, 0.10]),
                                bin_floor_z_m=float(T_world_bin[2, 3]))
    half = np.asarray(inner_size_m, float)[:2] / 2 - inset_m
    rng = np.random.default_rng(seed)
    q = arm.q_home_rad.copy()
    rows = []
    for k in range(n):
        off = (rng.uniform(-1, 1) * half[0], rng.uniform(-1, 1) * half[1], rng.uniform(0.03, 0.20))
        G = top_grasp(T_world_bin, off, rng.uniform(-np.pi, np.pi))
        ax = rng.normal(size=2)
        ax = np.array([*ax / np.linalg.norm(ax), 0.0])
        G[:3, :3] = pin.exp3(ax * np.deg2rad(rng.uniform(0, 25))) @ G[:3, :3]
        r = execute_in_sim(arm, G, scene, "bin", q0_rad=q, rate_hz=100.0, max_time_s=90.0,
                           executive_params=ExecutiveParams(return_home=return_home))
        lift = [p for p in r.history if p.phase == Phase.LIFT and p.position_error_m is not None]
        row = {"k": k, "ok": r.success, "message": r.message, "phases": [p.phase.value for p in r.history],
               "lift_m": round(float(scene.lift_height_m - lift[0].position_error_m), 3) if lift else None}
        rows.append(row)
        if progress:
            progress(row)
        q = r.q_rad.copy()
    return rows


def chain_summary(rows: list[dict]) -> dict:
    streak = longest = 0
    for r in rows:
        streak = 0 if r["ok"] else streak + 1
        longest = max(longest, streak)
    return {"cycles": len(rows), "complete": sum(r["ok"] for r in rows), "longest_failure_run": longest,
            "return_home": sum("return_home" in r["phases"] for r in rows),
            "lifts_below_0.8m": [r["lift_m"] for r in rows if r["lift_m"] is not None and r["lift_m"] < 0.8],
            "min_lift_m": min((r["lift_m"] for r in rows if r["lift_m"] is not None), default=None)}


def graph_placement(graph: Path | None = None) -> tuple[list[float], float]:
    """(sim_origin_m, sim_yaw_rad) of the world node in ``graph`` (default: the repository's pipeline.yaml)."""
    p = graph_world_params(graph)
    return list(p["sim_origin_m"]), float(p.get("sim_yaw_rad", 0.0))


def graph_world_params(graph: Path | None = None) -> dict:
    """The world node's (id ``camera``) params in ``graph`` (default: the repository's pipeline.yaml)."""
    import yaml

    graph = graph or Path(__file__).resolve().parent.parent / "pipeline.yaml"
    return next(n for n in yaml.safe_load(graph.read_text())["nodes"] if n["id"] == "camera").get("params", {})


COMMON = ("seed",)


def add_arguments(ap) -> None:
    """``laundry eval reach``'s options (``--seed``: the bin's, default 1 as in the graph)."""
    ap.set_defaults(seed=1)
    ap.add_argument("--origin", default=None, help="sim_origin_m as x,y,z (default: pipeline.yaml's)")
    ap.add_argument("--yaw", type=float, default=None, help="sim_yaw_rad (default: pipeline.yaml's)")
    ap.add_argument("--fractions", default="-1,0,1", help="grid over the inset half-sizes (default -1,0,1)")
    ap.add_argument("--heights", default="0.03,0.2", help="grasp heights above the bottom, m")
    ap.add_argument("--yaws-deg", default="0,90", help="gripper yaws, degrees")
    ap.add_argument("--inset", type=float, default=0.05, help="inset from the inner walls, m")
    ap.add_argument("--destination", default="bin", choices=("bin", "outside"),
                    help="release over the bin (bin picking) or outside it (emptying a bin)")
    ap.add_argument("--keep-orientation", action="store_true",
                    help="lift with the grasp's orientation held (the lift before the orientation was freed)")
    ap.add_argument("--washer", action="store_true",
                    help="the washer recovery cycle over the door region (placement: graphs/washer.yaml's)")
    ap.add_argument("--chain", type=int, default=0, metavar="N", help="N chained random cycles instead of the grid")
    ap.add_argument("--chain-seed", type=int, default=0, help="seed of the chained cycles' grasps")
    ap.add_argument("--no-return-home", action="store_true", help="chained cycles without the joint-space escape")


def run(a) -> dict:
    """The grid (or ``--chain N`` chained cycles); a line per point or cycle as it ends, returns the summary."""
    from robot.model import load_arm

    washer_graph = Path(__file__).resolve().parent.parent / "graphs" / "washer.yaml"
    origin, yaw = graph_placement(washer_graph if a.washer else None)
    origin = [float(v) for v in a.origin.split(",")] if a.origin else origin
    yaw = yaw if a.yaw is None else a.yaw
    arm = load_arm("baxter_left")
    if a.washer:
        return run_washer(a, arm, origin, yaw, graph_world_params(washer_graph))
    T, size = bin_in_robot_world(a.seed, origin, yaw)
    t0 = time.time()
    if a.chain:
        rows = chain_cycles(arm, T, size, SCENES["baxter_left"], a.chain, a.chain_seed, a.inset, not a.no_return_home,
                            progress=lambda r: print(json.dumps(r), flush=True))
        return {"chain_seed": a.chain_seed, "escape": not a.no_return_home, **chain_summary(rows),
                "wall_s": round(time.time() - t0, 1)}
    pts = reach_grid(arm, T, size, SCENES["baxter_left"], [float(v) for v in a.fractions.split(",")],
                     [float(v) for v in a.heights.split(",")], [np.deg2rad(float(v)) for v in a.yaws_deg.split(",")],
                     a.inset, ExecutiveParams(lift_free_orientation_from_m=float("inf")) if a.keep_orientation else None,
                     destination=a.destination)
    target = SCENES["baxter_left"].lift_height_m
    for p in pts:
        print(f"bin ({p.bin_xy_fraction[0]:+.1f}, {p.bin_xy_fraction[1]:+.1f}) h {p.height_m:.2f} m "
              f"yaw {np.rad2deg(p.yaw_rad):3.0f}: {'ok' if p.success else 'FAILED'} lift {p.lift_m:.2f} m {p.message}")
    full = sum(p.success and p.lift_m >= target - 0.02 for p in pts)   # 2 cm: the executive's tolerance and the world's measure
    return {"destination": a.destination, "keep_orientation": a.keep_orientation, "seed": a.seed, "sim_origin_m": origin, "sim_yaw_rad": yaw, "points": len(pts), "cycle_ok": sum(p.success for p in pts),
            "lift_1m": full,
            "min_lift_m": min((p.lift_m for p in pts if p.success), default=None), "wall_s": round(time.time() - t0, 1)}


def run_washer(a, arm, origin, yaw, world_params: dict) -> dict:
    """``--washer``: the door-region grid (module docstring); a line per point, returns the summary."""
    t0 = time.time()
    seed = int(world_params.get("seed", 1)) if a.seed is None else a.seed
    T_door, T_basket = washer_in_robot_world(seed, origin, yaw, world_params.get("basket_m", (0.40, -0.35)))
    pts = washer_grid(arm, T_door, T_basket, SCENES["baxter_left"])
    from robot.planner import PlanParams

    pull = PlanParams().pull_distance_m
    for p in pts:
        print(f"door (x {p.bin_xy_fraction[0]:+.2f}, y {p.bin_xy_fraction[1]:+.2f}, z {p.height_m:+.2f}) m "
              f"roll {np.rad2deg(p.yaw_rad):3.0f}: {'ok' if p.success else 'FAILED'} pull {p.lift_m:.2f} m {p.message}")
    return {"washer": True, "seed": seed, "sim_origin_m": origin, "sim_yaw_rad": yaw,
            "door_world_m": [round(float(v), 3) for v in T_door[:3, 3]],
            "basket_world_m": [round(float(v), 3) for v in T_basket[:3, 3]], "points": len(pts),
            "cycle_ok": sum(p.success for p in pts), "full_pull": sum(p.success and p.lift_m >= pull - 0.02 for p in pts),
            "min_pull_m": min((p.lift_m for p in pts if p.success), default=None), "wall_s": round(time.time() - t0, 1)}


def format_table(result: dict) -> str:
    return ""          # a line per point or cycle is printed as it ends


def main(argv=None) -> int:
    """``python -m robot.reach [options]``: the same as ``laundry eval reach``."""
    from pipeline.measure import execute

    return execute("eval", "reach", sys.modules[__name__], sys.argv[1:] if argv is None else list(argv))


if __name__ == "__main__":
    sys.exit(main())
