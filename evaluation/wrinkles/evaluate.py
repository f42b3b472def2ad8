"""Evaluation of the top-ranked wrinkle grasp, with physics, against region-based baselines (paper 001 sec. II).

``laundry eval wrinkles --data DIR [DIR ...]`` (``evaluate(DIR)`` from Python):
every ``*.npz`` scene in each DIR (keys ``depth_m``, ``K``, ``T_world_camera``, ``cloth_mask``,
``ridge_map`` (> 0 = ridge); as written by the simulator or by ``evaluation.wrinkles.scenes.write_dataset``); a DIR without
scenes stands for its sub-folders that have some. Rows are grouped by cloth type (the simulator's JSON
sidecar ``cloth.name``, else the folder name). Prints a table (per cloth and method: physics success,
geometric success, n) and one JSON line. One grasp per method and scene:

* ``wrinkles``: the top-ranked pose of ``detect_grasps`` (default selection: the fold between the
  fingers, ``poses`` module docstring);
* ``wrinkles_height``: the same pipeline with the paper's selection rule (sec. VI: greatest height above
  the bin bottom, ``selection = "height"``);
* ``highest``: the highest point above the bottom (height-based, paper ref. [14]), taken on the
  smoothed projected height map (robust to flying pixels);
* ``centroid``: the cloth point nearest to the centroid of the cloth points (ref. [9]);
* ``farthest_from_border``: the cloth point farthest from the cloth region's border (ref. [15]), by a
  distance transform of the image-space cloth mask.

Region-based methods give no orientation; choice: their sliding axis is the principal axis of the
segmented cloth projected on the bottom plane, approach = -bottom normal (as for ours).

Physics success (simulated scenes: those with ``mesh_vertices``; off with ``--no-physics``): the
simulator's ``sim.grasp.check_grasp`` holds the fabric after the lift (its pinch rule: fingers stop on
the bin or in the cloth, a fold or a free edge between the pads; then MuJoCo lifts the cloth).
``physics_check(scene_path, T_world_grasp)`` is the hook: it returns a bool or ``(bool, reason)``.
A pose equal to another method's on the same scene reuses that result.

Per range bin (simulated bin scenes: ``T_world_camera``, ``bin_T_world``, ``bin_size_m``): every row
carries ``ranges`` -- camera height above the rim, tilt of the optical axis from straight down, the
bin's larger inner side -- and a second table gives each method's physics successes per bin of each
(``RANGE_BINS``), so a weak corner of a wide set (``laundry sim generate --randomize wide``) shows.
``--frames K`` (``scene_depth``): every method sees the per-pixel median of K frames of the static
view, the sensor noise drawn anew on the scene's mesh (seeded by the scene's seed), only the temporal
range noise new per frame (``sim.noise.tof``: flying pixels and dropouts stay with the view;
``--fixed-noise-fraction`` of the noise variance too), as the node fuses them (``fuse_frames``).
``no_output_with_cloth`` counts frames with cloth in view (ground-truth ``cloth_mask``) but no pose
from ``wrinkles``. ``--cache FILE`` keeps one JSON
line per scene and reuses it on the next run while the scene file, every parameter and the code
(``evaluation.cache.code_digest``) are unchanged.

Geometric check of a grasp (all must hold):
``on_cloth`` the origin projects onto a cloth pixel; ``on_ridge`` a ridge pixel's 3D point lies within
``ridge_radius_m``; ``axis_ok`` the sliding axis is within ``max_axis_error_rad`` of the true ridge
direction (modulo 180 deg, in the horizontal plane: the generator's ``ridge_direction_world`` when
the scene has it, else the principal axis of that ridge's pixels within ``direction_radius_m`` of the
grasp), for any ridge passing within ``ridge_radius_m`` (crossing wrinkles:
pinching along either works). Ridges are told apart by ``ridge_id_map`` when the scene has it
(synthetic scenes), else by 8-connected components of ``ridge_map``; ``tall_ok`` the cloth at both finger positions (``finger_offset_m`` either side of the
sliding axis) is at least ``min_ridge_height_m`` lower than under the grasp. Heights are world z.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from geometry.camera import back_project, project
from operators.wrinkles.core import WrinkleParams, detect_grasps

METHODS = ("wrinkles", "wrinkles_height", "highest", "centroid", "farthest_from_border")
# range bins of the per-range table: (key, label, bin edges); the last bin is open above
RANGE_BINS = (("height_above_rim_m", "height m", (0.0, 0.6, 0.8, 1.0)),
              ("tilt_deg", "tilt deg", (0.0, 5.0, 10.0)),
              ("bin_size_m", "bin m", (0.0, 0.45, 0.6)))


def scene_ranges(scene: dict) -> dict | None:
    """Camera height above the rim (m), tilt from straight down (deg) and the bin's larger inner side
    (m) of a simulated bin scene (arrays ``T_world_camera``, ``bin_T_world``, ``bin_size_m``), else None."""
    if not all(k in scene for k in ("T_world_camera", "bin_T_world", "bin_size_m")):
        return None
    T, B, size = (np.asarray(scene[k], dtype=np.float64) for k in ("T_world_camera", "bin_T_world", "bin_size_m"))
    if T.shape != (4, 4) or B.shape != (4, 4) or size.shape != (3,):
        return None
    return {"height_above_rim_m": float(T[2, 3] - (B[2, 3] + size[2])),
            "tilt_deg": float(np.degrees(np.arccos(np.clip(-T[2, 2], -1.0, 1.0)))),
            "bin_size_m": float(max(size[0], size[1]))}


def range_label(value: float, edges) -> str:
    """``"lo-hi"`` of the bin of ``edges`` holding ``value`` (the last bin ``">=lo"``)."""
    k = int(np.searchsorted(edges, value, side="right")) - 1
    k = min(max(k, 0), len(edges) - 1)
    return f">={edges[k]:g}" if k == len(edges) - 1 else f"{edges[k]:g}-{edges[k + 1]:g}"


def summarise_ranges(rows: list) -> dict:
    """Per ``RANGE_BINS`` variable and bin: frames and each method's physics successes (held, n)."""
    out: dict = {}
    for key, _, edges in RANGE_BINS:
        per: dict = {}
        for r in rows:
            rg = r.get("ranges")
            if not rg:
                continue
            b = per.setdefault(range_label(rg[key], edges), {"frames": 0, "methods": {}})
            b["frames"] += 1
            for m, x in r["methods"].items():
                if x.get("physics") is not None:
                    h = b["methods"].setdefault(m, [0, 0])
                    h[0] += int(bool(x["physics"]))
                    h[1] += 1
        if per:
            out[key] = dict(sorted(per.items(), key=lambda kv: float(kv[0].lstrip(">=").split("-")[0])))
    return out


