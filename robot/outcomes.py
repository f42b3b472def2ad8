"""What the grasp executive keeps from the world's measured grasp outcomes (paper 001, sec. VI-A).

``OutcomeTally``: outcomes counted per cloth type (the types in the bin at the grasp) with the
success rate (held / grasps), as the executive node publishes it on ``stats`` and logs it.

``RetryExclusion`` (ours, beyond the paper): after a grasp that missed, or whose way-points the arm
could not reach, the scene is unchanged and the next frame ranks the same pose first again
(measured: a bath-towel run stalled after 5 misses and 14 unreachable pre-grasps in a row). So the
next grasp is the best-ranked pose farther than ``exclusion_m`` from every such failure since the
cloth last moved (an outcome held, dropped or low_lift clears them); when every pose is that close,
the best one.
"""

from __future__ import annotations

import numpy as np

OUTCOME_CODES = ("held", "dropped", "missed", "low_lift")
CLOTH_MOVED = ("held", "dropped", "low_lift")   # outcomes after which the scene is not the same


class OutcomeTally:
    """``table``: ``{cloth: {grasps, held, dropped, missed, low_lift, success_rate}}``, cloth the
    ``+``-joined sorted set of the outcome detail's ``bin_cloth_names`` (else ``cloth_names``)."""

    def __init__(self):
        self.table: dict[str, dict[str, int]] = {}

    def add(self, code: str, detail: dict) -> None:
        names = detail.get("bin_cloth_names") or detail.get("cloth_names") or ["unknown"]
        t = self.table.setdefault("+".join(sorted(set(names))), {"grasps": 0} | {c: 0 for c in OUTCOME_CODES})
        t["grasps"] += 1
        if code in t:
            t[code] += 1
        for v in self.table.values():
            v["success_rate"] = round(v["held"] / v["grasps"], 3)

    def line(self) -> str:
        """``hand_towel: 9/13 held (69%); ...``"""
        return "; ".join(f"{k}: {v['held']}/{v['grasps']} held ({100 * v['success_rate']:.0f}%)"
                         for k, v in self.table.items())


class RetryExclusion:
    """World positions of the grasps that failed since the cloth last moved (module docstring)."""

    def __init__(self, exclusion_m: float):
        self.exclusion_m = exclusion_m
        self.failed_xyz: list[np.ndarray] = []

    def outcome(self, code: str, grasp_xyz: np.ndarray | None) -> None:
        """A measured outcome of the grasp at ``grasp_xyz`` (None: no grasp executed yet)."""
        if code == "missed" and grasp_xyz is not None:
            self.failed_xyz.append(grasp_xyz)
        elif code in CLOTH_MOVED:
            self.failed_xyz = []

    def not_executed(self, grasp_xyz: np.ndarray) -> None:
        """An execution that failed (a way-point not reached)."""
        self.failed_xyz.append(grasp_xyz)

    def order(self, T_world_grasps: list[np.ndarray]) -> list[np.ndarray]:
        """The poses farther than ``exclusion_m`` from every failure (in rank order), then the others."""
        far = [T for T in T_world_grasps if all(np.linalg.norm(T[:3, 3] - f) > self.exclusion_m for f in self.failed_xyz)]
        return far + [T for T in T_world_grasps if not any(T is U for U in far)]

    def choose(self, T_world_grasps: list[np.ndarray]) -> np.ndarray:
        """The first (best-ranked) pose farther than ``exclusion_m`` from every failure, else the first."""
        return next((T for T in T_world_grasps if all(np.linalg.norm(T[:3, 3] - f) > self.exclusion_m
                                                      for f in self.failed_xyz)), T_world_grasps[0])
