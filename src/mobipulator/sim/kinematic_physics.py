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
from mobipulator.kinematics import mode_code, mode_twists
from mobipulator.physics import StepSlip, no_slip
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray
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

    #: :meth:`step` takes the segment's contact mode (the stepped simulator passes it).
    takes_mode = True

    def step(self, wheel_speeds: ArrayLike, dt: float, mode: str = "dual") -> State:
        """Hold ``wheel_speeds`` (4,) [rad/s] for ``dt`` [s] >= 0, exactly, in contact ``mode``
        (mobipulator.schedule.MODES: which wheels rest on the sheet)."""
        w = check_step_args(wheel_speeds, dt)
        xi, xr = mode_twists(self.robot, w, mode_code(mode))
        T = move_pose(self._state.T_desk_robot, float(xi[0]), float(xi[1]), float(xi[2]), dt)
        S = move_pose(self._state.T_sheet_robot, float(xr[0]), float(xr[1]), float(xr[2]), dt)
        self._state = State(T, S)
        self._time += dt
        return self._state

    def slip(self) -> StepSlip:
        return no_slip()


def move_pose(T: FloatArray, vx: float, vy: float, om: float, dt: float) -> FloatArray:
    """``T * Exp((vx, vy, om) dt)`` for one pose in scalar arithmetic: the same formula as
    :func:`mobipulator.se2.exp` and :func:`mobipulator.se2.compose` (their batched numpy costs
    more than the arithmetic for a single pose)."""
    x, y, th = float(T[0]), float(T[1]), float(T[2])
    ux, uy, t = vx * dt, vy * dt, om * dt
    if abs(t) < se2._SMALL_ANGLE:
        t2 = t * t
        a, b = 1.0 - t2 / 6.0 + t2 * t2 / 120.0, t / 2.0 - t * t2 / 24.0
    else:
        h = math.sin(0.5 * t)
        a, b = math.sin(t) / t, 2.0 * h * h / t
    dx, dy = a * ux - b * uy, b * ux + a * uy
    c, s = math.cos(th), math.sin(th)
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy, th + t])


def check_step_args(wheel_speeds: ArrayLike, dt: float) -> np.ndarray:
    """The wheel speeds as a (4,) float array; refuse a wrong shape, non-finite values or dt < 0."""
    w = np.asarray(wheel_speeds, dtype=float)
    if w.shape != (4,) or not np.all(np.isfinite(w)):
        raise InvalidValueError("wheel_speeds", wheel_speeds, "4 finite numbers [rad/s]")
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt < 0:
        raise InvalidValueError("dt", dt, "a finite number of seconds >= 0")
    return w