def format_ranges(ranges: dict) -> str:
    """Text table of ``summarise_ranges``: one line per range bin, physics held/n per method."""
    lines = [f"{'range':<10} {'bin':<9} {'n':>3} " + " ".join(f"{m:>20}" for m in METHODS)]
    for key, label, _ in RANGE_BINS:
        for b, v in ranges.get(key, {}).items():
            cells = []
            for m in METHODS:
                h = v["methods"].get(m)
                cells.append(f"{f'{h[0]}/{h[1]} {h[0] / h[1]:.2f}' if h and h[1] else '-':>20}")
            lines.append(f"{label:<10} {b:<9} {v['frames']:>3} " + " ".join(cells))
    return "\n".join(lines)


@dataclass
class GraspCheckParams:
    ridge_radius_m: float = 0.015
    direction_radius_m: float = 0.06
    max_axis_error_rad: float = np.deg2rad(20.0)
    finger_offset_m: float = 0.03
    min_ridge_height_m: float = 0.01
    cloth_height_m: float = 0.006      # segmented points this far above the bottom are cloth (baselines)


def _frame(origin, x, n_up):
    x = x - (x @ n_up) * n_up
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 2], T[:3, 3] = x, -n_up, origin
    T[:3, 1] = np.cross(-n_up, x)
    return T


