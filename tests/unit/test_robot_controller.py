import warnings

import numpy as np
import pytest

from robot.controller import ControllerParams, TaskPriorityController, velocity_bounds
from robot.driver import DriverParams, SimulatedArmDriver
from robot.model import load_arm
from robot.tasks import (EndEffectorPoseTask, ElbowPositionTask, JointLimitTask, Task, VelocityMinimiserTask,
                         default_tasks, smooth_step)

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::PendingDeprecationWarning")


@pytest.fixture(scope="module")
def baxter():
    return load_arm("baxter_left")


@pytest.fixture(scope="module")
def panda():
    return load_arm("panda")


def reachable_target(arm, rng, spread=0.4):
    q = np.clip(arm.q_home_rad + rng.uniform(-spread, spread, 7), arm.q_min_rad + 0.3, arm.q_max_rad - 0.3)
    return arm.ee_pose(q)


def run_to(arm, controller, T, ticks, q0=None):
    controller.ee.set_target(T)
    q = (arm.q_home_rad if q0 is None else q0).copy()
    dt = controller.params.dt_s
    for _ in range(ticks):
        q += controller.update(q).qdot_rad_s * dt
    return q


@pytest.mark.parametrize("form", ["pinv", "qp"])
def test_converges_to_reachable_poses(baxter, form):
    rng = np.random.default_rng(0)
    c = TaskPriorityController(baxter, ControllerParams(form=form, dt_s=0.01))
    for _ in range(3 if form == "pinv" else 1):
        T = reachable_target(baxter, rng)
        run_to(baxter, c, T, 600)
        assert c.ee.position_error_m < 1e-3
        assert c.ee.orientation_error_rad < 1e-2


def test_converges_on_panda(panda):
    rng = np.random.default_rng(1)
    c = TaskPriorityController(panda, ControllerParams(dt_s=0.01))
    T = reachable_target(panda, rng, spread=0.3)
    run_to(panda, c, T, 600)
    assert c.ee.position_error_m < 1e-3 and c.ee.orientation_error_rad < 1e-2


@pytest.mark.parametrize("form,ticks", [("pinv", 3000), ("qp", 600)])
def test_limits_never_crossed_on_long_random_runs(baxter, form, ticks):
    """Random (partly unreachable) targets, start outside the limits on two joints."""
    rng = np.random.default_rng(7)
    arm = baxter
    dt = 0.01
    c = TaskPriorityController(arm, ControllerParams(form=form, dt_s=dt))
    q = arm.q_home_rad.copy()
    q[1] = arm.q_max_rad[1] + 0.2  # shoulder beyond its upper limit
    q[3] = arm.q_min_rad[3] - 0.1  # elbow beyond its lower limit
    driver = SimulatedArmDriver(arm, q, DriverParams(rate_hz=1.0 / dt))
    outside = np.maximum(arm.q_min_rad - q, 0) + np.maximum(q - arm.q_max_rad, 0)
    for k in range(ticks):
        if k % 150 == 0:
            T = arm.ee_pose(arm.q_home_rad)
            T[:3, 3] += rng.uniform(-0.6, 0.6, 3)
            c.ee.set_target(T)
        state = driver.read_state()
        res = c.update(state.q_rad)
        assert np.all(np.isfinite(res.qdot_rad_s))
        assert np.all(np.abs(res.qdot_rad_s) <= arm.qdot_max_rad_s * (1 + 1e-12))
        driver.command_velocity(res.qdot_rad_s, state.stamp_s)
        new = driver.step().q_rad
        now_outside = np.maximum(arm.q_min_rad - new, 0) + np.maximum(new - arm.q_max_rad, 0)
        assert np.all(now_outside <= outside + 1e-12), f"tick {k}: moved further outside the limits"
        outside = now_outside
    assert np.all(outside == 0.0), "joints that started outside came back in"


class RowsTask(Task):
    """Some rows of another task, as its own priority level (for multi-level priority tests)."""

    def __init__(self, base: Task, rows, name):
        super().__init__(len(rows), base.jacobian.shape[1])
        self.base, self.rows, self.name = base, list(rows), name

    def update(self, arm, q):
        self.base.update(arm, q)
        self.jacobian[:] = self.base.jacobian[self.rows]
        self.reference[:] = self.base.reference[self.rows]
        self.error[:] = self.base.error[self.rows]


