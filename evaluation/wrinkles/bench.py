"""Per-stage timing of ``detect_grasps`` on synthetic 224x171 (PicoFlexx-like) and 640x480 frames.

``measure()`` returns, per resolution, the median milliseconds of every stage and of the total over
``repeats`` frames (after ``warmup`` frames), the median process CPU time (all threads; on a shared,
loaded machine wall time mostly measures the queue for a core, so the 1-minute load average is
reported with it), plus the targets (50 ms at 224x171, 200 ms at 640x480 on
2 cores). Same-run baseline of the costliest step, the sequential RANSAC planes of the
segmentation: ours (``segmentation.extract_planes``) against Open3D's ``segment_plane`` with the same
settings on the same subset (what the operator used before), median ms and the ratio.
``laundry bench wrinkles [--repeats N]`` prints it as a table and a JSON line.
"""

from __future__ import annotations

import time

import numpy as np

from evaluation.wrinkles.scenes import SceneParams, render_scene
from geometry.camera import back_project
from operators.wrinkles.core import WrinkleParams, detect_grasps
from operators.wrinkles.segmentation import extract_planes

TARGETS_MS = {"224x171": 50.0, "640x480": 200.0}


COMMON = ("repeats",)


def run(args) -> dict:
    """``laundry bench wrinkles [--repeats N]``."""
    return {"results": measure(repeats=args.repeats)}


def format_table(result: dict) -> str:
    return _table(result["results"])


def measure(repeats: int = 15, warmup: int = 2, params: WrinkleParams | None = None) -> dict:
    params = params or WrinkleParams()
    out = {}
    for w, h in ((224, 171), (640, 480)):
        scene = render_scene(SceneParams(width_px=w, height_px=h, seed=3))
        rows, cpu = [], []
        for i in range(warmup + repeats):
            c0 = time.process_time()
            r = detect_grasps(scene["depth_m"], scene["K"], params)
            if i >= warmup:
                rows.append(r.timings_s)
                cpu.append(time.process_time() - c0)
        name = f"{w}x{h}"
        planes = _planes_baseline(scene, params, repeats)
        stages = {k: float(np.median([row.get(k, np.nan) for row in rows]) * 1e3) for k in rows[0]}
        out[name] = {"median_ms": stages, "max_total_ms": float(max(row["total"] for row in rows) * 1e3),
                     "median_cpu_ms": float(np.median(cpu) * 1e3), "load_average_1min": _load(),
                     "target_ms": TARGETS_MS[name], "status": r.status, "poses": int(len(r.poses)),
                     "ransac_planes_ms": planes}
    return out


def _table(out: dict) -> str:
    lines = []
    names = list(out)
    stages = [k for k in out[names[0]]["median_ms"] if k != "total"]
    lines.append(f"{'wrinkles, ms per frame (median)':<34}" + "".join(f"{n:>12}" for n in names))
    for k in stages + ["total"]:
        lines.append(f"{k:<34}" + "".join(f"{out[n]['median_ms'].get(k, float('nan')):>12.1f}" for n in names))
    lines.append(f"{'CPU (all threads)':<34}" + "".join(f"{out[n]['median_cpu_ms']:>12.1f}" for n in names))
    lines.append(f"{'target':<34}" + "".join(f"{out[n]['target_ms']:>12.0f}" for n in names))
    lines.append(f"{'RANSAC planes: ours':<34}" + "".join(f"{out[n]['ransac_planes_ms']['ours']:>12.1f}" for n in names))
    lines.append(f"{'RANSAC planes: Open3D (baseline)':<34}"
          + "".join(f"{out[n]['ransac_planes_ms']['open3d_segment_plane']:>12.1f}" for n in names))
    lines.append(f"{'ratio ours / Open3D':<34}"
          + "".join(f"{out[n]['ransac_planes_ms']['ratio_ours_over_open3d']:>12.2f}" for n in names))
    lines.append(f"{'1-min load average':<34}" + "".join(f"{out[n]['load_average_1min']:>12.2f}" for n in names))
    return "\n".join(lines)


def _open3d_planes(points: np.ndarray, p) -> list:
    """The previous plane extraction, for the baseline: Open3D RANSAC, one plane after another."""
    import open3d as o3d

    o3d.utility.random.seed(p.random_seed)
    remaining, out = points, []
    min_pts = max(10, int(p.min_plane_fraction * len(points)))
    for _ in range(p.max_planes):
        if len(remaining) < min_pts:
            break
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(remaining))
        _, inl = pcd.segment_plane(p.ransac_distance_m, 3, p.ransac_iterations)
        if len(inl) < min_pts:
            break
        out.append(inl)
        keep = np.ones(len(remaining), bool)
        keep[np.asarray(inl, dtype=np.int64)] = False
        remaining = remaining[keep]
    return out


def _planes_baseline(scene: dict, p, repeats: int) -> dict:
    """Median wall ms of ours vs Open3D's sequential RANSAC on the segmentation's subset, same run
    (alternating, after one warm-up each)."""
    xyz, valid = back_project(scene["depth_m"], scene["K"], organized=True, dtype=np.float32)
    pts = xyz[valid]
    rng = np.random.default_rng(p.random_seed)
    sub = pts[rng.choice(len(pts), min(len(pts), p.ransac_max_points), replace=False)].astype(np.float64)
    ours, o3d = [], []
    for i in range(repeats + 1):
        t = time.perf_counter()
        extract_planes(sub, p)
        t1 = time.perf_counter()
        _open3d_planes(sub, p)
        t2 = time.perf_counter()
        if i:
            ours.append(t1 - t)
            o3d.append(t2 - t1)
    a, b = float(np.median(ours) * 1e3), float(np.median(o3d) * 1e3)
    return {"ours": a, "open3d_segment_plane": b, "ratio_ours_over_open3d": a / b}


def _load() -> float:
    try:
        import os

        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return float("nan")


if __name__ == "__main__":
    import sys

    from pipeline.measure import execute

    raise SystemExit(execute("bench", "wrinkles", sys.modules[__name__], sys.argv[1:]))