def baseline_grasps(result, depth_m: np.ndarray, K: np.ndarray, cloth_height_m: float) -> dict:
    """Region-based grasps (camera frame) from the segmented cloud of ``result``; empty if none."""
    if result.bottom_plane is None or result.entropy_image is None:
        return {}
    n, d = result.bottom_plane[:3], result.bottom_plane[3]
    xyz, valid = back_project(depth_m, K, organized=True, dtype=np.float32)
    interior = np.isfinite(result.entropy_image)
    h = xyz @ n + d
    cloth = interior & valid & (h > cloth_height_m)
    if cloth.sum() < 10:
        return {}
    pts = xyz[cloth].astype(np.float64)
    flat = pts - np.outer(pts @ n + d, n)
    c = flat.mean(axis=0)
    _, _, vt = np.linalg.svd(flat - c, full_matrices=False)
    axis = vt[0]
    pm = result.projected
    if pm is not None and pm.valid.any():    # highest cell of the smoothed projected map (robust to
        h = np.where(pm.valid, pm.height_m, -np.inf)   # flying pixels), back in 3D
        i, j = np.unravel_index(np.argmax(h), h.shape)
        top = pm.to_camera(np.array([pm.lower_uv_m[0] + (i + 0.5) * pm.resolution_m,
                                     pm.lower_uv_m[1] + (j + 0.5) * pm.resolution_m, h[i, j]]))
    else:
        top = pts[np.argmax(pts @ n)]
    out = {"highest": _frame(top, axis, n)}
    out["centroid"] = _frame(pts[np.argmin(np.linalg.norm(flat - c, axis=1))], axis, n)
    dist = ndimage.distance_transform_edt(cloth)
    v, u = np.unravel_index(np.argmax(dist), dist.shape)
    out["farthest_from_border"] = _frame(xyz[v, u].astype(np.float64), axis, n)
    return out


def check_grasp(T_cam_grasp: np.ndarray, scene: dict, p: GraspCheckParams) -> dict:
    """The geometric check of one camera-frame grasp against the scene's ground truth."""
    K, T_wc = scene["K"], scene["T_world_camera"]
    xyz, valid = back_project(scene["depth_m"], K, organized=True, dtype=np.float32)
    o = T_cam_grasp[:3, 3]
    out = {"on_cloth": False, "on_ridge": False, "axis_ok": False, "tall_ok": False, "axis_error_deg": np.nan,
           "prominence_m": np.nan}
    if o[2] <= 0:
        return out
    u, v = project(o, K)
    H, W = scene["depth_m"].shape
    iu, iv = int(round(u)), int(round(v))
    if 0 <= iv < H and 0 <= iu < W:
        out["on_cloth"] = bool(scene["cloth_mask"][max(iv - 1, 0):iv + 2, max(iu - 1, 0):iu + 2].any())
    up_cam = T_wc[:3, :3].T @ np.array([0.0, 0.0, 1.0])          # world z in the camera frame
    ridge = (np.asarray(scene["ridge_map"]) > 0) & valid
    if ridge.any():
        if "ridge_id_map" in scene:          # synthetic truth: which ridge each pixel belongs to
            ids = np.asarray(scene["ridge_id_map"])[ridge]
        else:                                # otherwise: 8-connected ridge components
            ids = ndimage.label(ridge, structure=np.ones((3, 3), bool))[0][ridge]
        rp = xyz[ridge].astype(np.float64)
        dist = np.linalg.norm(rp - o, axis=1)
        out["on_ridge"] = bool(dist.min() <= p.ridge_radius_m)
        x = T_cam_grasp[:3, 0] - (T_cam_grasp[:3, 0] @ up_cam) * up_cam
        errors = []
        # every ridge passing under the fingers counts (crossing wrinkles: a pinch along either works)
        known = scene.get("ridge_direction_world") if "ridge_id_map" in scene else None
        for rid in np.unique(ids[dist <= max(p.ridge_radius_m, dist.min())]):
            if known is not None and 0 <= rid < len(known):
                axis = T_wc[:3, :3].T @ np.asarray(known[rid], dtype=np.float64)
            else:
                near = (ids == rid) & (dist <= p.direction_radius_m)
                q = rp[near] - np.outer(rp[near] @ up_cam, up_cam)
                if len(q) < 3:
                    continue
                axis = np.linalg.svd(q - q.mean(axis=0), full_matrices=False)[2][0]
            axis = axis - (axis @ up_cam) * up_cam
            cosang = abs(axis @ x) / max(np.linalg.norm(x) * np.linalg.norm(axis), 1e-12)
            errors.append(float(np.degrees(np.arccos(min(1.0, cosang)))))
        if errors:
            out["axis_error_deg"] = min(errors)
            out["axis_ok"] = bool(np.deg2rad(out["axis_error_deg"]) <= p.max_axis_error_rad)
    pts = xyz[valid].astype(np.float64)
    heights = pts @ up_cam
    flat = pts - np.outer(heights, up_cam)
    tree = cKDTree(flat)
    y = T_cam_grasp[:3, 1] - (T_cam_grasp[:3, 1] @ up_cam) * up_cam
    y /= max(np.linalg.norm(y), 1e-12)
    o_flat = o - (o @ up_cam) * up_cam
    _, idx = tree.query([o_flat, o_flat + p.finger_offset_m * y, o_flat - p.finger_offset_m * y])
    h_c, h_l, h_r = heights[idx]
    out["prominence_m"] = float(h_c - max(h_l, h_r))
    out["tall_ok"] = bool(out["prominence_m"] >= p.min_ridge_height_m)
    out["success"] = out["on_cloth"] and out["on_ridge"] and out["axis_ok"] and out["tall_ok"]
    return out