def solve_levels(arm, form, make_tasks, q, n_levels, **params):
    """``form`` is "pinv", "qp" (OSQP) or "qp:<backend>"."""
    form, _, solver = form.partition(":")
    tasks = make_tasks()[:n_levels]
    c = TaskPriorityController(arm, ControllerParams(form=form, qp_solver=solver or "osqp", **params), tasks)
    arm.forward(q)
    for t in c.tasks:
        t.update(arm, q)
    if form == "pinv":
        return c.solve_pinv(), c.tasks
    lb, ub = velocity_bounds(arm, q, 0.002, 0.5)
    qdot, ok = c.solve_qp(lb - 10.0, ub + 10.0)  # bounds far away: compare the hierarchy itself
    assert ok
    return qdot, c.tasks


@pytest.mark.parametrize("form", ["pinv", "qp", "qp:daqp"])
def test_strict_priority_over_four_levels(baxter, form):
    """Adding lower levels never changes what a higher level gets: |J_k (qdot_all - qdot_k)| < 1e-9.

    Levels: ee position (3), ee orientation (3), elbow position (3, one DoF left), velocity
    minimiser: three non-trivial levels share 7 DoF, each lower one squeezed into the null space of
    the ones above. (Strictness is exact wherever no level is regularised by the bell of eq. 4;
    near a singularity the bell trades it for bounded velocities, on purpose.)
    """
    arm = baxter
    rng = np.random.default_rng(11)
    for _ in range(3):
        q = arm.q_home_rad + rng.uniform(-0.3, 0.3, 7)
        T = arm.ee_pose(q)
        T[:3, 3] += rng.uniform(-0.05, 0.05, 3)
        elbow_target = arm.elbow_position(q) + rng.uniform(-0.05, 0.05, 3)

        def make_tasks():
            ee = EndEffectorPoseTask(arm)
            ee.set_target(T)
            el = ElbowPositionTask(arm)
            el.set_target(elbow_target)
            return [RowsTask(ee, [0, 1, 2], "ee_position"), RowsTask(ee, [3, 4, 5], "ee_orientation"), el,
                    VelocityMinimiserTask(arm)]

        sols = [solve_levels(arm, form, make_tasks, q, k) for k in (1, 2, 3, 4)]
        full, tasks = sols[-1]
        for k in range(3):
            J = tasks[k].jacobian
            assert np.abs(J @ (full - sols[k][0])).max() < 1e-9, f"level {k} changed by lower levels"
        assert np.abs(tasks[2].jacobian @ (full - sols[1][0])).max() > 1e-4, "the elbow level did act"
        # and the top level is met exactly (well-conditioned: no regularisation, no saturation)
        assert np.abs(tasks[0].jacobian @ full - tasks[0].reference).max() < 1e-6


@pytest.mark.parametrize("form", ["pinv", "qp", "qp:daqp"])
def test_strict_priority_on_paper_stack(baxter, form):
    arm = baxter
    rng = np.random.default_rng(5)
    q = arm.q_home_rad + rng.uniform(-0.3, 0.3, 7)
    T = arm.ee_pose(q)
    T[:3, 3] += [0.03, -0.02, 0.04]

    def make():
        ts = default_tasks(arm)
        ts[1].set_target(T)
        return ts

    two, tasks = solve_levels(arm, form, make, q, 2)
    full, _ = solve_levels(arm, form, make, q, 5)
    assert np.abs(tasks[1].jacobian @ (full - two)).max() < 1e-9


def test_finite_velocities_at_stretched_elbow_singularity(baxter):
    """Target 0.5 m beyond reach along the arm: the arm stretches (elbow straight), velocities stay
    finite and bounded before the final scaling, thanks to the bell regularisation of eq. (4).
    Only ee position and velocity levels: the joint-limit and manipulability tasks (and a fixed
    orientation) would keep the arm out of the singularity, and this test wants it in."""
    arm = baxter
    dt = 0.002
    ee = EndEffectorPoseTask(arm)
    c = TaskPriorityController(arm, ControllerParams(dt_s=dt), [RowsTask(ee, [0, 1, 2], "ee_position"),
                                                               VelocityMinimiserTask(arm)])
    q = arm.q_home_rad.copy()
    arm.forward(q)
    shoulder = arm.data.oMi[2].translation.copy()
    T = arm.ee_pose(q)
    reach = T[:3, 3] - shoulder
    T[:3, 3] = shoulder + reach / np.linalg.norm(reach) * 1.6
    ee.set_target(T)
    smallest_sv, largest_raw = np.inf, 0.0
    for _ in range(1500):
        res = c.update(q)
        raw = c.solve_pinv()
        assert np.all(np.isfinite(res.qdot_rad_s)) and np.all(np.isfinite(raw))
        assert np.all(np.abs(res.qdot_rad_s) <= arm.qdot_max_rad_s * (1 + 1e-12))
        smallest_sv = min(smallest_sv, np.linalg.svd(ee.jacobian[:3], compute_uv=False).min())
        largest_raw = max(largest_raw, np.linalg.norm(raw))
        q = q + res.qdot_rad_s * dt
    assert smallest_sv < 0.05, f"arm did not stretch into the regularised band (smallest linear singular value {smallest_sv:.3f})"
    assert largest_raw < 20.0


