"""Arm driver interface and a simulated stub that integrates velocity commands.

``ArmDriver`` is what the rest of the system talks to; a real driver (Baxter's, Panda's) implements
the same three calls. ``SimulatedArmDriver`` is a pure core: the caller advances its clock with
``step(now_s)`` at a fixed rate (the shell does it from a timer), so tests run faster than real time.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from robot.controller import velocity_bounds
from robot.model import ArmModel


@dataclass
class ArmState:
    """What a driver reports: joint positions / velocities and the gripper."""

    names: tuple[str, ...]
    q_rad: np.ndarray
    qdot_rad_s: np.ndarray
    stamp_s: float
    gripper_closed: bool
    command_age_s: float  # time since the newest velocity command (inf: none yet)
    stopped_by_watchdog: bool


class ArmDriver(abc.ABC):
    """The interface every arm driver implements (simulated or real)."""

    @abc.abstractmethod
    def read_state(self) -> ArmState: ...

    @abc.abstractmethod
    def command_velocity(self, qdot_rad_s: np.ndarray, stamp_s: float) -> None:
        """Joint velocity command, stamped with the time it was computed (driver's clock, s)."""

    @abc.abstractmethod
    def command_gripper(self, closed: bool) -> None: ...


@dataclass
class DriverParams:
    rate_hz: float = 500.0
    command_timeout_s: float = 0.2  # commands older than this: zero velocity


class SimulatedArmDriver(ArmDriver):
    """Integrates commanded joint velocities at a fixed rate (explicit Euler, ``q += qdot dt``).

    Each step clamps the command to the model's velocity limits and to the bounds that keep one step
    inside the position limits (``velocity_bounds`` with gain 1: a joint may end exactly on a limit,
    never beyond; a joint that starts outside may only move back in). A command older than
    ``command_timeout_s`` at step time (or none at all) gives zero velocity: the watchdog.
    The gripper is ideal: it is where it was last commanded.
    """

    def __init__(self, arm: ArmModel, q0_rad: np.ndarray | None = None, params: DriverParams | None = None,
                 start_s: float = 0.0):
        self.arm = arm
        self.params = params or DriverParams()
        self.dt_s = 1.0 / self.params.rate_hz
        self._q = np.array(arm.q_home_rad if q0_rad is None else q0_rad, dtype=float)
        self._qdot = np.zeros_like(self._q)
        self._cmd = np.zeros_like(self._q)
        self._cmd_stamp_s = -np.inf
        self._start_s = start_s
        self._ticks = 0
        self._now_s = start_s
        self._gripper_closed = False
        self._stopped = True

    def command_velocity(self, qdot_rad_s: np.ndarray, stamp_s: float) -> None:
        qdot = np.asarray(qdot_rad_s, dtype=float)
        if qdot.shape != self._q.shape:
            raise ValueError(f"velocity command of shape {qdot.shape}, expected {self._q.shape}")
        if not np.all(np.isfinite(qdot)):
            qdot = np.zeros_like(self._q)  # a NaN command is no command
        if stamp_s >= self._cmd_stamp_s:
            self._cmd = qdot.copy()
            self._cmd_stamp_s = float(stamp_s)

    def command_gripper(self, closed: bool) -> None:
        self._gripper_closed = bool(closed)

    def step(self, now_s: float | None = None) -> ArmState:
        """Advance one period (to ``now_s`` if given, else by ``1 / rate_hz``) and return the state."""
        self._ticks += 1
        self._now_s = self._start_s + self._ticks * self.dt_s if now_s is None else float(now_s)
        age = self._now_s - self._cmd_stamp_s
        self._stopped = age > self.params.command_timeout_s
        if self._stopped:
            self._qdot[:] = 0.0
        else:
            lb, ub = velocity_bounds(self.arm, self._q, self.dt_s, 1.0)
            np.clip(self._cmd, lb, ub, out=self._qdot)
            q_old = self._q.copy()
            self._q += self._qdot * self.dt_s
            # rounding: a joint that was inside its range ends at most on the limit
            np.minimum(self._q, np.maximum(self.arm.q_max_rad, q_old), out=self._q)
            np.maximum(self._q, np.minimum(self.arm.q_min_rad, q_old), out=self._q)
        return self.read_state()

    def read_state(self) -> ArmState:
        return ArmState(
            names=self.arm.joint_names,
            q_rad=self._q.copy(),
            qdot_rad_s=self._qdot.copy(),
            stamp_s=self._now_s,
            gripper_closed=self._gripper_closed,
            command_age_s=self._now_s - self._cmd_stamp_s,
            stopped_by_watchdog=self._stopped,
        )