def sim_physics_check(scene_path, T_world_grasp: np.ndarray) -> tuple[bool, str]:
    """The simulator's physics grasp check (``sim.grasp.check_grasp``): is the fabric held after the lift?"""
    from sim.grasp import check_grasp as sim_check_grasp

    out = sim_check_grasp(str(scene_path), np.asarray(T_world_grasp, dtype=np.float64))
    reason = out.reason if out.reason != "ok" or out.fabric_held else "dropped"
    return bool(out.fabric_held), reason


_FAILED = {"success": False, "on_cloth": False, "on_ridge": False, "axis_ok": False, "tall_ok": False,
           "axis_error_deg": float("nan"), "prominence_m": float("nan")}


def scene_group(path: Path) -> str:
    """Cloth type of a scene (the simulator's JSON sidecar), else its folder's name."""
    side = path.with_suffix(".json")
    if side.exists():
        import json

        try:
            cloth = json.loads(side.read_text()).get("cloth") or {}
            if cloth.get("name"):
                return str(cloth["name"])
        except (ValueError, OSError):
            pass
    return path.parent.name


def scene_files(paths) -> list[Path]:
    """``*.npz`` scenes of each path: a file, a folder with scenes, or a folder of such folders."""
    out = []
    for p in map(Path, paths):
        if p.is_file():
            out.append(p)
        elif any(p.glob("*.npz")):
            out.extend(sorted(p.glob("*.npz")))
        elif p.is_dir():
            out.extend(sorted(q for d in sorted(x for x in p.iterdir() if x.is_dir()) for q in d.glob("*.npz")))
    return out


