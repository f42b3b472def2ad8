"""What the grasp executive keeps from the world's measured grasp outcomes (paper 001, sec. VI-A).

``OutcomeTally``: outcomes counted per cloth type (the types in the bin at the grasp) with the
success rate (held / grasps), as the executive node publishes it on ``stats`` and logs it.

``RetryExclusion`` (ours, beyond the paper): after a grasp that missed, or whose way-points the arm
could not reach, the scene is unchanged and the next frame ranks the same pose first again
(measured: a bath-towel run stalled after 5 misses and 14 unreachable pre-grasps in a row). So the
next grasp is the best-ranked pose farther than ``exclusion_m`` from every such failure since the
cloth last moved (an outcome held, dropped or low_lift clears them).

When every offered pose is that close (measured before this rule: 7 of 16 misses of a bath-towel run
were 0.2-2.1 cm from an earlier miss, 1-4 poses offered, all excluded, and the first was taken
again), nothing offered is executed: ``choose`` returns None and the executive waits for the next
frame (fresh sensor noise, and after a miss the fingers have disturbed the cloth, so perception may
offer other poses). After ``patience_frames`` such frames in a row it nudges the cloth instead
(``nudge``): a grasp at the best-ranked pose turned a quarter turn about its approach axis (the jaws
close along the wrinkle rather than across it), then that pose moved ``nudge_offset_m`` either way
along its closing axis, then along its sliding axis: each a grasp not made before, whose fingers
disturb the cloth (the simulated gripper has a collision body); after ``max_nudges`` of them on the
unchanged scene it gives up and waits (the experiment reports the stall).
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

    def __init__(self, exclusion_m: float, patience_frames: int = 2, max_nudges: int = 5,
                 nudge_offset_m: float | None = None):
        self.exclusion_m = exclusion_m
        self.patience_frames = patience_frames
        self.max_nudges = max_nudges
        self.nudge_offset_m = exclusion_m + 0.01 if nudge_offset_m is None else nudge_offset_m
        self.failed_xyz: list[np.ndarray] = []
        self.excluded_frames = 0     # frames in a row whose every pose was excluded
        self.nudges = 0              # nudges made since the cloth last moved

    def outcome(self, code: str, grasp_xyz: np.ndarray | None) -> None:
        """A measured outcome of the grasp at ``grasp_xyz`` (None: no grasp executed yet)."""
        if code == "missed" and grasp_xyz is not None:
            self.failed_xyz.append(grasp_xyz)
        elif code in CLOTH_MOVED:
            self.failed_xyz = []
            self.nudges = 0

    def not_executed(self, grasp_xyz: np.ndarray) -> None:
        """An execution that failed (a way-point not reached)."""
        self.failed_xyz.append(grasp_xyz)

    def excluded(self, T: np.ndarray) -> bool:
        """``T`` lies within ``exclusion_m`` of a failure since the cloth last moved."""
        return any(np.linalg.norm(T[:3, 3] - f) <= self.exclusion_m for f in self.failed_xyz)

    def order(self, T_world_grasps: list[np.ndarray]) -> list[np.ndarray]:
        """The poses farther than ``exclusion_m`` from every failure, in rank order (possibly none)."""
        far = [T for T in T_world_grasps if not self.excluded(T)]
        self.excluded_frames = 0 if far or not T_world_grasps else self.excluded_frames + 1
        return far

    def choose(self, T_world_grasps: list[np.ndarray]) -> np.ndarray | None:
        """The first (best-ranked) pose farther than ``exclusion_m`` from every failure; None when every
        pose is that close (module docstring: the caller waits for a fresh frame, or ``nudge``)."""
        far = self.order(T_world_grasps)
        return far[0] if far else None

    def nudge(self, T_world_grasps: list[np.ndarray]) -> tuple[np.ndarray, str] | None:
        """(pose, what it is) of the next nudge once ``patience_frames`` frames in a row offered only
        excluded poses, else None (module docstring). Counts the nudge; the frame count starts again."""
        if not T_world_grasps or self.excluded_frames < self.patience_frames or self.nudges >= self.max_nudges:
            return None
        T0 = T_world_grasps[0]
        d = self.nudge_offset_m
        turned = T0.copy()
        turned[:3, 0], turned[:3, 1] = T0[:3, 1], -T0[:3, 0]     # a quarter turn about the approach z
        moves = [(turned, "turned 90 deg about the approach")]
        for axis, name in ((1, "closing"), (0, "sliding")):
            for sign in (1.0, -1.0):
                T = T0.copy()
                T[:3, 3] += sign * d * T0[:3, axis]
                moves.append((T, f"moved {sign * d * 100:+.1f} cm along the {name} axis"))
        T, what = moves[self.nudges % len(moves)]
        self.nudges += 1
        self.excluded_frames = 0
        return T, f"nudge {self.nudges} of at most {self.max_nudges}: the best pose {what}"
