"""Control tasks of the task-priority controller (paper 001, sec. V), pink-style.

Each task is a small class that, given the arm's kinematics at the current configuration
(``ArmModel.forward`` already called), fills three arrays:

* ``jacobian`` (m x n): ``xdot = J qdot`` for the task variable ``x`` (paper 001, text before eq. 2);
* ``reference`` (m,): the reference task velocity ``xdot_bar`` (a proportional law on the error);
* ``activation`` (m,): the diagonal of the activation matrix ``A`` of eq. (3), in [0, 1].

Equality tasks (end-effector pose, elbow position, velocity minimiser) have ``A = I``. Inequality
tasks (joint limits, manipulability) switch their rows on and off through a smooth step of the
distance to their threshold, so the controller output has no jump when they activate
(Simetti and Casalino 2016). ``error`` is what is left to do, in task units (m, rad, ...).

Arrays are allocated once and overwritten every tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.model import ArmModel


def smooth_step(x: np.ndarray | float) -> np.ndarray | float:
    """Quintic smooth step: 0 for x <= 0, 1 for x >= 1, C2 in between (6x^5 - 15x^4 + 10x^3)."""
    if isinstance(x, float):
        x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    else:
        x = np.minimum(np.maximum(x, 0.0), 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def decreasing_sigmoid(value, full_on_below, transition_width):
    """Activation of a lower-bound task ``value >= full_on_below + transition_width``.

    1 when ``value <= full_on_below``, 0 when ``value >= full_on_below + transition_width``,
    quintic smooth step between (Simetti and Casalino's sigmoid; the polynomial is our choice:
    it is exactly 0 / 1 outside the transition band, which keeps inactive levels skippable).
    """
    return 1.0 - smooth_step((value - full_on_below) / transition_width)


def _cap_norm(v: np.ndarray, max_norm: float) -> None:
    """Scale ``v`` in place so that its Euclidean norm is at most ``max_norm``."""
    norm = float(np.sqrt(v @ v))
    if norm > max_norm:
        v *= max_norm / norm


class Task:
    """Base: name, dimension and the three per-tick arrays."""

    name = "task"

    def __init__(self, dim: int, nv: int):
        self.dim = dim
        self.jacobian = np.zeros((dim, nv))
        self.reference = np.zeros(dim)
        self.activation = np.ones(dim)
        self.error = np.zeros(dim)

    def update(self, arm: ArmModel, q: np.ndarray) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def error_norm(self) -> float:
        """Norm of the activation-weighted error (what this task still wants)."""
        e = self.activation * self.error
        return float(np.sqrt(e @ e))


@dataclass
class JointLimitParams:
    margin_rad: float = 0.05  # fully active this close to a limit
    transition_rad: float = 0.2  # activation fades to 0 over this band beyond the margin
    gain_1_s: float = 2.0


class JointLimitTask(Task):
    """Joint-limit avoidance, inequality task on every joint (highest priority in paper 001, sec. V).

    Row i, lower side: ``x_i = q_i >= q_min_i + margin + transition``; activation
    ``a_i = decreasing_sigmoid(q_i, q_min_i + margin, transition)``; reference
    ``xdot_i = gain (q_min_i + margin + transition - q_i)`` (pushes back to where the row switches off).
    The upper side mirrors it; a row takes whichever side is closer. ``J = I``.
    """

    name = "joint_limits"

    def __init__(self, arm: ArmModel, params: JointLimitParams | None = None):
        n = arm.model.nv
        super().__init__(n, n)
        self.params = params or JointLimitParams()
        self.jacobian[:] = np.eye(n)
        p = self.params
        self._lo_full = arm.q_min_rad + p.margin_rad
        self._hi_full = arm.q_max_rad - p.margin_rad
        self._lo_free = self._lo_full + p.transition_rad
        self._hi_free = self._hi_full - p.transition_rad

    def update(self, arm: ArmModel, q: np.ndarray) -> None:
        p = self.params
        if (q >= self._lo_free).all() and (q <= self._hi_free).all():  # the usual case: all rows off
            self.activation[:] = 0.0
            self.error[:] = 0.0
            self.reference[:] = 0.0
            return
        a_lo = decreasing_sigmoid(q, self._lo_full, p.transition_rad)
        a_hi = decreasing_sigmoid(-q, -self._hi_full, p.transition_rad)
        lower = a_lo >= a_hi
        np.copyto(self.activation, np.where(lower, a_lo, a_hi))
        np.copyto(self.error, np.where(lower, np.maximum(self._lo_free - q, 0.0), np.minimum(self._hi_free - q, 0.0)))
        np.multiply(self.error, p.gain_1_s, out=self.reference)


@dataclass
class PoseParams:
    gain_1_s: float = 2.0
    max_linear_m_s: float = 0.3
    max_angular_rad_s: float = 1.0


class EndEffectorPoseTask(Task):
    """End-effector pose (6 rows: linear then angular, world-aligned at the tool centre point).

    Error ``e = [p_t - p; log3(R_t R^T)]``; reference ``xdot = v_t + gain e`` (``v_t``: the target's
    own velocity, feed-forward, zero unless given) with linear and angular parts capped separately;
    ``J`` is Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian. ``A = diag(1, 1, 1, a, a, a)`` with
    ``a = orientation_activation`` (default 1: the full pose). With ``a`` < 1 the orientation rows
    fade out of the hierarchy (eq. 3's activation, as for the inequality tasks) and the lower levels
    get the freedom they release: at ``a = 0`` the task is the tool centre point's position only
    (the lift of a grasped cloth, where the gripper's orientation no longer matters). Whoever sets
    ``a`` changes it smoothly (``set_orientation_activation``), so no velocity jumps.
    """

    name = "ee_pose"

    def __init__(self, arm: ArmModel, params: PoseParams | None = None):
        super().__init__(6, arm.model.nv)
        self.params = params or PoseParams()
        self.frame_id = arm.ee_frame_id
        self.target = np.eye(4)
        self.target_velocity = np.zeros(6)
        self.orientation_activation = 1.0

    def set_orientation_activation(self, a: float) -> None:
        """Activation ``a`` in [0, 1] of the three orientation rows (1: pose, 0: position only)."""
        self.orientation_activation = min(1.0, max(0.0, float(a)))

    def set_target(self, T_world_target: np.ndarray, velocity_world: np.ndarray | None = None) -> None:
        """Target pose (4x4) and optionally its velocity ``[v (m/s); w (rad/s)]`` in world axes."""
        self.target = np.asarray(T_world_target, dtype=float).copy()
        if velocity_world is None:
            self.target_velocity[:] = 0.0
        else:
            self.target_velocity[:] = velocity_world

    def update(self, arm: ArmModel, q: np.ndarray) -> None:
        p = self.params
        oMf = arm.data.oMf[self.frame_id]
        self.error[:3] = self.target[:3, 3] - oMf.translation
        self.error[3:] = pin.log3(self.target[:3, :3] @ oMf.rotation.T)
        np.multiply(self.error, p.gain_1_s, out=self.reference)
        self.reference += self.target_velocity
        _cap_norm(self.reference[:3], p.max_linear_m_s)
        _cap_norm(self.reference[3:], p.max_angular_rad_s)
        self.jacobian[:] = pin.getFrameJacobian(arm.model, arm.data, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        self.activation[3:] = self.orientation_activation

    @property
    def position_error_m(self) -> float:
        return float(np.linalg.norm(self.error[:3]))

    @property
    def orientation_error_rad(self) -> float:
        return float(np.linalg.norm(self.error[3:]))


@dataclass
class ElbowParams:
    gain_1_s: float = 1.0
    max_linear_m_s: float = 0.2


class ElbowPositionTask(Task):
    """Elbow pose control (paper 001, sec. V), as the elbow frame's position (3 rows).

    The paper does not say which elbow coordinates it controls; we control the position, which is
    what shapes the arm's posture (the 7th DoF is the elbow's swivel about the shoulder-wrist line).
    Default target: the elbow position at the arm's home configuration. ``A = I``.
    """

    name = "elbow"

    def __init__(self, arm: ArmModel, params: ElbowParams | None = None):
        super().__init__(3, arm.model.nv)
        self.params = params or ElbowParams()
        self.frame_id = arm.elbow_frame_id
        self.target = arm.elbow_position(arm.q_home_rad)

    def set_target(self, p_world_elbow: np.ndarray) -> None:
        self.target = np.asarray(p_world_elbow, dtype=float).copy()

    def update(self, arm: ArmModel, q: np.ndarray) -> None:
        np.subtract(self.target, arm.data.oMf[self.frame_id].translation, out=self.error)
        np.multiply(self.error, self.params.gain_1_s, out=self.reference)
        _cap_norm(self.reference, self.params.max_linear_m_s)
        self.jacobian[:] = pin.getFrameJacobian(arm.model, arm.data, self.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]


@dataclass
class ManipulabilityParams:
    min_manipulability: float = 0.02  # fully active at or below this Yoshikawa index
    transition: float = 0.03  # fades out over this band above it
    gain_1_s: float = 1.0


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of two (k, 3) arrays (cheaper than np.cross for small k)."""
    return np.stack(
        (a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2], a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]),
        axis=1,
    )


