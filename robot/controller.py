"""Task-priority velocity controller (paper 001, sec. V, eqs. 2-4), two forms of one hierarchy.

``"pinv"`` (default): Simetti and Casalino's iCAT task-priority inverse kinematics ("A novel
practical technique to integrate inequality control objectives and task transitions in priority
based control", 2016), which is what eqs. (3) and (4) of paper 001 state for one level. With
``rho_0 = 0``, ``Q_0 = I`` and, for each level k (highest priority first) with Jacobian ``J_k``,
activation ``A_k`` and reference ``xdot_k``::

    X_k    = J_k Q_{k-1}
    W_k    = X_k  X_k^{#, A_k, Q_{k-1}}
    Q_k    = Q_{k-1} (I - X_k^{#, A_k, I} X_k)
    rho_k  = rho_{k-1} + Q_{k-1} X_k^{#, A_k, I} W_k (xdot_k - J_k rho_{k-1})

with the regularised pseudo-inverse of eq. (4)::

    X^{#, A, Q} = (X^T A X + eta (I - Q)^T (I - Q) + V^T P V)^#  X^T A A

``V`` from the eigen-decomposition (= SVD) of ``X^T A X`` and ``P`` diagonal, each ``p_ii`` a bell of
the matching eigenvalue (``p_max (1 - smooth_step(lambda / lambda_0))``: exactly 0 above
``lambda_0``, so well-conditioned levels are solved exactly), and 0 for the eigenvalues beyond
``rank <= m`` that do not exist (eq. 4, "or zero if the singular value does not exist").
The ``eta`` term (iCAT) keeps a lower level from using directions a higher, partly active level is
releasing. For one level with ``W = I`` (a fully active, well-conditioned task: ``X X^# = I``) this
is exactly eq. (4), ``rho_1 = X^{#,A,I} xdot`` with the lower levels in its null space; ``W`` only
differs from ``I`` where activation or regularisation make the level partial. A level whose activation is all zero contributes nothing and is skipped (exactly), and so are
all levels once ``Q`` is zero (no freedom left).
Choices where the papers leave details out: iCAT's per-level saturation is replaced by one uniform
scaling of the final ``qdot`` into the joint velocity limits (keeps its direction, so every level's
share is scaled alike), followed by a clip to the position-limit velocity bounds
(``velocity_bounds``); without that clip a start outside the limits could be pushed further out.

``"qp"``: the same hierarchy as sequential QPs through ``qpsolvers`` (any backend by name, OSQP by
default), with joint position and velocity limits as hard constraints. Level k solves
``min_z ||A_k (J_k (qdot_{k-1} + Z z) - xdot_k)||^2 + damping ||z||^2`` subject to the bounds, where
``Z`` is an orthonormal basis of the null space of every fully active (a = 1) row of the higher levels
(so their optimum is kept to machine precision, whatever the solver tolerance), and a higher row
with 0 < a < 1 is held in a band ``|J_r qdot - v_r| <= (1 - a) band_width`` around the value ``v_r`` its
level reached: the band closes continuously as the row activates, so there is no jump.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg.lapack as lapack

from robot.model import ArmModel
from robot.tasks import EndEffectorPoseTask, JointLimitTask, JointTargetTask, Task, VelocityMinimiserTask, default_tasks, smooth_step


@dataclass
class ControllerParams:
    dt_s: float = 0.002  # control period (500 Hz)
    form: str = "pinv"  # "pinv" (iCAT, eqs. 3-4) or "qp" (sequential QPs)
    singular_eig_threshold: float = 2.5e-3  # lambda_0: regularise eigenvalues of X^T A X below it (sigma 0.05)
    max_regularisation: float = 2.5e-3  # p_max at eigenvalue 0
    eta: float = 1.0  # iCAT weight on directions used by higher levels
    position_limit_gain: float = 0.5  # fraction of the distance to a limit that may be covered per tick
    qp_solver: str = "osqp"  # any qpsolvers backend name ("daqp", "quadprog", "proxqp", ...)
    qp_damping: float = 1e-8
    qp_band_width: float = 1.0  # task units / s: band of a row with activation 0 (closes as a -> 1)


@dataclass
class ControllerResult:
    qdot_rad_s: np.ndarray  # commanded joint velocities, inside velocity and position-limit bounds
    task_errors: dict[str, float]  # activation-weighted error norm per task
    task_activations: dict[str, float]  # largest activation per task
    velocity_scale: float  # uniform scaling applied to meet velocity limits (1 = none)
    solve_time_s: float
    solver_ok: bool = True


def velocity_bounds(arm: ArmModel, q: np.ndarray, dt_s: float, position_gain: float = 1.0):
    """Joint velocity bounds ``(lb, ub)`` from velocity limits and position limits.

    ``ub = clip(position_gain (q_max - q) / dt, 0, qdot_max)`` and the mirror for ``lb``: with gain 1
    one step of ``dt`` can end exactly on a limit and never beyond it; a joint outside its range can
    only move back in (its outward bound is 0).
    """
    vmax = arm.qdot_max_rad_s
    k = position_gain / dt_s
    ub = np.minimum(np.maximum(k * (arm.q_max_rad - q), 0.0), vmax)
    lb = np.maximum(np.minimum(k * (arm.q_min_rad - q), 0.0), -vmax)
    return lb, ub


class TaskPriorityController:
    """Velocity controller over a priority-ordered list of tasks (highest first).

    ``update(q)`` runs one Pinocchio pass (``computeJointJacobians`` + ``updateFramePlacements``),
    updates every task and solves the hierarchy. Targets are set on the tasks
    (``controller.ee.set_target(T)``).
    """

    def __init__(self, arm: ArmModel, params: ControllerParams | None = None, tasks: list[Task] | None = None):
        self.arm = arm
        self.params = params or ControllerParams()
        self.tasks = tasks if tasks is not None else default_tasks(arm)
        n = arm.model.nv
        self.n = n
        self._I = np.eye(n)
        self._Q = np.eye(n)
        self._rho = np.zeros(n)
        self._inv_vmax = 1.0 / arm.qdot_max_rad_s
        if self.params.form not in ("pinv", "qp"):
            raise ValueError(f"unknown controller form {self.params.form!r}")
        # Joint mode (ours: the executive's escape from a joint-limit lock, robot.executive phase return_home):
        # the hierarchy becomes joint limits > joint target > velocity minimiser, the same limit task.
        self.joint_target = JointTargetTask(arm)
        limits = [t for t in self.tasks if isinstance(t, JointLimitTask)]
        self._joint_stack = limits + [self.joint_target, VelocityMinimiserTask(arm)]
        self.joint_mode = False

    def set_joint_target(self, q_target: np.ndarray, qdot_target: np.ndarray | None = None) -> None:
        """Track a joint-space target (and its velocity) in place of the task stack's pose, elbow,
        manipulability and posture until ``clear_joint_target``."""
        self.joint_target.set_target(q_target, qdot_target)
        self.joint_mode = True

    def clear_joint_target(self) -> None:
        """Back to the task stack (the end-effector target as last set)."""
        self.joint_mode = False

    def task(self, name: str) -> Task:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(name)

    @property
    def ee(self) -> EndEffectorPoseTask:
        return self.task("ee_pose")  # type: ignore[return-value]

    def update(self, q: np.ndarray) -> ControllerResult:
        t0 = time.perf_counter()
        q = np.asarray(q, dtype=float)
        self.arm.forward(q)
        for t in self.tasks:
            t.update(self.arm, q)
        stack = self.tasks
        if self.joint_mode:
            self.joint_target.update(self.arm, q)
            stack = self._joint_stack
        p = self.params
        lb, ub = velocity_bounds(self.arm, q, p.dt_s, p.position_limit_gain)
        ok = True
        if p.form == "pinv":
            raw = self.solve_pinv(stack)
        else:
            raw, ok = self.solve_qp(lb, ub, stack)
        qdot, scale = self._limit(raw, lb, ub)
        return ControllerResult(
            qdot_rad_s=qdot,
            task_errors={t.name: t.error_norm for t in self.tasks},
            task_activations={t.name: float(t.activation.max()) for t in self.tasks},
            velocity_scale=scale,
            solve_time_s=time.perf_counter() - t0,
            solver_ok=ok,
        )

    def _limit(self, raw: np.ndarray, lb: np.ndarray, ub: np.ndarray):
        ratio = float((np.abs(raw) * self._inv_vmax).max())
        if not np.isfinite(ratio):
            return np.zeros_like(raw), 0.0
        scale = 1.0 if ratio <= 1.0 else 1.0 / ratio
        qdot = raw * scale
        np.maximum(np.minimum(qdot, ub, out=qdot), lb, out=qdot)
        return qdot, scale

    # ---- pseudo-inverse form (iCAT) -------------------------------------------------------
    def _eig(self, M: np.ndarray):
        lam, V, info = lapack.dsyev(M)
        if info != 0:  # pragma: no cover - LAPACK failure
            lam, V = np.linalg.eigh(M)
        return lam, V

    def _regularised_gram(self, X: np.ndarray, a: np.ndarray):
        """``X^T A X + V^T P V`` as (eigenvalues, eigenvectors): one symmetric eigen-decomposition."""
        p = self.params
        M = X.T @ (a[:, None] * X)
        lam, V = self._eig(M)
        np.maximum(lam, 0.0, out=lam)
        reg = p.max_regularisation * (1.0 - smooth_step(lam / p.singular_eig_threshold))
        missing = self.n - X.shape[0]  # eigenvalues beyond rank m do not exist: p = 0 (ascending order)
        if missing > 0:
            reg[:missing] = 0.0
        return M, lam + reg, V

    @staticmethod
    def _pinv_from_eig(d: np.ndarray, V: np.ndarray) -> np.ndarray:
        inv = np.where(d > 1e-10, 1.0 / np.maximum(d, 1e-300), 0.0)
        return (V * inv) @ V.T

    def solve_pinv(self, tasks: list[Task] | None = None) -> np.ndarray:
        """iCAT hierarchy over ``tasks`` (default ``self.tasks``; module docstring); returns the unscaled ``rho_N``."""
        p = self.params
        Q = self._Q
        Q[:] = self._I
        rho = self._rho
        rho[:] = 0.0
        first = True
        for t in (self.tasks if tasks is None else tasks):
            a = t.activation
            if not a.any():
                continue  # A = 0: X^# = 0, neither rho nor Q change
            if not first and np.abs(Q).max() < 1e-12:
                break  # no freedom left: X = J Q = 0 for every lower level
            J = t.jacobian
            X = J if first else J @ Q
            d, V = self._regularised_gram(X, a)[1:]
            XtAA = X.T * (a * a)
            Y = self._pinv_from_eig(d, V) @ XtAA  # X^{#, A, I}
            if first:
                Yq = Y  # Q_{k-1} = I: the eta term vanishes
            else:
                IQ = self._I - Q
                R = (V * d) @ V.T + p.eta * (IQ.T @ IQ)
                lam2, V2 = self._eig(R)
                Yq = self._pinv_from_eig(lam2, V2) @ XtAA  # X^{#, A, Q_{k-1}}
            e = t.reference - J @ rho
            w = X @ (Yq @ e)  # W_k e
            QY = Y if first else Q @ Y
            rho += QY @ w
            Q = Q - QY @ X  # Q_k = Q_{k-1} (I - X^{#,A,I} X)
            first = False
        return rho.copy()

    def _solve_one_qp(self, qpsolvers, H, c, A, lower, upper):
        """``min 0.5 z^T H z + c^T z`` subject to ``lower <= A z <= upper``; None if it failed."""
        solver = self.params.qp_solver
        if solver == "daqp":  # straight to DAQP: two-sided rows as they are, no qpsolvers layer
            import daqp

            z, _, flag, _ = daqp.solve(H, c, A, upper, lower)
            return z if flag >= 1 else None
        G = np.vstack([A, -A])
        h = np.concatenate([upper, -lower])
        if solver == "osqp":  # OSQP wants sparse matrices and defaults to 1e-3 tolerances
            import scipy.sparse as sp

            return qpsolvers.solve_qp(
                sp.csc_matrix(H), c, sp.csc_matrix(G), h, solver=solver,
                eps_abs=1e-9, eps_rel=1e-9, polishing=False, max_iter=20000, verbose=False,
            )
        return qpsolvers.solve_qp(H, c, G, h, solver=solver)

    # ---- QP form ------------------------------------------------------------------------
    def solve_qp(self, lb: np.ndarray, ub: np.ndarray, tasks: list[Task] | None = None):
        """Sequential QPs over ``tasks`` (default ``self.tasks``; module docstring); returns (qdot, every level solved)."""
        import qpsolvers

        p = self.params
        n = self.n
        qdot = np.zeros(n)
        Z = np.eye(n)  # basis of the freedom left by fully active higher rows
        band_rows: list[np.ndarray] = []
        band_vals: list[float] = []
        band_half: list[float] = []
        ok = True
        for t in (self.tasks if tasks is None else tasks):
            a = t.activation
            active = a > 0.0
            if not active.any() or Z.shape[1] == 0:
                continue
            J = t.jacobian[active]
            aa = a[active]
            JZ = J @ Z
            WJZ = aa[:, None] * JZ
            r0 = aa * (J @ qdot - t.reference[active])
            H = WJZ.T @ WJZ + p.qp_damping * np.eye(Z.shape[1])
            c = WJZ.T @ r0
            A, upper, lower = Z, ub - qdot, lb - qdot
            if band_rows:
                Br = np.array(band_rows)
                v = np.array(band_vals) - Br @ qdot
                hw = np.array(band_half)
                A = np.vstack([Z, Br @ Z])
                upper = np.concatenate([upper, v + hw])
                lower = np.concatenate([lower, v - hw])
            # z = 0 stays feasible despite solver tolerance on earlier levels
            upper = np.maximum(upper, 0.0)
            lower = np.minimum(lower, 0.0)
            z = self._solve_one_qp(qpsolvers, H, c, np.ascontiguousarray(A), lower, upper)
            if z is None or not np.all(np.isfinite(z)):
                ok = False
                z = np.zeros(Z.shape[1])
            qdot = qdot + Z @ z
            # lock this level: full rows as exact equalities (shrink Z), partial rows as bands
            full = aa >= 1.0 - 1e-12
            if full.any():
                _, s, Vt = np.linalg.svd(JZ[full], full_matrices=True)
                rank = int(np.sum(s > 1e-9 * max(1.0, s[0] if s.size else 1.0)))
                Z = Z @ Vt[rank:].T
            for row, av in zip(J[~full], aa[~full]):
                band_rows.append(row)
                band_vals.append(float(row @ qdot))
                band_half.append((1.0 - float(av)) * p.qp_band_width)
        return qdot, ok
