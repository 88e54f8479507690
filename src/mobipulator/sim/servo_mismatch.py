"""Servo mismatch: a Physics whose wheels do not turn at the commanded speed.

The seed paper's servos "never turned at the same speed". This wrapper models a calibrated
continuous-rotation servo that is still off, as the friction model's servo parameters do: a
wheel commanded ``w`` turns at ``gain_i * w + offset_i`` (a speed gain and an offset per wheel,
rad/s; the offset is a neutral pulse a little off, so a wheel commanded 0 creeps). The wrapped
Physics (the ideal model here: servo mismatch without slip) receives the speeds the wheels
really turn at.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.errors import InvalidValueError
from mobipulator.physics import Physics, PhysicsWrapper
from mobipulator.sim.kinematic_physics import check_step_args
from mobipulator.state import State


class ServoMismatchPhysics(PhysicsWrapper):
    """``inner`` driven with each wheel's actual speed ``gain * w + offset``.

    Args:
        inner: the Physics the wheels act on.
        gain: (4,) speed gain per wheel (1 = as commanded), finite and > 0.
        offset: (4,) [rad/s] per wheel, finite.
    """

    def __init__(self, inner: Physics, gain: ArrayLike, offset: ArrayLike) -> None:
        g = np.asarray(gain, dtype=float)
        if g.shape != (4,) or not np.all(np.isfinite(g)) or np.any(g <= 0):
            raise InvalidValueError("gain", gain, "4 finite numbers > 0")
        o = np.asarray(offset, dtype=float)
        if o.shape != (4,) or not np.all(np.isfinite(o)):
            raise InvalidValueError("offset", offset, "4 finite numbers [rad/s]")
        super().__init__(inner)
        self.gain = g
        self.offset = o

    def actual_speeds(self, wheel_speeds: ArrayLike) -> np.ndarray:
        """(4,) [rad/s] the speeds the wheels turn at when commanded ``wheel_speeds``."""
        w = np.asarray(wheel_speeds, dtype=float)
        return self.gain * w + self.offset

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        w = check_step_args(wheel_speeds, dt)
        return self.inner.step(self.actual_speeds(w), dt)