def manipulability_and_gradient(J_world: np.ndarray) -> tuple[float, np.ndarray]:
    """Yoshikawa index ``mu = sqrt(det(J J^T))`` of a serial chain and its gradient ``d mu / d q``.

    ``J_world`` is the 6 x n spatial Jacobian (Pinocchio ``WORLD``: linear rows first). For a serial
    chain its columns ``xi_j`` are joint twists with ``d xi_j / d q_i = xi_i x xi_j`` (motion cross
    product) for ``i < j`` and 0 otherwise. With ``B = (J J^T)^-1 J``,
    ``d mu / d q_i = mu sum_j <B_j, xi_i x xi_j>``; the triple-product identity turns the inner sum
    into ``w_i . c1_j + v_i . c2_j`` with ``c1_j = v_j x b_lin_j + w_j x b_ang_j`` and
    ``c2_j = w_j x b_lin_j``, so one (n x n) product gives every term. ``mu`` does not depend on the
    reference point, so the spatial Jacobian gives the same index as the tool-centre one.
    """
    JJt = J_world @ J_world.T
    det = float(np.linalg.det(JJt))
    mu = float(np.sqrt(max(det, 0.0)))
    if mu < 1e-12:
        return mu, np.zeros(J_world.shape[1])
    B = np.linalg.solve(JJt, J_world)
    v = J_world[:3].T
    w = J_world[3:].T
    b_lin = B[:3].T
    b_ang = B[3:].T
    c1 = _cross_rows(v, b_lin) + _cross_rows(w, b_ang)
    c2 = _cross_rows(w, b_lin)
    G = w @ c1.T + v @ c2.T  # G[i, j] = <B_j, xi_i x xi_j>
    grad = mu * np.triu(G, 1).sum(axis=1)
    return mu, grad


