"""The ideal no-slip model behind the :class:`~mobipulator.physics.Physics` interface.

Each step is exact (two SE(2) exponentials, KINEMATICS.md §2: the feet move ``T_desk_robot``,
the hands move ``T_sheet_robot``), so stepping a plan segment by segment gives the same state as
:func:`mobipulator.sim.simulate` to rounding. Nothing slips.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import robot_twist, robot_twist_relative_to_sheet
from mobipulator.physics import StepSlip, no_slip
from mobipulator.robot import Robot
from mobipulator.state import State


class KinematicPhysics:
    """The ideal model: every wheel rolls without slipping on the surface it is meant to touch."""

    model = "ideal"

    def __init__(self, robot: Robot, state: State) -> None:
        self.robot = robot
        self._state = state
        self._time = 0.0

    def reset(self, state: State) -> None:
        self._state = state
        self._time = 0.0

    @property
    def state(self) -> State:
        return self._state

    @property
    def time(self) -> float:
        return self._time

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        """Hold ``wheel_speeds`` (4,) [rad/s] for ``dt`` [s] >= 0, exactly."""
        w = check_step_args(wheel_speeds, dt)
        T = se2.compose(self._state.T_desk_robot, se2.exp(robot_twist(self.robot, w) * dt))
        S = se2.compose(
            self._state.T_sheet_robot, se2.exp(robot_twist_relative_to_sheet(self.robot, w) * dt)
        )
        self._state = State(T, S)
        self._time += dt
        return self._state

    def slip(self) -> StepSlip:
        return no_slip()


def check_step_args(wheel_speeds: ArrayLike, dt: float) -> np.ndarray:
    """The wheel speeds as a (4,) float array; refuse a wrong shape, non-finite values or dt < 0."""
    w = np.asarray(wheel_speeds, dtype=float)
    if w.shape != (4,) or not np.all(np.isfinite(w)):
        raise InvalidValueError("wheel_speeds", wheel_speeds, "4 finite numbers [rad/s]")
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt < 0:
        raise InvalidValueError("dt", dt, "a finite number of seconds >= 0")
    return w