class JointPushTask(Task):
    """Test task: drive one joint at a constant velocity."""

    name = "push"

    def __init__(self, n, joint, velocity):
        super().__init__(1, n)
        self.jacobian[0, joint] = 1.0
        self.reference[0] = velocity

    def update(self, arm, q):
        pass


@pytest.mark.parametrize("form", ["pinv", "qp"])
def test_no_jump_when_joint_limit_task_activates(baxter, form):
    """A lower task pushes the elbow joint into its lower limit at 0.5 rad/s: the joint-limit task
    (top level) switches on through its smooth activation, and qdot changes little per tick. The
    two settle where the partly active limit task balances the push (iCAT's transition zone)."""
    arm = baxter
    dt = 0.002
    joint = 3
    tasks = [JointLimitTask(arm), JointPushTask(7, joint, -0.5), VelocityMinimiserTask(arm)]
    c = TaskPriorityController(arm, ControllerParams(dt_s=dt, form=form), tasks)
    q = arm.q_home_rad.copy()
    q[joint] = arm.q_min_rad[joint] + 0.6
    qdots, acts = [], []
    for _ in range(1000 if form == "pinv" else 500):
        res = c.update(q)
        acts.append(tasks[0].activation[joint])
        qdots.append(res.qdot_rad_s[joint])
        q = q + res.qdot_rad_s * dt
    acts, qdots = np.array(acts), np.array(qdots)
    assert acts[0] == 0.0 and acts.max() > 0.5, "the joint-limit task did switch on"
    assert qdots[0] == pytest.approx(-0.5)
    steps = np.abs(np.diff(qdots))
    assert steps.max() < 0.03, f"largest per-tick velocity change {steps.max():.4f} rad/s"
    assert q[joint] > arm.q_min_rad[joint]


def test_single_level_is_eq4_pseudo_inverse(baxter):
    """One fully active, well-conditioned level: eq. (4) is the plain pseudo-inverse."""
    arm = baxter
    q = arm.q_home_rad + 0.1
    T = arm.ee_pose(q)
    T[:3, 3] += [0.02, 0.0, -0.01]
    ee = EndEffectorPoseTask(arm)
    ee.set_target(T)
    c = TaskPriorityController(arm, ControllerParams(), [ee])
    arm.forward(q)
    ee.update(arm, q)
    np.testing.assert_allclose(c.solve_pinv(), np.linalg.pinv(ee.jacobian) @ ee.reference, atol=1e-12)


@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_qp_form_with_other_backends(baxter, solver):
    qpsolvers = pytest.importorskip("qpsolvers")
    if solver not in qpsolvers.available_solvers:
        pytest.skip(f"{solver} not installed")
    rng = np.random.default_rng(2)
    c = TaskPriorityController(baxter, ControllerParams(form="qp", qp_solver=solver, dt_s=0.01))
    run_to(baxter, c, reachable_target(baxter, rng), 400)
    assert c.ee.position_error_m < 1e-3


def test_unknown_form(baxter):
    with pytest.raises(ValueError):
        TaskPriorityController(baxter, ControllerParams(form="magic"))


