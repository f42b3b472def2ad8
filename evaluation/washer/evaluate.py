"""``laundry eval washer --data DIR``: registration success, segmentation IoU, no-cloth recognition and
(when the simulator is importable) physics success of the recovery grasp, on simulator scenes.

``DIR`` holds simulator scenes (``scene_XXXXX.npz`` + ``.json``, format ``laundry-sim-scene/1``, any
depth of sub-folders): washer scenes with a cloth and without (``--cloth none``).

Per scene:

- the model P_O is built for that scene's machine (``scene_params.washer``: the door height and radius
  vary between simulated scenes; in the paper P_O is a model of the actual machine); ``model="nominal"``
  uses the stored model of the nominal machine for every scene instead (what the operator does), to
  measure what a model of the wrong machine costs;
- the true pose of the machine in the camera frame comes from ``scene_params`` (``center_m``,
  ``yaw_rad``: the washer frame in the world) and ``T_world_camera``; the up hint is the world's z axis in
  the camera frame (the arm's kinematics give it on the robot);
- registration: ``offsets`` trials, each with the model P_O (and its door centre, door axis, up) moved
  by a random rigid offset O (rotation up to ``max_offset_deg`` about a random axis through the door
  centre, translation up to ``max_offset_m``): the initial model pose is off by O, the truth becomes
  ``T_camera_washer @ inv(O)``. Global registration uses no initial pose, so this measures that the
  result does not depend on where the model starts (the scene is left as the camera saw it, so
  visibility and normals stay physical). Success: rotation error < 2 deg and translation error at the
  door centre < 5 mm, with status ok;
- the whole pipeline on the scene as rendered (noisy depth): IoU of the segmented difference map with the
  true ``cloth_mask`` (scenes with cloth; 0 when registration failed), ``no_misplaced_cloth`` for scenes
  without;
- recovery (hook): with ``physics=True`` and ``sim.grasp`` importable, the best pose (world frame) goes
  to ``sim.grasp.check_grasp``; success = the cloth was pinched and lifted. The paper's plain rule
  (``RecoveryParams.selection = "distance"``, farthest from the drum centre) is checked on the same
  frame too (``recovered_distance``; one check when both pick the same pose), as ``recovery_distance``;
- ``frames`` (default ``RecoveryParams.fuse_frames``, 8; cloth scenes with ``physics``): ``frames - 1`` more
  noise realisations of the stored scene (``extra_frames``: what a static camera streams) are processed
  first (the first globally, the others tracked, as the node does) and passed as ``depth_history``, so the
  recovery's pinch replay sees the fused view (``recovery``, step 3); the stored frame is the one judged
  and its registration and segmentation are its own;
- ``cache``: a JSON-lines file; each scene's row is appended when done and scenes already in it are
  not run again (a crash or a stop loses at most one scene), as long as the row was computed by the
  same code (``evaluation.cache.code_digest``) and options (offsets, physics, seed, model, frames).

Goals (issue 7): registration >= 99 %, IoU >= 0.9, no-cloth recognised >= 99 %, recovery >= 90 %.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from dataclasses import replace

import numpy as np

from evaluation.cache import code_digest
from geometry.camera import back_project, transform_points
from operators.washer.core import WasherRecovery
from operators.washer.geometry import WasherGeometry, random_offset
from operators.washer.model import build_model, default_model
from operators.washer.recovery import RecoveryParams, recovery_poses
from operators.washer.registration import ModelFeatures, register, rotation_angle_rad

GOALS = {"registration_success": 0.99, "iou_mean": 0.9, "no_cloth_recognised": 0.99, "recovery_success": 0.9}
FIGURES = tuple(GOALS)


def scene_truth(meta: dict, T_world_camera: np.ndarray) -> np.ndarray:
    """``T_camera_washer`` of a simulator scene."""
    sp = meta["scene_params"]
    c, s = np.cos(sp["yaw_rad"]), np.sin(sp["yaw_rad"])
    T_world_washer = np.eye(4)
    T_world_washer[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T_world_washer[:3, 3] = sp["center_m"]
    return np.linalg.inv(T_world_camera) @ T_world_washer


def pose_error(T_est: np.ndarray, T_true: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """Rotation error (deg) and translation error (m) at ``point`` (model frame) of two model poses."""
    ang = np.rad2deg(rotation_angle_rad((np.linalg.inv(T_true) @ T_est)[:3, :3]))
    e = float(np.linalg.norm(transform_points(T_est, point[None]) - transform_points(T_true, point[None])))
    return float(ang), e


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    u = (a | b).sum()
    return float((a & b).sum() / u) if u else 1.0


def evaluate(data_dir, offsets: int = 3, max_offset_deg: float = 30.0, max_offset_m: float = 0.10,
             physics: bool = False, seed: int = 0, limit: int = 0, verbose: bool = True,
             model: str = "scene", cache: str | Path | None = None, frames: int = RecoveryParams.fuse_frames) -> dict:
    """Run the evaluation over the scenes in ``data_dir``; prints a line per scene when ``verbose``,
    returns the summary (``format_table`` prints it)."""
    dirs = [Path(d) for d in ([data_dir] if isinstance(data_dir, (str, Path)) else data_dir)]
    files = [(d, f) for d in dirs for f in sorted(d.rglob("scene_*.npz"))]
    if limit:
        files = files[:limit]
    rng = np.random.default_rng(seed)
    check_grasp = None
    if physics:
        try:
            from sim.grasp import check_grasp
        except ImportError:
            check_grasp = None
    cores: dict = {}
    rows = []
    done: dict = {}
    # what a cached row depends on: the code and the options that change a row
    code = (f"{code_digest()} offsets={offsets}/{max_offset_deg}/{max_offset_m} physics={physics} "
            f"seed={seed} model={model} frames={frames}")
    if cache is not None and Path(cache).exists():
        for line in Path(cache).read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                if r.get("code") == code:
                    done[r.get("path", r["scene"])] = r
    t_start = time.perf_counter()
    for root, f in files:
        meta = json.loads(f.with_suffix(".json").read_text())
        if meta.get("scene") != "washer":
            continue
        if str(f.resolve()) in done:          # the full path: "towel/scene_00000.npz" is in several folders
            rows.append(done[str(f.resolve())])
            continue
        z = np.load(f)
        g = WasherGeometry.from_dict(meta["scene_params"]["washer"]) if model == "scene" else WasherGeometry()
        if g not in cores:
            cores[g] = WasherRecovery(build_model(g) if model == "scene" else default_model())
        core = cores[g]
        T_wc = z["T_world_camera"]
        T_true = scene_truth(meta, T_wc)
        up = T_wc[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        m = core.model
        pts = back_project(z["depth_m"], z["K"], stride=core.params.registration_stride_px)
        trials = []
        for _ in range(offsets):
            O = random_offset(rng, np.deg2rad(max_offset_deg), max_offset_m)
            P = np.eye(4)
            P[:3, 3] = m.door_center
            O = P @ O @ np.linalg.inv(P)          # rotate about the door centre, then shift
            feats = ModelFeatures(transform_points(O, m.points), core.params.registration,
                                  transform_points(O, m.door_center[None])[0], O[:3, :3] @ m.door_axis,
                                  O[:3, :3] @ m.up, transform_points(O, m.T_washer_camera_nominal[:3, 3][None])[0])
            t = time.perf_counter()
            r = register(pts, feats, up)
            dt = time.perf_counter() - t
            ang, e = pose_error(r.T_camera_washer @ O, T_true, m.door_center)
            trials.append({"ok": bool(r.ok and ang < 2.0 and e < 0.005), "status": r.status, "rot_deg": ang,
                           "trans_mm": e * 1000, "fitness": r.fitness, "rmse_mm": r.inlier_rmse_m * 1000, "s": dt})
        history = []
        if frames > 1 and meta["has_cloth"] and check_grasp is not None:
            # earlier frames of the same static view: other noise realisations of the stored scene
            init = None
            for depth_k in extra_frames(f, meta, z, frames - 1):
                r_k = core.process(depth_k, z["K"], up, init)
                init = r_k.registration.T_washer_camera if r_k.T_camera_washer is not None else None
                history.append((r_k.T_camera_washer, depth_k))
        t = time.perf_counter()
        res = core.process(z["depth_m"], z["K"], up, depth_history=history)
        row = {"scene": str(f.relative_to(root.parent)), "path": str(f.resolve()), "has_cloth": bool(meta["has_cloth"]),
               "cloth": (meta.get("cloth") or {}).get("name", "cloth") if meta["has_cloth"] else "none",
               "status": res.status,
               "trials": trials, "frame_s": time.perf_counter() - t, "pose_method": res.pose_method,
               "frames": res.frames_used}
        if res.registration is not None:
            row["rot_deg"], row["trans_mm"] = pose_error(res.registration.T_camera_washer, T_true, core.model.door_center)
            row["trans_mm"] *= 1000
        if res.door_open_rad is not None and "door_open_rad" in meta["scene_params"]["washer"]:
            row["door_err_deg"] = float(np.rad2deg(abs(res.door_open_rad - meta["scene_params"]["washer"]["door_open_rad"])))
        mask = res.difference.mask if res.difference is not None else np.zeros_like(z["cloth_mask"])
        if meta["has_cloth"]:
            row["iou"] = _iou(mask, z["cloth_mask"]) if res.registration is not None and res.registration.ok else 0.0
            if check_grasp is not None and len(res.poses):
                out = check_grasp(f, (T_wc @ res.poses[0])[None])
                row["recovered"] = bool(out.lifted)
                row["recovery_reason"] = out.reason
                row.update(loss_breakdown(f, T_wc @ res.poses, res.pose_scores, out))
                d = res.difference
                P_dist = recovery_poses(d.points, d.plane, res.drum_centre,
                                        replace(core.params.recovery, selection="distance"),
                                        snap_points=d.interior_points)[0]
                if len(P_dist) and np.allclose(P_dist[0], res.poses[0], atol=1e-9):
                    row["recovered_distance"], row["recovery_distance_reason"] = row["recovered"], out.reason
                elif len(P_dist):
                    o2 = check_grasp(f, (T_wc @ P_dist[0])[None])
                    row["recovered_distance"], row["recovery_distance_reason"] = bool(o2.lifted), o2.reason
        else:
            row["no_cloth_ok"] = res.status == "no_misplaced_cloth"
        rows.append(row)
        if cache is not None:
            with open(cache, "a") as fh:
                fh.write(json.dumps({**row, "code": code}) + "\n")
        if verbose:
            tr = " ".join(f"{x['rot_deg']:.2f}deg/{x['trans_mm']:.1f}mm{'' if x['ok'] else '!'}" for x in trials)
            extra = f"iou {row['iou']:.3f}" if "iou" in row else f"no-cloth {'ok' if row['no_cloth_ok'] else 'MISSED'}"
            if "recovered" in row:
                extra += f" rec {'ok' if row['recovered'] else row['recovery_reason']}"
                if not row["recovered"] and "loss" in row:
                    est = "hem" if row["est_mm"] is None else f"{row['est_mm']:.0f}mm"
                    extra += (f" [{row['loss']}: fold {row['truth_fold_mm']:.0f}mm {row['truth_stopped_by']}, est {est},"
                              f" pinchable {row['truth_pinchable']}/{row['candidates']}]")
            if "recovered_distance" in row:
                extra += f" paper {'ok' if row['recovered_distance'] else row['recovery_distance_reason']}"
            print(f"{row['scene']:<34} {res.status:<20} {extra:<24} {row['frame_s'] * 1000:6.0f} ms  {tr}", flush=True)
    summary = summarise(rows)
    summary["by_cloth"] = {c: {k: v for k, v in summarise([r for r in rows if r["cloth"] == c]).items()
                               if k in FIGURES or k.endswith(("_trials", "scenes"))
                               or k in ("recovery_distance_success", "recovery_losses", "recovery_truth_available")}
                           for c in sorted({r["cloth"] for r in rows})}
    summary["wall_s"] = time.perf_counter() - t_start
    summary["physics"] = check_grasp is not None
    summary["model"] = model
    summary["rows"] = rows
    return summary


LOSSES = ("hold", "gripper", "estimate", "ranking", "no_candidate", "off_cloth")


def loss_breakdown(scene, poses_world: np.ndarray, scores: np.ndarray, outcome) -> dict:
    """Where a recovery grasp was lost, from the cloth's mesh (``sim.grasp.pinch_analysis``, the pinch rule
    of ``check_grasp``) at every returned pose (world frame, best first) and the recovery's own estimate
    (``scores``: ``RecoveryResult.pose_scores``, the pinch replay on the seen depth; NaN = the free hem,
    taken on its edge). Fields: ``truth_*`` the rule at the top pose (reason, fold height above the tips
    (mm), what stopped the tips); ``truth_loose`` whether a looser gripper (``LOOSE_GRIP``: tips 1 cm
    deeper, 8 mm into the cloth, a 5 mm fold enough) pinches there; ``est_mm`` / ``est_pinchable``
    the estimate at the top pose (>= the rule's 1 cm fold; the free hem counts as pinchable);
    ``candidates``, ``truth_pinchable`` (how many returned poses the rule pinches), ``est_candidates``
    (how many the estimate calls pinchable); ``loss`` for a miss, the first that applies:

    - ``hold``: the rule pinched but the cloth was not lifted (the simulation let go);
    - ``off_cloth``: the top pose is not on the cloth (registration / segmentation);
    - ``gripper``: the mesh has something to close on there that the rule's gripper misses (fingers
      blocked by the machine, or the looser gripper pinches): the gripper model's share;
    - ``estimate``: nothing to close on there, and the estimate said there was: the fold estimate's share;
    - ``ranking``: the estimate did not call the top pose pinchable, and a lower-ranked pose pinches;
    - ``no_candidate``: the estimate did not call it pinchable and no returned pose pinches."""
    from sim.grasp import GraspCheckParams, pinch_analysis, scene_arrays, static_raycaster
    from sim.scenes import scene_from_meta

    arrays, meta = scene_arrays(scene)
    verts, faces = arrays["mesh_vertices"], arrays["mesh_faces"]
    static = static_raycaster(scene_from_meta(dict(meta, has_cloth=True)))
    p = GraspCheckParams()
    top = outcome.pinch[0]
    truth = [top.reason == "ok"] + [pinch_analysis(T, verts, faces, p, static).reason == "ok" for T in poses_world[1:]]
    loose = pinch_analysis(poses_world[0], verts, faces, LOOSE_GRIP, static)
    scores = np.asarray(scores, float)
    called = np.isnan(scores) | (scores >= p.gripper.min_fold_height_m) if len(scores) else np.zeros(len(poses_world), bool)
    row = {"truth_reason": top.reason, "truth_fold_mm": 1000 * float(top.fold_height_m),
           "truth_tip_mm": 1000 * float(top.tip_depth_m) if np.isfinite(top.tip_depth_m) else None,
           "truth_stopped_by": top.stopped_by, "truth_loose": loose.reason == "ok",
           "est_mm": None if not len(scores) or np.isnan(scores[0]) else 1000 * float(scores[0]),
           "est_pinchable": bool(called[0]) if len(called) else None, "candidates": len(poses_world),
           "truth_pinchable": int(np.sum(truth)), "est_candidates": int(np.sum(called)),
           "truth_first_rank": int(np.argmax(truth)) if any(truth) else None}
    if outcome.lifted:
        row["loss"] = None
    elif top.reason == "ok":
        row["loss"] = "hold"
    elif top.reason == "off_cloth":
        row["loss"] = "off_cloth"
    elif top.reason == "fingers_blocked" or row["truth_loose"]:
        row["loss"] = "gripper"
    elif row["est_pinchable"]:
        row["loss"] = "estimate"
    else:
        row["loss"] = "ranking" if any(truth) else "no_candidate"
    return row


def _loose_grip():
    from geometry.gripper import ParallelGripper
    from sim.grasp import GraspCheckParams

    g = ParallelGripper()
    return GraspCheckParams(gripper=ParallelGripper(max_insertion_m=g.max_insertion_m + 0.01, min_fold_height_m=0.005),
                            cloth_compression_m=0.008)


try:
    LOOSE_GRIP = _loose_grip()
except ImportError:          # no simulator: no physics, no breakdown
    LOOSE_GRIP = None


def extra_frames(path, meta: dict, arrays, n: int) -> list:
    """``n`` more noisy depth frames of a stored simulator scene (``sim.dataset.static_view_frames``, noise
    seeded by (scene seed, 50, k), k = 1..n, every draw new per frame): what a static camera streams while
    the cloth stays put. Needs ``sim``."""
    from sim.dataset import static_view_frames

    return static_view_frames(arrays, meta, n, stream=50, fixed_view=False)

def summarise(rows: list[dict]) -> dict:
    trials = [t for r in rows for t in r["trials"]]
    cloth = [r for r in rows if r["has_cloth"]]
    empty = [r for r in rows if not r["has_cloth"]]
    rec = [r["recovered"] for r in cloth if "recovered" in r]
    rec_d = [r["recovered_distance"] for r in cloth if "recovered_distance" in r]
    s = {
        "scenes": len(rows), "cloth_scenes": len(cloth), "empty_scenes": len(empty),
        "registration_trials": len(trials),
        "registration_success": float(np.mean([t["ok"] for t in trials])) if trials else None,
        "rot_err_deg_median": float(np.median([t["rot_deg"] for t in trials])) if trials else None,
        "trans_err_mm_median": float(np.median([t["trans_mm"] for t in trials])) if trials else None,
        "iou_mean": float(np.mean([r["iou"] for r in cloth])) if cloth else None,
        "iou_median": float(np.median([r["iou"] for r in cloth])) if cloth else None,
        "cloth_detected": float(np.mean([r["status"] == "ok" for r in cloth])) if cloth else None,
        "no_cloth_recognised": float(np.mean([r["no_cloth_ok"] for r in empty])) if empty else None,
        "recovery_success": float(np.mean(rec)) if rec else None,
        "recovery_trials": len(rec),
        "recovery_distance_success": float(np.mean(rec_d)) if rec_d else None,
        "recovery_distance_trials": len(rec_d),
        "recovery_losses": {k: sum(r.get("loss") == k for r in cloth) for k in LOSSES} if rec else None,
        "recovery_truth_available": sum(r.get("truth_pinchable", 0) > 0 for r in cloth) if rec else None,
        "door_err_deg_median": float(np.median([r["door_err_deg"] for r in rows if "door_err_deg" in r]))
        if any("door_err_deg" in r for r in rows) else None,
        "frame_s_median": float(np.median([r["frame_s"] for r in rows])) if rows else None,
        "registration_s_median": float(np.median([t["s"] for t in trials])) if trials else None,
    }
    s["goals_met"] = {k: (s[k] is not None and s[k] >= v) for k, v in GOALS.items()}
    return s


def format_table(s: dict) -> str:
    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)
    lines = [("scenes (cloth / empty)", f"{s['scenes']} ({s['cloth_scenes']} / {s['empty_scenes']})", ""),
             ("registration success", f(s["registration_success"], ".3f") + f" of {s['registration_trials']}", ">= 0.99"),
             ("  median rot / trans error", f(s["rot_err_deg_median"], ".2f") + " deg / " + f(s["trans_err_mm_median"], ".1f") + " mm", "< 2 / < 5"),
             ("segmentation IoU mean (median)", f(s["iou_mean"], ".3f") + f" ({f(s['iou_median'], '.3f')})", ">= 0.9"),
             ("cloth detected", f(s["cloth_detected"], ".3f"), ""),
             ("door angle error median", f(s["door_err_deg_median"], ".1f") + " deg", ""),
             ("no cloth recognised", f(s["no_cloth_recognised"], ".3f"), ">= 0.99"),
             ("recovery success (physics)", f(s["recovery_success"], ".3f") + f" of {s['recovery_trials']}", ">= 0.9"),
             ("  paper rule (farthest from drum)", f(s.get("recovery_distance_success"), ".3f") + f" of {s.get('recovery_distance_trials', 0)}", ""),
             ("frame / registration median", f(s["frame_s_median"], ".3f") + " s / " + f(s["registration_s_median"], ".3f") + " s", "")]
    w = max(len(a) for a, _, _ in lines)
    out = [f"{'washer evaluation':<{w}}  {'value':<28} goal"]
    for a, b, c in lines:
        out.append(f"{a:<{w}}  {b:<28} {c}")
    if s.get("by_cloth"):
        out.append(f"\n{'cloth':<12} {'scenes':>6}  {'registration':>16}  {'IoU mean':>8}  {'no cloth':>8}  {'recovery':>14}  {'paper rule':>14}")
        for c, b in s["by_cloth"].items():
            out.append(f"{c:<12} {b['scenes']:>6}  {f(b['registration_success'], '.3f'):>7} of {b['registration_trials']:<5}  "
                  f"{f(b['iou_mean'], '.3f'):>8}  {f(b['no_cloth_recognised'], '.3f'):>8}  "
                  f"{f(b['recovery_success'], '.3f'):>7} of {b['recovery_trials']:<3}  "
                  f"{f(b.get('recovery_distance_success'), '.3f'):>7} of {b.get('recovery_distance_trials', 0):<3}")
        out.append(f"{'goal':<12} {'':>6}  {'>= 0.99':>16}  {'>= 0.9':>8}  {'>= 0.99':>8}  {'>= 0.9':>14}")
        if any(b.get("recovery_losses") for b in s["by_cloth"].values()):
            out.append("\nrecovery misses by where they were lost (evaluate.loss_breakdown); 'pinchable in list' = "
                       "scenes where the rule pinches at least one returned pose")
            out.append(f"{'cloth':<12} {'held':>9}  " + "  ".join(f"{k:>12}" for k in LOSSES) + f"  {'pinchable in list':>17}")
            for c, b in s["by_cloth"].items():
                if not b.get("recovery_losses"):
                    continue
                n, ok = b["recovery_trials"], round(b["recovery_success"] * b["recovery_trials"])
                out.append(f"{c:<12} {f'{ok} / {n}':>9}  " + "  ".join(f"{b['recovery_losses'][k]:>12}" for k in LOSSES)
                           + f"  {b['recovery_truth_available']:>11} / {n:<3}")
    return "\n".join(out)


def write_synthetic_scenes(folder, count: int, seed: int = 0) -> Path:
    """``count`` scenes from ``geometry.synthetic_scene`` (every other one without cloth) in the simulator's
    file layout (npz: depth_m, K, T_world_camera, cloth_mask; json: scene, has_cloth, scene_params)."""
    from dataclasses import asdict

    from operators.washer.geometry import synthetic_scene

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(count):
        s = synthetic_scene(seed + i, with_cloth=i % 2 == 0)
        yaw, centre = np.pi + 0.1 * np.sin(i), np.array([0.9, 0.02, 0.0])
        c, sn = np.cos(yaw), np.sin(yaw)
        T_world_washer = np.eye(4)
        T_world_washer[:3, :3] = [[c, -sn, 0], [sn, c, 0], [0, 0, 1]]
        T_world_washer[:3, 3] = centre
        np.savez_compressed(folder / f"scene_{i:05d}.npz", depth_m=s.depth_m, K=s.K, cloth_mask=s.cloth_mask,
                            T_world_camera=T_world_washer @ np.linalg.inv(s.T_camera_washer))
        meta = {"format": "laundry-sim-scene/1", "scene": "washer", "seed": seed + i, "has_cloth": i % 2 == 0,
                "scene_params": {"washer": asdict(s.geometry), "yaw_rad": yaw, "center_m": centre.tolist()}}
        (folder / f"scene_{i:05d}.json").write_text(json.dumps(meta))
    return folder


COMMON = ("data", "seed")


def add_arguments(ap) -> None:
    """``laundry eval washer``'s own options (the common ones: ``pipeline.measure``); without ``--data``
    it evaluates on synthetic scenes written to a temporary folder."""
    ap.add_argument("--offsets", type=int, default=3, help="registration trials per scene")
    ap.add_argument("--physics", action="store_true", help="check the best grasp with sim.grasp.check_grasp")
    ap.add_argument("--limit", type=int, default=0, help="at most this many scenes (0 = all)")
    ap.add_argument("--cache", default=None, help="JSON-lines file: rows appended per scene, scenes in it skipped")
    ap.add_argument("--frames", type=int, default=RecoveryParams.fuse_frames,
                    help="frames per cloth scene with --physics: the stored one last, after N-1 more noise "
                         "realisations of it, fused for the recovery's pinch replay as the node does "
                         "(recovery, step 3; 1 = the stored frame alone)")
    ap.add_argument("--model", choices=("scene", "nominal"), default="scene",
                    help="scene: P_O of each scene's machine; nominal: the stored model for all")


def run(a) -> dict:
    if a.data is None:
        import tempfile

        count = a.limit or 8
        with tempfile.TemporaryDirectory() as tmp:
            print(f"no --data: {count} synthetic scenes (operators.washer.geometry), not the simulator's")
            s = evaluate(write_synthetic_scenes(tmp, count), offsets=a.offsets, seed=a.seed)
    else:
        s = evaluate(a.data, offsets=a.offsets, physics=a.physics, limit=a.limit, model=a.model, cache=a.cache,
                     frames=a.frames, seed=a.seed)
    return {k: v for k, v in s.items() if k != "rows"}


if __name__ == "__main__":
    import sys

    from pipeline.measure import execute

    raise SystemExit(execute("eval", "washer", sys.modules[__name__], sys.argv[1:]))
