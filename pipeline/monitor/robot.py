"""The robot drawn from its joint states: a ``RobotLinks`` hook over Pinocchio and a URDF.

Links are drawn as frames at each joint of the kinematic tree (``oMi`` of Pinocchio: the child link's
frame at that joint) plus a skeleton joining each joint to its parent. Joints absent from a
JointState stay at the model's neutral position. Another arm model can provide a
hook with the same two methods; rerun 0.41's ``rerun.urdf.UrdfTree`` can draw the
meshes too, but its transforms live in named frames that do not yet combine with the entity-path
transforms the rest of the monitor uses, so the skeleton is the choice for now.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

ROBOT_NAMES = {"panda": "panda_description/urdf/panda.urdf", "baxter": "baxter_description/urdf/baxter.urdf"}


def example_robot_data_dir() -> Path | None:
    for module in ("cmeel", "pinocchio"):
        spec = importlib.util.find_spec(module)
        if spec is None or spec.origin is None:
            continue
        site = Path(spec.origin).resolve().parent
        for up in (site, *site.parents[:4]):
            cand = up / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
            if cand.is_dir():
                return cand
    return None


class PinocchioLinks:
    def __init__(self, model):
        import pinocchio as pin

        self.pin = pin
        self.model = model
        self.data = model.createData()
        self.q0 = pin.neutral(model)
        self.index = {}   # joint name -> q index (1-dof joints)
        for jid in range(1, model.njoints):
            j = model.joints[jid]
            if j.nq == 1:
                self.index[model.names[jid]] = j.idx_q

    @classmethod
    def load(cls, spec: str) -> "PinocchioLinks":
        """``spec``: a URDF path, or ``panda`` / ``baxter`` from example-robot-data."""
        import pinocchio as pin

        path = Path(spec)
        if not path.exists() and spec in ROBOT_NAMES:
            root = example_robot_data_dir()
            if root is None:
                raise FileNotFoundError("example-robot-data is not installed")
            path = root / ROBOT_NAMES[spec]
        if not path.exists():
            raise FileNotFoundError(f"robot URDF {spec!r} not found (a path, or one of {sorted(ROBOT_NAMES)})")
        return cls(pin.buildModelFromUrdf(str(path)))

    def link_poses(self, names, positions) -> dict[str, np.ndarray]:
        q = self.q0.copy()
        for n, v in zip(names, np.asarray(positions, dtype=np.float64)):
            i = self.index.get(n)
            if i is not None:
                q[i] = v
        self.pin.forwardKinematics(self.model, self.data, q)
        return {self.model.names[j]: self.data.oMi[j].homogeneous.copy() for j in range(1, self.model.njoints)}

    def skeleton(self) -> list[tuple[str, str]]:
        m = self.model
        return [(m.names[m.parents[j]], m.names[j]) for j in range(2, m.njoints) if m.parents[j] > 0]