class ManipulabilityTask(Task):
    """Singularity avoidance: inequality ``mu(q) >= min_manipulability + transition`` (1 row).

    ``mu`` is the Yoshikawa index of the end-effector Jacobian; ``J = d mu / d q``
    (``manipulability_and_gradient``); activation is the smooth step of ``mu`` below the threshold;
    reference ``gain (min + transition - mu)``. While the task is off (``mu`` above the band) only
    ``mu`` is computed: an inactive level is skipped by the controller, its Jacobian unused.
    """

    name = "manipulability"

    def __init__(self, arm: ArmModel, params: ManipulabilityParams | None = None):
        super().__init__(1, arm.model.nv)
        self.params = params or ManipulabilityParams()
        self.frame_id = arm.ee_frame_id
        self.manipulability = 0.0

    def update(self, arm: ArmModel, q: np.ndarray) -> None:
        p = self.params
        J = pin.getFrameJacobian(arm.model, arm.data, self.frame_id, pin.WORLD)
        mu = float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))
        self.manipulability = mu
        if mu >= p.min_manipulability + p.transition:
            self.activation[0] = 0.0
            self.error[0] = self.reference[0] = 0.0
            return
        self.manipulability, self.jacobian[0] = manipulability_and_gradient(J)
        self.activation[0] = decreasing_sigmoid(self.manipulability, p.min_manipulability, p.transition)
        self.error[0] = max(p.min_manipulability + p.transition - self.manipulability, 0.0)
        self.reference[0] = p.gain_1_s * self.error[0]