def scene_depth(path, scene: dict, frames: int = 1, fixed_noise_fraction: float = 0.0) -> np.ndarray:
    """The depth every method sees: the stored frame (``frames`` 1), else the per-pixel median
    (``operators.depth_fusion.fuse_depth``, as the node fuses) of ``frames`` frames of the static view
    drawn anew on the scene's mesh (``sim.dataset.static_view_frames``: the temporal range noise new per
    frame, flying pixels, dropouts and ``fixed_noise_fraction`` of the noise variance fixed per view).
    Scenes without a mesh and JSON sidecar: the stored frame."""
    if frames <= 1 or "mesh_vertices" not in scene or not len(scene["mesh_vertices"]):
        return scene["depth_m"]
    import json

    from operators.depth_fusion import fuse_depth
    from sim.dataset import static_view_frames
    from sim.noise import ToFParams

    meta = json.loads(Path(path).with_suffix(".json").read_text())
    noise = ToFParams(fixed_noise_fraction=fixed_noise_fraction)
    return fuse_depth(static_view_frames(scene, meta, frames, noise=noise))


def evaluate_scene(path, params: WrinkleParams, check: GraspCheckParams, physics_check=None, frames: int = 1,
                   fixed_noise_fraction: float = 0.0) -> dict:
    """Every method's grasp on one scene: geometric check, physics (if given), status; ``frames``: the
    depth of that many fused frames of the static view (``scene_depth``)."""
    path = Path(path)
    with np.load(path) as z:
        scene = {k: z[k] for k in z.files}
    depth = scene_depth(path, scene, frames, fixed_noise_fraction)
    r = detect_grasps(depth, scene["K"], params)
    grasps = baseline_grasps(r, depth, scene["K"], check.cloth_height_m)
    if r.best is not None:
        grasps["wrinkles"] = r.best
    paper = detect_grasps(depth, scene["K"], replace(params, selection="height"))
    if paper.best is not None:
        grasps["wrinkles_height"] = paper.best
    row = {"scene": str(path), "group": scene_group(path), "status": r.status, "detail": r.detail, "methods": {},
           "frames": int(frames),
           "ranges": scene_ranges(scene),
           "cloth_px": int(np.count_nonzero(scene["cloth_mask"])) if "cloth_mask" in scene else None}
    done: list = []                                  # (pose, physics result) already simulated
    for m in METHODS:
        if m not in grasps:
            row["methods"][m] = dict(_FAILED, physics=False if physics_check else None, physics_reason="no_grasp")
            continue
        g = check_grasp(grasps[m], scene, check)
        g = {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v)) for k, v in g.items()}
        g["success"] = bool(g.get("success", False))
        if physics_check is not None:
            T_w = scene["T_world_camera"] @ grasps[m]
            hit = next((res for T, res in done if np.allclose(T, T_w, atol=1e-9)), None)
            if hit is None:
                res = physics_check(str(path), T_w)
                hit = (bool(res[0]), str(res[1])) if isinstance(res, tuple) else (bool(res), "")
                done.append((T_w, hit))
            g["physics"], g["physics_reason"] = hit
        else:
            g["physics"], g["physics_reason"] = None, ""
        row["methods"][m] = g
    return row


def fold_calibration(scene: dict, params: WrinkleParams, static=None, max_poses: int = 0) -> list:
    """The selection's fold estimate against the physics pinch rule's fold measure, for every ranked
    pose (the first ``max_poses``; 0 = all) of one scene with a cloth mesh (``depth_m``, ``K``,
    ``T_world_camera``, ``mesh_vertices`` and ``mesh_faces`` in the world frame; ``static``: what
    ``sim.grasp.pinch_analysis`` takes, e.g. the scene's ``sim.scenes.Scene``). Per pose: ``rank``,
    ``estimate_m`` (``poses.fold_heights`` of the pose itself), ``score_m`` (the ranking's mean over
    the 9 variants), ``physics_m`` (``PinchAnalysis.fold_height_m``: highest fabric between the pads
    above where the physics fingertips stop), ``physics_ok`` (the pinch rule holds) and
    ``stopped_by``."""
    from sim.grasp import GraspCheckParams as PhysicsParams, pinch_analysis
    from operators.wrinkles.poses import fold_heights

    r = detect_grasps(scene["depth_m"], scene["K"], params)
    if r.best is None or r.projected is None:
        return []
    pm = r.projected
    P = r.poses[:max_poses] if max_poses else r.poses
    est = fold_heights(P, pm.height_m, pm.origin, pm.axes, pm.lower_uv_m, pm.resolution_m, params)
    out = []
    for i, T in enumerate(P):
        a = pinch_analysis(scene["T_world_camera"] @ T, scene["mesh_vertices"], scene["mesh_faces"],
                           PhysicsParams(), static)
        out.append({"rank": i, "estimate_m": float(est[i]), "score_m": float(r.pose_fold_heights_m[i]),
                    "physics_m": float(a.fold_height_m), "physics_ok": a.reason == "ok",
                    "stopped_by": a.stopped_by})
    return out


