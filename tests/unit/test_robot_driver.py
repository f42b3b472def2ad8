import numpy as np
import pytest

from robot.driver import ArmDriver, DriverParams, SimulatedArmDriver
from robot.model import load_arm


@pytest.fixture(scope="module")
def arm():
    return load_arm("baxter_left")


def test_is_an_arm_driver(arm):
    assert isinstance(SimulatedArmDriver(arm), ArmDriver)


def test_integrates_at_fixed_rate(arm):
    d = SimulatedArmDriver(arm, params=DriverParams(rate_hz=500.0))
    q0 = d.read_state().q_rad
    cmd = np.full(7, 0.1)
    for k in range(50):
        d.command_velocity(cmd, d.read_state().stamp_s)
        state = d.step()
    np.testing.assert_allclose(state.q_rad, q0 + 0.1 * 50 / 500.0, atol=1e-12)
    assert state.stamp_s == pytest.approx(0.1)
    assert not state.stopped_by_watchdog


def test_watchdog_stops_when_commands_stop(arm):
    d = SimulatedArmDriver(arm, params=DriverParams(rate_hz=100.0, command_timeout_s=0.2))
    d.command_velocity(np.full(7, 0.2), 0.0)
    moving = [d.step() for _ in range(30)]  # 0.3 s without a new command
    assert all(np.allclose(s.qdot_rad_s, 0.2) for s in moving[:20])  # age <= 0.2 s
    assert all(s.stopped_by_watchdog and np.all(s.qdot_rad_s == 0.0) for s in moving[21:])
    q_stop = moving[-1].q_rad
    assert np.array_equal(d.step().q_rad, q_stop)
    # a fresh command starts it again; a stale (old-stamped) one does not
    d.command_velocity(np.full(7, 0.2), -5.0)
    assert d.step().stopped_by_watchdog
    d.command_velocity(np.full(7, 0.2), d.read_state().stamp_s)
    assert not d.step().stopped_by_watchdog


def test_no_command_no_motion(arm):
    d = SimulatedArmDriver(arm)
    q0 = d.read_state().q_rad
    assert np.array_equal(d.step().q_rad, q0)


def test_clamps_to_velocity_and_position_limits(arm):
    q0 = arm.q_home_rad.copy()
    q0[0] = arm.q_max_rad[0] - 0.01
    q0[2] = arm.q_max_rad[2] + 0.1  # starts outside
    d = SimulatedArmDriver(arm, q0, DriverParams(rate_hz=100.0))
    cmd = 10.0 * arm.qdot_max_rad_s  # far too fast, outwards on every joint
    for _ in range(100):
        d.command_velocity(cmd, d.read_state().stamp_s)
        s = d.step()
        assert np.all(np.abs(s.qdot_rad_s) <= arm.qdot_max_rad_s)
        inside = (q0 >= arm.q_min_rad) & (q0 <= arm.q_max_rad)
        assert np.all(s.q_rad[inside] <= arm.q_max_rad[inside])
    assert s.q_rad[0] == arm.q_max_rad[0]
    assert s.q_rad[2] == q0[2], "a joint outside its range may not move further out"


def test_gripper_and_bad_commands(arm):
    d = SimulatedArmDriver(arm)
    assert not d.read_state().gripper_closed
    d.command_gripper(True)
    assert d.step().gripper_closed
    with pytest.raises(ValueError):
        d.command_velocity(np.zeros(6), 0.0)
    d.command_velocity(np.full(7, np.nan), d.read_state().stamp_s)
    assert np.all(d.step().qdot_rad_s == 0.0)
