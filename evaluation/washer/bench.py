"""``laundry bench washer``: seconds per frame of registration + difference map (goal: <= 0.5 s on 2 cores),
stage by stage, for the global search and for tracking from the previous frame's pose. Medians.

Columns: ``reg+diff s`` is the goal's scope, registration (features, RANSAC, roll search, ICP) plus the
difference map (door angle, difference) per frame, wall time; ``wall s`` / ``cpu s`` are the whole
``WasherRecovery.process`` call, which also includes the recovery poses (``poses``, sec. IV-C).

Frames: ``geometry.synthetic_scene`` (pico flexx 224 x 171, 1 % range noise, a cloth hanging out of the
door, view offsets up to 15 deg / 5 cm), seeded. The same-run baseline is the global search with the
registration on every pixel (stride 1) instead of every second one. The load average is printed with the
figures: the development machine is shared.
"""

from __future__ import annotations

import os
import time

import numpy as np

from operators.washer.core import WasherRecovery, WasherRecoveryParams
from operators.washer.geometry import synthetic_scene
from operators.washer.model import default_model


def _frames(n: int):
    return [synthetic_scene(500 + i, with_cloth=True) for i in range(n)]


def _measure(core: WasherRecovery, frames, track: bool, repeats: int) -> dict:
    walls, cpus, reg_diff, stages, ok = [], [], [], {}, 0
    for _ in range(repeats):
        for s in frames:
            init = np.linalg.inv(s.T_camera_washer) if track else None
            c0, t0 = time.process_time(), time.perf_counter()
            r = core.process(s.depth_m, s.K, T_washer_camera_init=init)
            walls.append(time.perf_counter() - t0)
            reg_diff.append(r.timings_s.get("total", walls[-1]) - r.timings_s.get("poses", 0.0))
            cpus.append(time.process_time() - c0)
            ok += r.status == "ok"
            for k, v in r.timings_s.items():
                stages.setdefault(k, []).append(v)
    return {"wall_s": float(np.median(walls)), "cpu_s": float(np.median(cpus)),
            "registration_difference_wall_s": float(np.median(reg_diff)), "frames": len(walls),
            "ok": ok, "stages_s": {k: float(np.median(v)) for k, v in stages.items()}}


COMMON = ("repeats",)


def run(args=None) -> dict:
    repeats = int(getattr(args, "repeats", 3) or 3)
    frames = _frames(4)
    model = default_model()
    core = WasherRecovery(model)
    base_params = WasherRecoveryParams()
    base_params.registration_stride_px = 1
    base = WasherRecovery(model, base_params)
    _measure(core, frames[:1], False, 1)  # warm-up (imports, caches)
    results = {"global": _measure(core, frames, False, repeats),
               "tracked": _measure(core, frames, True, repeats),
               "baseline_global_stride1": _measure(base, frames, False, 1)}
    load = os.getloadavg()
    ratio = results["baseline_global_stride1"]["wall_s"] / max(results["global"]["wall_s"], 1e-9)
    return {"bench": "washer",
            "global_registration_difference_wall_s": results["global"]["registration_difference_wall_s"],
            "tracked_registration_difference_wall_s": results["tracked"]["registration_difference_wall_s"],
            "global_wall_s": results["global"]["wall_s"], "tracked_wall_s": results["tracked"]["wall_s"],
            "baseline_wall_s": results["baseline_global_stride1"]["wall_s"], "speedup_vs_baseline": ratio,
            "load_average_1m": load[0], "cores": os.cpu_count(), "frames": len(frames), "repeats": repeats,
            "results": results}


def format_table(out: dict) -> str:
    lines = [f"washer bench: {out['frames']} frames x {out['repeats']} repeats, 224x171, load average "
             f"{out['load_average_1m']:.1f} on {out['cores']} cores",
             f"{'mode':<26} {'reg+diff s':>10} {'wall s':>8} {'cpu s':>8} {'ok':>6}  stages (median s)"]
    for name, r in out["results"].items():
        st = " ".join(f"{k.replace('registration.', '')}={v:.3f}" for k, v in r["stages_s"].items() if k != "total")
        lines.append(f"{name:<26} {r['registration_difference_wall_s']:10.3f} {r['wall_s']:8.3f} {r['cpu_s']:8.3f} "
                     f"{r['ok']:>3}/{r['frames']:<3} {st}")
    lines.append(f"global vs baseline (stride 1): {out['speedup_vs_baseline']:.2f}x faster; goal: reg+diff <= 0.5 s per frame")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    from pipeline.measure import execute

    raise SystemExit(execute("bench", "washer", sys.modules[__name__], sys.argv[1:]))