def calibration_summary(pairs: list) -> dict:
    """Bias of the fold estimate (estimate - physics, m) over ``fold_calibration`` rows, and how often
    the pinch rule holds per band of the ranking score."""
    fin = [q for q in pairs if np.isfinite(q["estimate_m"]) and q["estimate_m"] > -1.0]
    if not fin:
        return {"n": 0}
    e = np.array([q["estimate_m"] - q["physics_m"] for q in fin])
    top = [q for q in fin if q["rank"] == 0]
    out = {"n": len(fin), "median_bias_m": float(np.median(e)), "mean_bias_m": float(e.mean()),
           "bias_p10_m": float(np.percentile(e, 10)), "bias_p90_m": float(np.percentile(e, 90)),
           "top1_n": len(top), "top1_pinch_ok": int(sum(q["physics_ok"] for q in top)),
           "top1_median_bias_m": float(np.median([q["estimate_m"] - q["physics_m"] for q in top])) if top else float("nan"),
           "pinch_ok_by_score": {}}
    score = np.array([q["score_m"] for q in pairs])
    ok = np.array([q["physics_ok"] for q in pairs])
    for lo, hi in ((-np.inf, 0.0), (0.0, 0.004), (0.004, 0.006), (0.006, 0.008), (0.008, 0.010), (0.010, np.inf)):
        sel = (score >= lo) & (score < hi)
        if sel.any():
            out["pinch_ok_by_score"][f"[{lo * 100:g}, {hi * 100:g}) cm"] = [int(ok[sel].sum()), int(sel.sum())]
    return out


def summarise(rows: list) -> dict:
    """Success rates per method over ``rows`` of ``evaluate_scene``."""
    statuses: dict = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    out = {"frames": len(rows), "status_counts": statuses, "methods": {},
           "no_output_with_cloth": sum(1 for r in rows if (r.get("cloth_px") or 0) > 0
                                       and r["methods"].get("wrinkles", {}).get("physics_reason") == "no_grasp")}
    for m in METHODS:
        per = [r["methods"][m] for r in rows if m in r["methods"]]
        if not per:
            continue
        s = {k: float(np.mean([x[k] for x in per])) for k in ("success", "on_cloth", "on_ridge", "axis_ok", "tall_ok")}
        err = [x["axis_error_deg"] for x in per if np.isfinite(x["axis_error_deg"])]
        s["median_axis_error_deg"] = float(np.median(err)) if err else float("nan")
        s["n"] = len(per)
        phys = [x["physics"] for x in per if x.get("physics") is not None]
        if phys:
            s["physics_success"] = float(np.mean(phys))
            s["physics_held"] = int(sum(phys))
            reasons: dict = {}
            for x in per:
                if not x["physics"]:
                    reasons[x["physics_reason"]] = reasons.get(x["physics_reason"], 0) + 1
            s["physics_failures"] = reasons
        out["methods"][m] = s
    return out


def evaluate(data_dir, params: WrinkleParams | None = None, check: GraspCheckParams | None = None,
             physics_check: Callable | None = None) -> dict:
    """Success rates of every method over the scenes in ``data_dir`` (see module docstring)."""
    params, check = params or WrinkleParams(), check or GraspCheckParams()
    return summarise([evaluate_scene(f, params, check, physics_check) for f in scene_files([data_dir])])