@pytest.mark.parametrize("form", ["pinv", "qp"])
def test_orientation_free_reaches_position_with_any_orientation(baxter, form):
    """With the end-effector task's orientation activation at 0 the task is the tool centre point's
    position: a position 0.2 m above a reachable pose is reached with a target orientation that is
    half a turn off, and the orientation is left where the lower tasks put it."""
    rng = np.random.default_rng(3)
    c = TaskPriorityController(baxter, ControllerParams(form=form, dt_s=0.01))
    T = reachable_target(baxter, rng)
    T[2, 3] += 0.2
    T[:3, :3] = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])   # a half turn the lift does not ask for
    c.ee.set_orientation_activation(0.0)
    run_to(baxter, c, T, 600)
    assert np.all(c.ee.activation[3:] == 0.0) and np.all(c.ee.activation[:3] == 1.0)
    assert c.ee.position_error_m < 1e-3
    assert c.ee.orientation_error_rad > 0.5   # not pulled to the target orientation
    c.ee.set_orientation_activation(1.5)
    assert c.ee.orientation_activation == 1.0


def _fade_run(arm, activation_at):
    """Largest per-tick qdot change while the target rises 0.1 m/s and the orientation activation
    follows ``activation_at(tick)``."""
    dt = 0.01
    c = TaskPriorityController(arm, ControllerParams(dt_s=dt))
    q = arm.q_home_rad.copy()
    T0 = arm.ee_pose(q)
    qdots = []
    for k in range(200):
        T = T0.copy()
        T[2, 3] += 0.1 * k * dt
        c.ee.set_target(T, np.array([0, 0, 0.1, 0, 0, 0]))
        c.ee.set_orientation_activation(activation_at(k))
        res = c.update(q)
        qdots.append(res.qdot_rad_s.copy())
        q = q + res.qdot_rad_s * dt
    return float(np.abs(np.diff(np.array(qdots), axis=0)).max())


def test_orientation_fade_has_no_jump(baxter):
    """Fading the orientation rows out over 1 s (quintic, as the executive's lift does) while the target
    moves changes qdot by a few hundredths of a rad/s per tick; switching them off at once jumps by
    ~0.8 rad/s (measured 0.03 and 0.81)."""
    smooth = _fade_run(baxter, lambda k: 1.0 - smooth_step((k - 50) / 100))
    abrupt = _fade_run(baxter, lambda k: 0.0 if k >= 100 else 1.0)
    assert smooth < 0.05, f"largest per-tick velocity change {smooth:.4f} rad/s"
    assert abrupt > 10 * smooth


@pytest.mark.parametrize("form", ["pinv", "qp"])
def test_joint_mode_tracks_a_joint_target_from_the_limits(baxter, form):
    """Joint mode (the executive's return_home): from joints at their limits, with an end-effector
    target elsewhere, a fixed joint target (home) is reached within limits; clearing it returns to the
    end-effector target."""
    c = TaskPriorityController(baxter, ControllerParams(form=form, dt_s=0.01))
    q = np.clip(baxter.q_home_rad + np.array([1.5, -1.5, 2.5, 1.2, -2.5, 1.5, -2.5]), baxter.q_min_rad, baxter.q_max_rad)
    c.ee.set_target(reachable_target(baxter, np.random.default_rng(3)))
    c.set_joint_target(baxter.q_home_rad)
    assert c.joint_mode
    for _ in range(800):
        r = c.update(q)
        q = q + r.qdot_rad_s * 0.01
        assert np.all(q >= baxter.q_min_rad - 1e-9) and np.all(q <= baxter.q_max_rad + 1e-9)
        assert np.all(np.abs(r.qdot_rad_s) <= baxter.qdot_max_rad_s + 1e-12)
    assert np.max(np.abs(q - baxter.q_home_rad)) < 1e-3
    c.clear_joint_target()
    T = baxter.ee_pose(np.clip(baxter.q_home_rad + 0.2, baxter.q_min_rad, baxter.q_max_rad))
    q = run_to(baxter, c, T, 600, q0=q)
    assert c.ee.position_error_m < 1e-3


def test_joint_mode_feed_forward_follows_a_moving_target(baxter):
    c = TaskPriorityController(baxter, ControllerParams(dt_s=0.01))
    q0, q1 = baxter.q_home_rad.copy(), baxter.q_home_rad + np.array([0.3, 0.2, -0.3, -0.4, 0.3, 0.2, -0.3])
    q, worst = q0.copy(), 0.0
    for k in range(201):   # a 2 s line at constant speed
        s = k / 200
        c.set_joint_target(q0 + s * (q1 - q0), (q1 - q0) / 2.0)
        q = q + c.update(q).qdot_rad_s * 0.01
        worst = max(worst, float(np.max(np.abs(q - (q0 + min(s + 0.005, 1.0) * (q1 - q0))))))
    assert worst < 1e-2
