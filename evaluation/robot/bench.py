"""Controller tick time: our task-priority controller against pink, same targets, same run.

Rounds are interleaved (every controller in each round, ``repeats`` rounds, medians reported) and
the machine's load is printed before and after, with one verdict line per target (pinv <= 0.5 ms;
the QP form at or below pink's fastest solver).

One tick = one Pinocchio pass + every task + the solve, for the paper's five tasks on a 7-DoF arm
(joint limits, end-effector pose, elbow, manipulability, velocity minimiser). The end-effector
target moves on a 10 cm circle at 0.25 Hz (ours gets its velocity as feed-forward; pink's
frame task is dead-beat) so that every tick does real work; q is integrated at ``dt``.

pink (weighted QP, not a strict hierarchy) gets the same tasks: ``FrameTask`` on the tool,
``FrameTask`` on the elbow with zero orientation cost, ``ManipulabilityTask``, ``DampingTask``, with
its default configuration and velocity limits (its joint-limit handling); it is timed with every
installed QP backend it can use and the fastest is reported.

Run: ``python -m evaluation.robot.bench`` or ``laundry bench control`` (prints a table; ``run()`` returns the figures).
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np

from robot.controller import ControllerParams, TaskPriorityController
from robot.model import load_arm


def _targets(arm, ticks: int, dt: float, radius_m: float = 0.1, freq_hz: float = 0.25):
    """(pose, velocity) along a horizontal circle through the home pose."""
    T0 = arm.ee_pose(arm.q_home_rad)
    w = 2 * np.pi * freq_hz
    out = []
    for k in range(ticks):
        a = w * k * dt
        T = T0.copy()
        T[:3, 3] += radius_m * np.array([np.cos(a) - 1.0, np.sin(a), 0.0])
        v = np.zeros(6)
        v[:3] = radius_m * w * np.array([-np.sin(a), np.cos(a), 0.0])
        out.append((T, v))
    return out


def _percentiles(times_s: list[float]) -> dict:
    t = np.asarray(times_s) * 1e3
    return {"p50_ms": float(np.percentile(t, 50)), "p99_ms": float(np.percentile(t, 99)), "ticks": len(t)}


def time_ours(arm, targets, dt: float, form: str = "pinv", qp_solver: str = "osqp") -> dict:
    c = TaskPriorityController(arm, ControllerParams(dt_s=dt, form=form, qp_solver=qp_solver))
    q = arm.q_home_rad.copy()
    times, errors = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for T, v in targets:
            t0 = time.perf_counter()
            c.ee.set_target(T, v)
            res = c.update(q)
            times.append(time.perf_counter() - t0)
            q += res.qdot_rad_s * dt
            errors.append(c.ee.position_error_m)
    out = _percentiles(times[10:])
    out["tracking_error_p50_mm"] = float(np.median(errors[len(errors) // 2:]) * 1e3)
    return out


def pink_solvers() -> list[str]:
    import qpsolvers

    return [s for s in ("daqp", "quadprog", "proxqp", "osqp") if s in qpsolvers.available_solvers]


def time_pink(arm, targets, dt: float, solver: str) -> dict:
    import pinocchio as pin
    import pink
    from pink.tasks import DampingTask, FrameTask, ManipulabilityTask

    model = arm.model
    ee_name = model.frames[arm.ee_frame_id].name
    elbow_name = model.frames[arm.elbow_frame_id].name
    q = arm.q_home_rad.copy()
    config = pink.Configuration(model, model.createData(), q)
    ee = FrameTask(ee_name, position_cost=1.0, orientation_cost=1.0)
    elbow = FrameTask(elbow_name, position_cost=0.1, orientation_cost=0.0)
    elbow.set_target(config.get_transform_frame_to_world(elbow_name))
    manip = ManipulabilityTask(ee_name, model, cost=0.01)
    damping = DampingTask(cost=1e-3)
    tasks = [ee, elbow, manip, damping]
    times, errors = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for T, _ in targets:
            t0 = time.perf_counter()
            ee.set_target(pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()))
            config.update(q)
            v = pink.solve_ik(config, tasks, dt, solver=solver, safety_break=False)
            times.append(time.perf_counter() - t0)
            q = q + v * dt
            errors.append(float(np.linalg.norm(config.get_transform_frame_to_world(ee_name).translation - T[:3, 3])))
    out = _percentiles(times[10:])
    out["tracking_error_p50_mm"] = float(np.median(errors[len(errors) // 2:]) * 1e3)
    return out


SLOW_SOLVERS = ("osqp",)   # timed once, on a quarter of the ticks (tens of ms per tick)
DEFAULT_REPEATS = 5


def _median_fig(figs: list[dict]) -> dict:
    out = {k: float(np.median([f[k] for f in figs])) for k in ("p50_ms", "p99_ms", "tracking_error_p50_mm")}
    out["ticks"] = int(sum(f["ticks"] for f in figs))
    out["p50_ms_per_repeat"] = [f["p50_ms"] for f in figs]
    return out


def run(arm_name: str = "baxter_left", ticks: int = 600, dt: float = 0.002, verbose: bool = True,
        repeats: int = DEFAULT_REPEATS) -> dict:
    """Time every controller on the same moving target, ``repeats`` interleaved rounds of ``ticks``
    ticks each; returns ``{name: {p50_ms, p99_ms, ...}}`` (medians over the rounds)."""
    from pipeline.load import load_line, machine_load

    load_before = machine_load()
    if verbose:
        print(load_line("before", load_before), flush=True)
    arm = load_arm(arm_name)
    targets = _targets(arm, ticks, dt)
    solvers = pink_solvers()
    runs: dict[str, list[dict]] = {}
    for r in range(max(1, repeats)):     # interleaved: every controller in every round
        runs.setdefault("ours_pinv", []).append(time_ours(arm, targets, dt, "pinv"))
        for solver in solvers:
            if solver in SLOW_SOLVERS and r > 0:
                continue
            tg = targets[: max(ticks // 4, 50)] if solver in SLOW_SOLVERS else targets
            runs.setdefault(f"ours_qp_{solver}", []).append(time_ours(arm, tg, dt, "qp", solver))
            runs.setdefault(f"pink_{solver}", []).append(time_pink(arm, tg, dt, solver))
    results = {name: _median_fig(figs) for name, figs in runs.items()}
    pink_all = {s: results[f"pink_{s}"] for s in solvers}
    ours_qp = {s: results[f"ours_qp_{s}"] for s in solvers}
    if pink_all:
        fastest = min(pink_all, key=lambda s: pink_all[s]["p50_ms"])
        results["pink_fastest"] = dict(pink_all[fastest], solver=fastest)
        ours_fastest = min(ours_qp, key=lambda s: ours_qp[s]["p50_ms"])
        results["ours_qp_fastest"] = dict(ours_qp[ours_fastest], solver=ours_fastest)
    load_after = machine_load()
    results["load_avg_1min"] = load_after["loadavg"][0]
    results["load_before"], results["load_after"] = load_before, load_after
    targets_met = {"pinv_le_0.5ms": results["ours_pinv"]["p50_ms"] <= 0.5}
    if pink_all:
        targets_met["qp_le_pink_fastest"] = results["ours_qp_fastest"]["p50_ms"] <= results["pink_fastest"]["p50_ms"]
    results["targets"] = targets_met
    if verbose:
        print(f"controller tick, {arm_name}, 7 DoF, five tasks, dt {dt * 1e3:.0f} ms, {repeats} interleaved rounds "
              f"of {ticks} ticks (medians over rounds)")
        print(f"{'controller':<22}{'p50 ms':>9}{'p99 ms':>9}{'ticks':>7}{'track mm':>10}   p50 per round")
        for name, r in results.items():
            if not isinstance(r, dict) or name in ("pink_fastest", "ours_qp_fastest") or "p50_ms" not in r:
                continue
            per = " ".join(f"{x:.3f}" for x in r["p50_ms_per_repeat"])
            print(f"{name:<22}{r['p50_ms']:>9.3f}{r['p99_ms']:>9.3f}{r['ticks']:>7d}{r['tracking_error_p50_mm']:>10.2f}   {per}")
        print(load_line("after", load_after))
        p = results["ours_pinv"]["p50_ms"]
        print(f"target pinv <= 0.5 ms p50: {'met' if targets_met['pinv_le_0.5ms'] else 'NOT met'} ({p:.3f} ms)")
        if pink_all:
            o, k = results["ours_qp_fastest"], results["pink_fastest"]
            print(f"target QP (hard limits, strict priority) <= pink's fastest solver, same tasks, same run: "
                  f"{'met' if targets_met['qp_le_pink_fastest'] else 'NOT met'} "
                  f"(ours {o['solver']} {o['p50_ms']:.3f} ms, pink {k['solver']} {k['p50_ms']:.3f} ms, "
                  f"ratio {o['p50_ms'] / k['p50_ms']:.2f})")
    return results


if __name__ == "__main__":
    run()