def format_groups(groups: dict) -> str:
    """Text table: per group (cloth) and method, physics success, geometric success, n."""
    lines = [f"{'cloth':<14} {'method':<22} {'physics':>14} {'geometric':>10} {'n':>4}"]
    for g, summ in groups.items():
        for m, s in summ["methods"].items():
            if "physics_success" in s:
                phys = f"{s['physics_held']}/{s['n']} {s['physics_success']:.2f}"
            else:
                phys = "-"
            lines.append(f"{g:<14} {m:<22} {phys:>14} {s['success']:>10.2f} {s['n']:>4}")
        lines.append(f"{'':<14} statuses {summ['status_counts']}; no output with cloth in view "
                     f"{summ.get('no_output_with_cloth', 0)}")
    return "\n".join(lines)


def _params_key(params, check, frames: int = 1, fixed_noise_fraction: float = 0.0) -> str:
    from evaluation.cache import code_digest
    from sim.grasp import GraspCheckParams as PhysicsParams

    key = repr((params, check, PhysicsParams())) + f" code={code_digest()}"
    return key if frames <= 1 else key + f" frames={frames} fixed_noise_fraction={fixed_noise_fraction}"


def _work(args):
    f, params, check, physics, frames, fixed = args
    try:
        return evaluate_scene(f, params, check, sim_physics_check if physics else None, frames, fixed)
    except (OSError, ValueError, KeyError, EOFError) as exc:     # an unreadable scene file: skip it, say so
        import sys

        print(f"skipped {f}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return None


COMMON = ("data", "jobs", "seed", "rows")


def add_arguments(ap) -> None:
    """``laundry eval wrinkles``'s own options (the common ones: ``pipeline.measure``)."""
    ap.set_defaults(seed=100)
    ap.add_argument("--count", type=int, default=20, help="synthetic scenes when no --data is given (seed: --seed)")
    ap.add_argument("--no-physics", action="store_true", help="skip sim.grasp.check_grasp (~5-15 s per grasp)")
    ap.add_argument("--limit", type=int, default=0, help="at most this many scenes per folder group (0 = all)")
    ap.add_argument("--cache", default="", help="JSON-lines file of per-scene results, reused when unchanged")
    ap.add_argument("--frames", type=int, default=1,
                    help="fused depth frames per scene (per-pixel median, as the node's fuse_frames): the sensor "
                         "noise drawn anew on the scene's mesh, seeded; 1 = the stored frame")
    ap.add_argument("--fixed-noise-fraction", type=float, default=0.0,
                    help="with --frames > 1: share of the range-noise variance fixed per view (not averaged "
                         "out by fusion; sim.noise.ToFParams)")
    ap.add_argument("--fold-calibration", action="store_true",
                    help="instead: the fold estimate of every ranked pose against the physics pinch rule's "
                         "fold measure (simulated scenes; no lift, ~1 s per scene), per cloth")


def run(a) -> dict:
    """Without ``--data``: ``--count`` synthetic scenes (``evaluation.wrinkles.scenes.write_dataset``), no physics."""
    import json
    import tempfile

    from evaluation.wrinkles.scenes import write_dataset

    a.data = list(a.data or [])
    if a.fold_calibration:
        return _fold_calibration(scene_files(a.data))
    params, check = WrinkleParams(), GraspCheckParams()
    with tempfile.TemporaryDirectory() as tmp:
        files = scene_files(a.data) if a.data else []
        if not a.data:
            write_dataset(tmp, a.count, a.seed)
            files = scene_files([tmp])
        if a.limit:
            by: dict = {}
            for f in files:
                by.setdefault(scene_group(f), []).append(f)
            files = [f for fs in by.values() for f in fs[:a.limit]]
        frames, fixed = max(1, int(getattr(a, "frames", 1))), float(getattr(a, "fixed_noise_fraction", 0.0))
        key = _params_key(params, check, frames, fixed)
        cached: dict = {}
        if a.cache and Path(a.cache).exists():
            for line in Path(a.cache).read_text().splitlines():
                try:
                    c = json.loads(line)
                except ValueError:
                    continue
                cached[(c["scene"], c["mtime"], c["key"], c["physics"])] = c["row"]
        jobs, rows = [], {}
        for f in files:
            physics = (not a.no_physics) and bool(a.data) and "mesh_vertices" in np.load(f).files
            k = (str(f), f.stat().st_mtime, key, physics)
            if k in cached:
                rows[str(f)] = cached[k]
            else:
                jobs.append((f, params, check, physics, frames, fixed))
        # round-robin over cloth types: an interrupted run has results for each
        by_group: dict = {}
        for j in jobs:
            by_group.setdefault(scene_group(j[0]), []).append(j)
        queues = list(by_group.values())
        jobs = [q[i] for i in range(max(map(len, queues), default=0)) for q in queues if i < len(q)]
        pool = None
        if a.jobs > 1 and len(jobs) > 1:
            import multiprocessing as mp

            pool = mp.get_context("spawn").Pool(a.jobs)
        try:
            for (f, _, _, physics, _, _), row in zip(jobs, pool.imap(_work, jobs) if pool else map(_work, jobs)):
                if row is None:
                    continue
                rows[str(f)] = row
                if a.cache:                                  # as each scene is done: an interrupted run resumes
                    with open(a.cache, "a") as fh:
                        fh.write(json.dumps({"scene": str(f), "mtime": f.stat().st_mtime, "key": key,
                                             "physics": physics, "row": row}, default=float) + "\n")
        finally:
            if pool:
                pool.close()
        ordered = [rows[str(f)] for f in files if str(f) in rows]
        if a.rows:
            for r in ordered:
                ms = " ".join(f"{m}:{'P' if x.get('physics') else ('-' if x.get('physics') is None else 'x')}"
                              f"{'G' if x['success'] else 'x'}" for m, x in r["methods"].items())
                print(f"{r['group']:<12} {Path(r['scene']).name:<18} {r['status']:<16} {ms}")
        groups: dict = {}
        for r in ordered:
            groups.setdefault(r["group"] if a.data else "synthetic", []).append(r)
        summaries = {g: summarise(rs) for g, rs in groups.items()}
        if len(summaries) > 1:
            summaries["all"] = summarise(ordered)
    return {"groups": summaries, "ranges": summarise_ranges(ordered), "frames": frames,
            "fixed_noise_fraction": fixed}


def _fold_calibration(files) -> dict:
    from sim.dataset import load_sample
    from sim.scenes import scene_from_meta

    by: dict = {}
    for f in files:
        arrays, meta = load_sample(f)
        if "mesh_vertices" not in arrays or not len(arrays["mesh_vertices"]):
            continue
        by.setdefault(scene_group(Path(f)), []).extend(
            fold_calibration(arrays, WrinkleParams(), scene_from_meta(meta)))
    by["all"] = [q for g in list(by) for q in by[g]]
    out = {g: calibration_summary(q) for g, q in by.items()}
    return {"eval": "wrinkles_fold_calibration", "groups": out}


def format_table(result: dict) -> str:
    """The table of ``run``'s result: per cloth and method, or the fold calibration's per cloth."""
    if result.get("eval") != "wrinkles_fold_calibration":
        table = format_groups(result["groups"])
        return table + ("\n" + format_ranges(result["ranges"]) if result.get("ranges") else "")
    lines = [f"{'cloth':<12} {'poses':>6} {'bias median':>12} {'mean':>7} {'p10..p90':>14} {'top-1 pinch':>12}"]
    for g, c in result["groups"].items():
        if c["n"]:
            lines.append(f"{g:<12} {c['n']:>6} {c['median_bias_m'] * 100:>10.2f}cm {c['mean_bias_m'] * 100:>6.2f} "
                         f"{c['bias_p10_m'] * 100:>6.2f}..{c['bias_p90_m'] * 100:.2f} {c['top1_pinch_ok']:>6}/{c['top1_n']}")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    from pipeline.measure import execute

    raise SystemExit(execute("eval", "wrinkles", sys.modules[__name__], sys.argv[1:]))
