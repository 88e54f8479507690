"""The Physics interface: one door for everything that advances the world.

A Physics holds a :class:`~mobipulator.state.State` and a clock. ``step(wheel_speeds, dt)``
holds the four wheel speeds [rad/s] (wheel numbering of KINEMATICS.md: 1, 2 the hands, 3, 4 the
feet) for ``dt`` [s] and returns the new state; ``slip()`` tells what slipped in that step. The
ideal model (:class:`mobipulator.sim.KinematicPhysics`), the friction model and the link to the
real robot implement it, so planners, the executor and campaigns drive any of them the same way,
as dm_control separates its Physics from the Task acting on it.

Randomness (slip noise) comes only from a ``numpy.random.Generator`` given to the Physics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: Names of the contact kinds whose slip is reported, in this order.
SLIP_KINDS = ("feet_on_desk", "hands_on_sheet", "sheet_on_desk")


@dataclass(frozen=True)
class StepSlip:
    """What slipped during one step.

    Attributes:
        wheel_slip_speed: (4,) [m/s] slip speed of each wheel against the surface it touches
            (0 for a wheel that rolled without slipping).
        wheel_surface: (4,) what each wheel touched: "desk" or "sheet".
        sheet_slip_speed: [m/s] the largest slip speed of the sheet against the desk over its area.
        distance: [m] slip distance of each kind in :data:`SLIP_KINDS` during the step
            (speed integrated over the step; for the sheet, the area-weighted mean).
    """

    wheel_slip_speed: FloatArray
    wheel_surface: tuple[str, str, str, str]
    sheet_slip_speed: float
    distance: dict[str, float] = field(default_factory=dict)


def no_slip(
    wheel_surface: tuple[str, str, str, str] = ("sheet", "sheet", "desk", "desk"),
) -> StepSlip:
    """The slip of a step of the ideal model: none."""
    return StepSlip(np.zeros(4), wheel_surface, 0.0, dict.fromkeys(SLIP_KINDS, 0.0))


@runtime_checkable
class Physics(Protocol):
    """Anything that advances the world: a simulator or the robot.

    ``time`` [s] counts from the last :meth:`reset`.
    """

    @property
    def state(self) -> State: ...

    @property
    def time(self) -> float: ...

    def reset(self, state: State) -> None:
        """Put the world in ``state`` and set the clock to 0."""
        ...

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        """Hold ``wheel_speeds`` (4,) [rad/s] for ``dt`` [s]; return the new state."""
        ...

    def slip(self) -> StepSlip:
        """What slipped during the last step (no slip before the first)."""
        ...
