"""Per-stage timing of ``detect_grasps`` on synthetic 224x171 (PicoFlexx-like) and 640x480 frames.

``run()`` returns, per resolution, the median milliseconds of every stage and of the total over
``repeats`` frames (after ``warmup`` frames), the median process CPU time (all threads; on a shared,
loaded machine wall time mostly measures the queue for a core, so the 1-minute load average is
reported with it), plus the targets (50 ms at 224x171, 200 ms at 640x480 on
2 cores). ``python -m operators.wrinkles.bench`` prints it as JSON.
"""

from __future__ import annotations

import time

import numpy as np

from .core import WrinkleParams, detect_grasps
from .synthetic import SceneParams, render_scene

TARGETS_MS = {"224x171": 50.0, "640x480": 200.0}


def run(repeats: int = 15, warmup: int = 2, params: WrinkleParams | None = None) -> dict:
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
        stages = {k: float(np.median([row.get(k, np.nan) for row in rows]) * 1e3) for k in rows[0]}
        out[name] = {"median_ms": stages, "max_total_ms": float(max(row["total"] for row in rows) * 1e3),
                     "median_cpu_ms": float(np.median(cpu) * 1e3), "load_average_1min": _load(),
                     "target_ms": TARGETS_MS[name], "status": r.status, "poses": int(len(r.poses))}
    return out


def _load() -> float:
    try:
        import os

        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return float("nan")


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
