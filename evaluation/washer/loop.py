"""The washer loop's perception and grasp choice replayed without a bus: ``python -m evaluation.washer.loop``.

What ``laundry experiment washer`` decides, step by step, on the world it runs (``sim.world.build_washer_world``:
machine scene ``--seed``, its fixed camera, the cloth configurations ``sim.world.washer_hangs`` hangs in), with
the mesh's verdict at every pose: for each configuration the world's noisy frames (the world node's noise
stream) go through the washer core as the node feeds it (tracking from the previous frame's pose, the up from
the camera's transform, the frames of the static view fused for the pinch replay); after ``--frames`` frames
the ranked poses are mapped to the robot's world through the world's camera transform, the executive's choice
is made (``robot.outcomes.RetryExclusion`` order, the reach check up to the approach as
``robot.nodes.GraspExecutive`` runs it, ``--reach``) and the pinch rule of the world (``sim.grasp.pinch_analysis``
on the configuration's mesh, the machine as static geometry) judges that pose and each of the ``--top`` best.
A pinch ends the configuration (as a held grasp does in the loop: the next one is hung in); a miss excludes
the pose and ``--retry-frames`` further frames of the unchanged scene are processed before the next choice
(the replay runs no physics: a miss does not move the cloth here, while in the loop the fingers touch it), up to ``--attempts`` per
configuration; ``--attempts 1`` is the paper's protocol (a new configuration after every grasp, the
washer graph's world ``rehang: every_grasp``). Each choice starts from the arm's home posture (the
washer graph's executive goes home after every cycle) unless ``--chain-arm``.

Prints a line per attempt (rank chosen, frames fused, replay score, the rule's reason and fold at the chosen
pose, how many of the top poses pinch) and a JSON summary. The pull is not simulated (every in-loop miss so
far was the pinch rule's, docs/experiments/robot.md), nor the arm's few millimetres of tracking error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def run(seed: int, cloth: str, configs: int, frames: int, retry_frames: int, attempts: int, top: int,
        reach: int, cache_dir: str | None, grid=None, sets: dict | None = None, chain_arm: bool = False, skip: int = 0, compare_first: bool = False,
        progress=print) -> dict:
    from pathlib import Path

    from operators.washer.core import WasherRecovery, WasherRecoveryParams, world_up_in_camera
    from operators.washer.geometry import WasherGeometry
    from operators.washer.model import build_model
    from robot.outcomes import RetryExclusion
    from robot.placements import SCENES, scene_with_washer
    from sim.geometry import robot_from_sim
    from sim.grasp import GraspCheckParams, pinch_analysis, static_raycaster
    from sim.scenes import make_scene
    from sim.world import build_washer_world, washer_frames

    from robot.experiment import washer_at_tuned_placement
    from robot.reach import graph_world_params

    graph = Path(__file__).resolve().parents[2] / "graphs" / "washer.yaml"
    gp = graph_world_params(graph)
    origin, yaw = washer_at_tuned_placement(seed, graph)
    world, T_wc_sim, K, prof = build_washer_world(cloth, seed, "picoflexx", grid, cache_dir)
    T_robot_sim = robot_from_sim(origin, yaw)
    T_sim_robot = np.linalg.inv(T_robot_sim)
    T_wc = T_robot_sim @ T_wc_sim
    D, B = washer_frames(world.scene, gp.get("basket_m", (0.40, -0.35)))
    rscene = scene_with_washer(SCENES["baxter_left"], T_robot_sim @ D, T_robot_sim @ B)
    w = make_scene("washer", seed).params["washer"]
    p = WasherRecoveryParams()
    for k, v in (sets or {}).items():
        obj, name = (p.recovery, k[len("recovery."):]) if k.startswith("recovery.") else (p, k)
        setattr(obj, name, type(getattr(obj, name))(v))
    core = WasherRecovery(build_model(WasherGeometry.from_dict({"door_center_height_m": w["door_center_height_m"],
                                                               "door_radius_m": w["door_radius_m"]})), p)
    up = world_up_in_camera(T_wc)
    rng = np.random.default_rng([seed, 0, 11])          # the world node's noise stream (drop_seed -1)
    static = static_raycaster(world.scene)
    gcp = GraspCheckParams()
    arm = None
    if reach:
        from robot.model import load_arm
        arm = load_arm("baxter_left")
    rows = []
    q = None
    t0 = time.time()
    for _ in range(skip):
        next(world.hangs)
    for c in range(skip, skip + configs):
        if c > skip or skip:
            world.park(0)
            world.place_from_sample(0, *next(world.hangs))
        verts, faces, _ = world.mesh()
        history, init = [], None
        retry = RetryExclusion(0.03)
        if arm is not None and (q is None or not chain_arm):
            q = arm.q_home_rad.copy()
        n_frames = frames
        for a in range(attempts):
            res = None
            first_verdict = None
            for k in range(n_frames):
                depth = world.render(prof, T_wc_sim, rng)
                res = core.process(depth, K, up, init, depth_history=history)
                reg = res.registration
                init = reg.T_washer_camera.copy() if reg is not None and reg.ok else None
                history = (history + [(res.T_camera_washer, depth)])[-(p.recovery.fuse_frames - 1):]
                if k == 0 and a == 0 and compare_first and n_frames > 1 and len(res.poses):
                    Ts1 = [T_wc @ P for P in res.poses]
                    ch1 = Ts1[0] if arm is None else _first_reachable(arm, Ts1[:reach], rscene, q)[0]
                    first_verdict = None if ch1 is None else pinch_analysis(T_sim_robot @ ch1, verts, faces, gcp,
                                                                             static).reason
            n_frames = retry_frames
            row = {"config": c, "attempt": a, "status": res.status, "frames_used": res.frames_used,
                   "method": res.pose_method}
            if first_verdict is not None:
                row["first_frame_reason"] = first_verdict
            if not len(res.poses):
                rows.append(row)
                progress(json.dumps(row))
                break
            Ts = [T_wc @ P for P in res.poses]
            truth = [pinch_analysis(T_sim_robot @ T, verts, faces, gcp, static)
                     for T in Ts[:top]]
            order = retry.order(Ts)
            chosen, skipped, twin = None, 0, None
            if arm is not None:
                chosen, skipped, twin = _first_reachable(arm, order[:reach], rscene, q)
            else:
                chosen = order[0]
            if chosen is None:
                row.update(chosen_rank=None, skipped=skipped, top_ok="".join("x" if t.reason == "ok" else "."
                                                                             for t in truth),
                           q_from_home=bool(np.allclose(q, arm.q_home_rad, atol=0.05)))
                rows.append(row)
                progress(json.dumps(row))
                break
            rank = next(k for k, U in enumerate(Ts) if U is chosen)
            an = pinch_analysis(T_sim_robot @ chosen, verts, faces, gcp, static)
            score = float(res.pose_scores[rank]) if len(res.pose_scores) > rank else float("nan")
            row.update(chosen_rank=rank, skipped=skipped, replay_mm=round(1e3 * score, 1),
                       reason=an.reason, fold_mm=round(1e3 * an.fold_height_m, 1),
                       stopped_by=an.stopped_by, dist_mm=round(1e3 * an.distance_to_cloth_m, 1)
                       if np.isfinite(an.distance_to_cloth_m) else None,
                       top_ok="".join("x" if t.reason == "ok" else "." for t in truth),
                       top_replay_mm=[round(1e3 * float(s), 0) if np.isfinite(s) else None
                                      for s in res.pose_scores[:top]])
            if chain_arm and arm is not None:       # the whole cycle, as the loop executes it, hit or miss
                from robot.closed_loop import execute_in_sim
                r = execute_in_sim(arm, twin, rscene, "basket", q0_rad=q, max_time_s=90.0, choose_twin=False)
                q = r.q_rad
                row.update(cycle_ok=r.success, cycle_msg=r.message[:80])
            rows.append(row)
            progress(json.dumps(row))
            if an.reason == "ok":
                break
            retry.outcome("missed", chosen[:3, 3].copy())
    first = [r for r in rows if r["attempt"] == 0 and "reason" in r]
    att = [r for r in rows if "reason" in r]
    held_configs = sum(any(r.get("reason") == "ok" for r in rows if r["config"] == c) for c in range(skip, skip + configs))
    summary = {"seed": seed, "cloth": cloth, "configs": configs, "frames": frames, "retry_frames": retry_frames,
               "attempts": len(att), "pinched": sum(r["reason"] == "ok" for r in att),
               "first_attempt_pinched": sum(r["reason"] == "ok" for r in first), "first_attempts": len(first),
               "configs_pinched": held_configs,
               "first_frame_pinched": sum(r.get("first_frame_reason") == "ok" for r in first),
               "first_frame_judged": sum("first_frame_reason" in r for r in first), "unreachable": sum(r.get("chosen_rank", 0) is None for r in rows),
               "wall_s": round(time.time() - t0, 1), "sets": sets or {}}
    return summary


def _first_reachable(arm, Ts, scene, q0, pull_short_m: float = 0.02):
    """The executive's reach check (``robot.nodes.GraspExecutive._first_reachable``, destination basket): each
    pose as the twin nearer in orientation, then the other, through the pull from ``q0``; the first twin
    whose pull ends within ``pull_short_m``, else the one whose pull ends nearer."""
    from robot.closed_loop import execute_in_sim
    from robot.executive import ExecutiveParams
    from robot.planner import Phase, nearest_symmetric_grasp

    params = ExecutiveParams(return_home=False)
    T_ee = arm.ee_pose(q0)
    for i, T in enumerate(Ts):
        near = nearest_symmetric_grasp(T, T_ee)
        other = near.copy()
        other[:3, :2] *= -1.0
        best = None
        for cand in (near, other):
            r = execute_in_sim(arm, cand, scene, "basket", q0_rad=q0, max_time_s=30.0, until=Phase.PULL,
                               executive_params=params, choose_twin=False)
            if not r.success:
                continue
            short = next((h.position_error_m or 0.0 for h in r.history if h.phase == Phase.PULL), 0.0)
            if short <= pull_short_m:
                return T, i, cand
            if best is None or short < best[0]:
                best = (short, cand)
        if best is not None:
            return T, i, best[1]
    return None, len(Ts), None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evaluation.washer.loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1, help="washer scene seed (the machine), default 1")
    ap.add_argument("--cloth", default="shirt")
    ap.add_argument("--configs", type=int, default=10, help="cloth configurations (hangs) to go through")
    ap.add_argument("--frames", type=int, default=1, help="frames of a new configuration before the first choice "
                    "(the loop: the first frame after the world is ready)")
    ap.add_argument("--retry-frames", type=int, default=8, help="frames processed before each further choice")
    ap.add_argument("--attempts", type=int, default=4, help="choices per configuration at most")
    ap.add_argument("--top", type=int, default=5, help="poses judged by the mesh's rule per choice")
    ap.add_argument("--reach", type=int, default=5, help="the executive's reach check over this many poses (0 = off)")
    ap.add_argument("--compare-first", action="store_true", help="also judge the choice made on the first frame "
                    "of each configuration (first_frame_reason), when --frames > 1")
    ap.add_argument("--skip", type=int, default=0, help="start at this configuration (0 = the first hung in)")
    ap.add_argument("--chain-arm", action="store_true", help="run every chosen grasp's whole cycle (pull, basket, "
                    "retreat) without a bus and check the next reach from where it ended, as the loop does")
    ap.add_argument("--cache-dir", default="runs/sim_cache")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="WasherRecoveryParams field (recovery.<field> for RecoveryParams)")
    a = ap.parse_args(argv)
    sets = dict(s.split("=", 1) for s in a.set)
    s = run(a.seed, a.cloth, a.configs, a.frames, a.retry_frames, a.attempts, a.top, a.reach, a.cache_dir, sets=sets, chain_arm=a.chain_arm, skip=a.skip, compare_first=a.compare_first)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