@dataclass
class PostureParams:
    gain_1_s: float = 0.5
    max_rad_s: float = 0.5


class PostureTask(Task):
    """Joint posture ``q -> q_home`` (n rows, ``J = I``, reference ``gain (q_home - q)`` capped), just
    above the velocity minimiser. Not in paper 001's list; our choice: with the full end-effector pose
    and the elbow there is no freedom left for it (it changes nothing), but while the orientation is
    free (the lift, ``EndEffectorPoseTask.orientation_activation`` < 1) the freed joints (the wrist roll
    above all) would otherwise drift from cycle to cycle. Measured over 40 chained bin-picking cycles
    from random grasps in the graph's bin: without it the arm ended against its joint limits after the
    6th and no later pre-grasp was reached (29 in a row, as in a 100-grasp run that stalled after 29);
    with it 37 of 40 complete and none is stuck.
    """

    name = "posture"

    def __init__(self, arm: ArmModel, params: PostureParams | None = None):
        n = arm.model.nv
        super().__init__(n, n)
        self.params = params or PostureParams()
        self.jacobian[:] = np.eye(n)
        self.target = arm.q_home_rad.copy()

    def update(self, arm: ArmModel, q: np.ndarray) -> None:
        np.subtract(self.target, q, out=self.error)
        np.multiply(self.error, self.params.gain_1_s, out=self.reference)
        np.clip(self.reference, -self.params.max_rad_s, self.params.max_rad_s, out=self.reference)


@dataclass
class JointTargetParams:
    gain_1_s: float = 2.0


class JointTargetTask(Task):
    """Joint-space target ``q -> q_t`` (n rows, ``J = I``, reference ``qdot_t + gain (q_t - q)``;
    ``qdot_t`` the target's own velocity, feed-forward). Ours, not in paper 001: the task under the
    joint limits while the controller is in joint mode (``TaskPriorityController.set_joint_target``),
    the executive's escape from a joint-limit lock (``robot.executive.GraspExecutive``, phase
    ``return_home``). Velocity limits are the controller's uniform scaling."""

    name = "joint_target"

    def __init__(self, arm: ArmModel, params: JointTargetParams | None = None):
        n = arm.model.nv
        super().__init__(n, n)
        self.params = params or JointTargetParams()
        self.jacobian[:] = np.eye(n)
        self.target = arm.q_home_rad.copy()
        self.target_velocity = np.zeros(n)

    def set_target(self, q_target: np.ndarray, qdot_target: np.ndarray | None = None) -> None:
        self.target[:] = q_target
        self.target_velocity[:] = 0.0 if qdot_target is None else qdot_target

    def update(self, arm: ArmModel, q: np.ndarray) -> None:
        np.subtract(self.target, q, out=self.error)
        np.multiply(self.error, self.params.gain_1_s, out=self.reference)
        self.reference += self.target_velocity


class VelocityMinimiserTask(Task):
    """Velocity minimiser (lowest priority): ``qdot -> 0`` in whatever freedom is left. ``J = I``."""

    name = "velocity"

    def __init__(self, arm: ArmModel):
        n = arm.model.nv
        super().__init__(n, n)
        self.jacobian[:] = np.eye(n)

    def update(self, arm: ArmModel, q: np.ndarray) -> None:
        pass  # reference 0, J = I, A = I: nothing changes with q

    @property
    def error_norm(self) -> float:
        return 0.0


def default_tasks(arm: ArmModel) -> list[Task]:
    """The paper's stack, highest priority first: joint limits, ee pose, elbow, manipulability, velocity;
    with our posture task before the velocity minimiser (``PostureTask``)."""
    return [
        JointLimitTask(arm),
        EndEffectorPoseTask(arm),
        ElbowPositionTask(arm),
        ManipulabilityTask(arm),
        PostureTask(arm),
        VelocityMinimiserTask(arm),
    ]
