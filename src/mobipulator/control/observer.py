"""What a run tells a listener while it runs: the seam a live log or a stream hangs on.

The executor keeps its own trace (:class:`~mobipulator.control.result.RunTrace`) and hands the
same facts, as they happen, to an optional :class:`RunObserver` (the MCAP recorder of
:mod:`mobipulator.logs` is one), so a log of a run that dies half-way holds what happened
until then. Times are the world's clock [s]; poses are ``(x, y, theta)`` in the desk frame.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from mobipulator.se2 import FloatArray
from mobipulator.state import State

if TYPE_CHECKING:
    from mobipulator.control.result import RunEvent
    from mobipulator.control.sensor import Measurement
    from mobipulator.schedule import Plan


class RunObserver(Protocol):
    """A listener of one run (every method is called from the executor's thread).

    ``sample``: one control step is about to start at world time ``t`` [s]: the true state,
    the estimate's mean ``est_x`` (robot pose at 0:3, sheet pose at 3:6) and covariance
    ``est_P`` (same order), and the wheel speeds ``w`` (4,) [rad/s] commanded over the step.
    ``measurement``: a camera measurement and what the estimator did with its robot and sheet
    pose (names of :data:`~mobipulator.control.result.MEASUREMENT_FATES`).
    ``event``: an event of the run. ``plan``: a plan starts at ``t`` from the estimated
    ``start``.
    """

    def sample(
        self, t: float, true: State, est_x: FloatArray, est_P: FloatArray, w: FloatArray
    ) -> None: ...

    def measurement(self, m: Measurement, fates: tuple[str, str]) -> None: ...

    def event(self, event: RunEvent) -> None: ...

    def plan(self, t: float, plan: Plan, start: State) -> None: ...
