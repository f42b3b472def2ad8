"""A small transform tree fed by ``tf2_msgs/msg/TFMessage`` (latest transform per edge)."""

from __future__ import annotations

import numpy as np


class TfTree:
    """Latest ``T_parent_child`` per child frame; ``lookup(target, frame)`` composes the chain.

    Each frame has one parent (as in ROS TF). Lookups walk both frames up to their common ancestor,
    so any two connected frames resolve; unknown or disconnected frames give None.
    """

    def __init__(self):
        self.parent: dict[str, tuple[str, np.ndarray]] = {}

    def set(self, parent: str, child: str, T_parent_child: np.ndarray) -> None:
        self.parent[child] = (parent, np.asarray(T_parent_child, dtype=np.float64))

    def frames(self) -> set[str]:
        return set(self.parent) | {p for p, _ in self.parent.values()}

    def _to_root(self, frame: str) -> tuple[list[str], list[np.ndarray]]:
        """Chain of frames from ``frame`` up to its root, with T_root_frame-style partial products."""
        chain, mats = [frame], [np.eye(4)]
        T = np.eye(4)
        seen = {frame}
        while chain[-1] in self.parent:
            p, T_pc = self.parent[chain[-1]]
            if p in seen:   # a cycle: stop rather than loop forever
                break
            T = T_pc @ T
            chain.append(p)
            mats.append(T.copy())  # T_p_frame
            seen.add(p)
        return chain, mats

    def lookup(self, target: str, frame: str) -> np.ndarray | None:
        """``T_target_frame`` (maps points in ``frame`` to ``target``), or None when not connected."""
        if not frame or frame == target:
            return np.eye(4)
        up_f, mats_f = self._to_root(frame)     # mats_f[i] = T_{up_f[i]}_frame
        up_t, mats_t = self._to_root(target)    # mats_t[j] = T_{up_t[j]}_target
        common = {f: i for i, f in enumerate(up_f)}
        for j, a in enumerate(up_t):
            if a in common:
                T_a_frame = mats_f[common[a]]
                T_a_target = mats_t[j]
                return np.linalg.inv(T_a_target) @ T_a_frame
        return None
