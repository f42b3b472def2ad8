"""Arm models: one 7-DoF arm loaded offline from the example-robot-data URDFs through Pinocchio.

The example-robot-data wheel ships the URDFs (under its cmeel prefix) but no Python module, so the
files are located from the installed ``pinocchio`` / ``cmeel`` package and loaded by path. Baxter (the
robot of paper 001, sec. VI) has 19 DoF (head pan, two 7-DoF arms, four finger joints); the model is
reduced to one arm with ``pin.buildReducedModel`` by locking every other joint at zero.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

ARM_NAMES = ("baxter_left", "baxter_right", "panda")


@dataclass(frozen=True)
class ArmSpec:
    """Where an arm lives inside its URDF."""

    urdf_relpath: str  # relative to example-robot-data/robots
    arm_joints: tuple[str, ...]
    ee_frame: str  # gripper tool-centre point (pose x = sliding axis, z = approach)
    elbow_frame: str
    tool_offset_m: float = 0.0  # extra TCP frame this far along the ee frame's z (0: use ee_frame as is)
    home_q_rad: tuple[float, ...] = ()


_SPECS = {
    "baxter_left": ArmSpec(
        "baxter_description/urdf/baxter.urdf",
        ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2"),
        ee_frame="left_gripper",
        elbow_frame="left_lower_elbow",
        home_q_rad=(0.0, -0.55, 0.0, 1.3, 0.0, 0.8, 0.0),
    ),
    "baxter_right": ArmSpec(
        "baxter_description/urdf/baxter.urdf",
        ("right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2"),
        ee_frame="right_gripper",
        elbow_frame="right_lower_elbow",
        home_q_rad=(0.0, -0.55, 0.0, 1.3, 0.0, 0.8, 0.0),
    ),
    "panda": ArmSpec(
        "panda_description/urdf/panda.urdf",
        tuple(f"panda_joint{i}" for i in range(1, 8)),
        ee_frame="panda_hand",
        elbow_frame="panda_link4",
        tool_offset_m=0.1034,  # hand flange to fingertip centre
        home_q_rad=(0.0, -0.6, 0.0, -2.2, 0.0, 1.6, 0.785),
    ),
}


@dataclass
class ArmModel:
    """A 7-DoF arm: Pinocchio model and data plus the figures the controller and driver need.

    Frames: the model's universe frame is ``world`` (robot base, z up).
    """

    name: str
    model: pin.Model
    data: pin.Data
    joint_names: tuple[str, ...]
    ee_frame_id: int
    elbow_frame_id: int
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    qdot_max_rad_s: np.ndarray
    q_home_rad: np.ndarray

    @property
    def nq(self) -> int:
        return self.model.nq

    def forward(self, q: np.ndarray) -> None:
        """Joint placements, frame placements and joint Jacobians for ``q`` (one pass)."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def ee_pose(self, q: np.ndarray) -> np.ndarray:
        """4x4 ``T_world_ee`` for configuration ``q``."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.ee_frame_id].homogeneous.copy()

    def elbow_position(self, q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.elbow_frame_id].translation.copy()


def robots_dir() -> Path:
    """The example-robot-data ``robots`` folder inside the installed cmeel prefix."""
    candidates = []
    for module in ("cmeel", "pinocchio"):
        spec = importlib.util.find_spec(module)
        if spec is None or spec.origin is None:
            continue
        site = Path(spec.origin).resolve().parent
        for up in (site, *site.parents[:6]):
            candidates.append(up / "cmeel.prefix" / "share" / "example-robot-data" / "robots")
    for cand in candidates:
        if cand.is_dir():
            return cand
    raise FileNotFoundError("example-robot-data URDFs not found (is the example-robot-data wheel installed?)")


def load_arm(name: str = "baxter_left") -> ArmModel:
    """Load one 7-DoF arm by name: ``"baxter_left"``, ``"baxter_right"`` or ``"panda"``."""
    if name not in _SPECS:
        raise ValueError(f"unknown arm {name!r}; choose one of {ARM_NAMES}")
    spec = _SPECS[name]
    root = robots_dir()
    urdf = root / spec.urdf_relpath
    # Kinematics only: the controller needs no meshes (geometry would be
    # pin.buildModelsFromUrdf(urdf, package_dirs=[robots_dir().parents[1]])).
    full = pin.buildModelFromUrdf(str(urdf))
    keep = set(spec.arm_joints)
    lock_ids = [jid for jid in range(1, full.njoints) if full.names[jid] not in keep]
    model = pin.buildReducedModel(full, lock_ids, pin.neutral(full))
    model.name = name
    names = tuple(model.names[1:])
    if names != spec.arm_joints:
        raise RuntimeError(f"reduced model joints {names} differ from {spec.arm_joints}")

    ee_id = model.getFrameId(spec.ee_frame)
    if spec.tool_offset_m:
        parent = model.frames[ee_id]
        placement = parent.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, spec.tool_offset_m]))
        ee_id = model.addFrame(pin.Frame("tool", parent.parentJoint, placement, pin.FrameType.OP_FRAME))
    elbow_id = model.getFrameId(spec.elbow_frame)
    data = model.createData()
    q_min = model.lowerPositionLimit.copy()
    q_max = model.upperPositionLimit.copy()
    qdot_max = model.velocityLimit.copy()
    home = np.clip(np.array(spec.home_q_rad, dtype=float), q_min, q_max)
    return ArmModel(name, model, data, names, ee_id, elbow_id, q_min, q_max, qdot_max, home)
