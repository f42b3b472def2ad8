"""Geometric evaluation of the top-ranked wrinkle grasp against region-based baselines (paper 001 sec. II).

``evaluate(data_dir)`` reads every ``*.npz`` scene in ``data_dir`` (keys ``depth_m``, ``K``,
``T_world_camera``, ``cloth_mask``, ``ridge_map`` (> 0 = ridge); as written by the simulator or by
``synthetic.write_dataset``) and checks one grasp per method:

* ``wrinkles``: the top-ranked pose of ``detect_grasps``;
* ``highest``: the highest point above the bottom (height-based, paper ref. [14]), taken on the
  smoothed projected height map (robust to flying pixels);
* ``centroid``: the cloth point nearest to the centroid of the cloth points (ref. [9]);
* ``farthest_from_border``: the cloth point farthest from the cloth region's border (ref. [15]), by a
  distance transform of the image-space cloth mask.

Region-based methods give no orientation; choice: their sliding axis is the principal axis of the
segmented cloth projected on the bottom plane, approach = -bottom normal (as for ours).

Geometric check of a grasp (all must hold):
``on_cloth`` the origin projects onto a cloth pixel; ``on_ridge`` a ridge pixel's 3D point lies within
``ridge_radius_m``; ``axis_ok`` the sliding axis is within ``max_axis_error_rad`` of the true ridge
direction (modulo 180 deg, in the horizontal plane: the generator's ``ridge_direction_world`` when
the scene has it, else the principal axis of that ridge's pixels within ``direction_radius_m`` of the
grasp), for any ridge passing within ``ridge_radius_m`` (crossing wrinkles:
pinching along either works). Ridges are told apart by ``ridge_id_map`` when the scene has it
(synthetic scenes), else by 8-connected components of ``ridge_map``; ``tall_ok`` the cloth at both finger positions (``finger_offset_m`` either side of the
sliding axis) is at least ``min_ridge_height_m`` lower than under the grasp. Heights are world z.

``physics_check(scene_path, T_world_grasp) -> bool`` is called for every method's grasp when given,
and its success rate reported; ``sim_physics_check`` wraps the simulator's ``sim.grasp.check_grasp``
(the fabric is held after the lift). It simulates ~10 s per grasp: use it on a few scenes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .core import WrinkleParams, detect_grasps
from .segmentation import back_project

METHODS = ("wrinkles", "highest", "centroid", "farthest_from_border")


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
    xyz, valid = back_project(depth_m, K)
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
    xyz, valid = back_project(scene["depth_m"], K)
    o = T_cam_grasp[:3, 3]
    out = {"on_cloth": False, "on_ridge": False, "axis_ok": False, "tall_ok": False, "axis_error_deg": np.nan,
           "prominence_m": np.nan}
    if o[2] <= 0:
        return out
    u, v = K[0, 0] * o[0] / o[2] + K[0, 2], K[1, 1] * o[1] / o[2] + K[1, 2]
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


def sim_physics_check(scene_path, T_world_grasp: np.ndarray) -> bool:
    """The simulator's physics grasp check (``sim.grasp.check_grasp``): is the fabric held after the lift?"""
    from sim.grasp import check_grasp as sim_check_grasp

    return bool(sim_check_grasp(str(scene_path), np.asarray(T_world_grasp, dtype=np.float64)).fabric_held)


def evaluate(data_dir, params: WrinkleParams | None = None, check: GraspCheckParams | None = None,
             physics_check: Callable[[str, np.ndarray], bool] | None = None) -> dict:
    """Success rates of every method over the scenes in ``data_dir`` (see module docstring)."""
    params, check = params or WrinkleParams(), check or GraspCheckParams()
    files = sorted(Path(data_dir).glob("*.npz"))
    per = {m: [] for m in METHODS}
    physics = {m: [] for m in METHODS}
    statuses: dict = {}
    for f in files:
        with np.load(f) as z:
            scene = {k: z[k] for k in z.files}
        r = detect_grasps(scene["depth_m"], scene["K"], params)
        statuses[r.status] = statuses.get(r.status, 0) + 1
        grasps = baseline_grasps(r, scene["depth_m"], scene["K"], check.cloth_height_m)
        if r.best is not None:
            grasps["wrinkles"] = r.best
        for m in METHODS:
            if m not in grasps:
                per[m].append({"success": False, "on_cloth": False, "on_ridge": False, "axis_ok": False,
                               "tall_ok": False, "axis_error_deg": np.nan, "prominence_m": np.nan})
                continue
            per[m].append(check_grasp(grasps[m], scene, check))
            if physics_check is not None:
                physics[m].append(bool(physics_check(str(f), scene["T_world_camera"] @ grasps[m])))
    summary = {"frames": len(files), "status_counts": statuses, "methods": {}}
    for m in METHODS:
        rows = per[m]
        if not rows:
            continue
        s = {k: float(np.mean([r[k] for r in rows])) for k in ("success", "on_cloth", "on_ridge", "axis_ok", "tall_ok")}
        err = [r["axis_error_deg"] for r in rows if np.isfinite(r["axis_error_deg"])]
        s["median_axis_error_deg"] = float(np.median(err)) if err else float("nan")
        if physics[m]:
            s["physics_success"] = float(np.mean(physics[m]))
        summary["methods"][m] = s
    return summary


def main(argv=None) -> None:
    import argparse
    import json
    import tempfile

    from .synthetic import write_dataset

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_dir", nargs="?", help="directory of npz scenes (default: generate synthetic ones)")
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--physics", action="store_true", help="also run sim.grasp.check_grasp (slow)")
    a = ap.parse_args(argv)
    if a.data_dir:
        print(json.dumps(evaluate(a.data_dir, physics_check=sim_physics_check if a.physics else None), indent=2))
        return
    with tempfile.TemporaryDirectory() as tmp:
        write_dataset(tmp, a.count, a.seed)
        print(json.dumps(evaluate(tmp), indent=2))


if __name__ == "__main__":
    main()
