"""Settled scenes per hour per core and render + noise ms per frame of the simulated world (``laundry bench sim``)."""

from __future__ import annotations

import time

import numpy as np

from sim.camera import PROFILES, sample_camera_pose
from sim.dataset import make_sample, render_frame
from sim.geometry import merge_convex_parts
from sim.render import Renderer


COMMON = ("seed", "repeats")


def add_arguments(parser) -> None:
    parser.add_argument("--scenes", type=int, default=2, help="scenes to simulate for the physics figure (default 2)")
    parser.add_argument("--cloth", default="hand_towel", help="cloth of the scenes (default hand_towel)")


def run(args) -> dict:
    """``laundry bench sim [--scenes N] [--repeats R]``: R x 10 frames per camera profile."""
    return measure(scenes=args.scenes, frames=10 * args.repeats, cloth=args.cloth, seed=args.seed)


def format_table(fig: dict) -> str:
    return "\n".join([f"{'figure':40s} value"] + [f"{k:40s} {v}" for k, v in fig.items()])


def measure(*, scenes: int = 2, frames: int = 10, cloth: str = "hand_towel", seed: int = 0) -> dict:
    """Simulate ``scenes`` bin scenes (one process, so per core), then render ``frames`` frames per
    camera profile of the first kept scene with fresh camera poses; returns the figures."""
    t0, c0 = time.perf_counter(), time.process_time()
    kept, attempts, sample = 0, 0, None
    physics_s = []
    s = seed * 1_000_000
    while kept < scenes and attempts < 4 * scenes:
        smp, stats = make_sample("bin", cloth, s + attempts)
        attempts += 1
        physics_s.append(stats["wall_s"])
        if smp is not None:
            kept += 1
            sample = sample or smp
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # wall-clock figure, and the same from this process's CPU time (MuJoCo steps on one thread), which
    # is what an idle core would give on a shared, loaded machine
    fig = {"scenes_kept": kept, "scene_attempts": attempts,
           "settled_scenes_per_hour_per_core": round(3600 * kept / wall, 1) if wall else 0.0,
           "settled_scenes_per_hour_per_core_cpu_time": round(3600 * kept / cpu, 1) if cpu else 0.0,
           "seconds_per_attempt": round(float(np.mean(physics_s)), 2) if physics_s else None}
    if sample is not None:
        a = sample.arrays
        verts, faces = a["mesh_vertices"], a["mesh_faces"]
        sv, sf = merge_convex_parts(sample.scene.parts)
        renderer = Renderer(sv, sf, verts, faces)
        for name, prof in PROFILES.items():
            rng = np.random.default_rng(1)
            r_ms, n_ms = [], []
            c1 = time.process_time()
            for _ in range(frames):
                T = sample_camera_pose(sample.scene, prof, rng)
                f = render_frame(sample.scene, sample.spec, verts, faces, prof, T, rng, renderer=renderer,
                                 with_ground_truth=False)
                r_ms.append(f.render_ms)
                n_ms.append(f.noise_ms)
            fig[f"{name}_render_noise_cpu_ms"] = round((time.process_time() - c1) * 1e3 / frames, 2)
            fig[f"{name}_render_ms"] = round(float(np.median(r_ms)), 2)
            fig[f"{name}_noise_ms"] = round(float(np.median(n_ms)), 2)
            fig[f"{name}_render_noise_ms"] = round(float(np.median(np.add(r_ms, n_ms))), 2)
    return fig


__all__ = ["measure", "run"]
