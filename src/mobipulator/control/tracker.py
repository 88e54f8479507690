"""The closed loop's tracker: follow a plan with the feedback law, inside its tube.

:class:`Tracker` turns the plan's wheel speeds plus the feedback law of
:mod:`~mobipulator.control.tracking` into commands, step by step through the
:class:`~mobipulator.control.drive.Drive`, and says why it stopped following: the estimate left
the tube around the plan, or the safety filter refused the next command.
"""

from __future__ import annotations

import math

import numpy as np

from mobipulator import se2
from mobipulator.control.drive import Drive
from mobipulator.control.options import TrackingOptions
from mobipulator.control.tracking import PlanReference, tracking_wheel_speeds
from mobipulator.schedule import Plan, Segment
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: Start of the reason a refused command gives (the replanner widens its margins after it).
BLOCKED = "the next step would break"
#: Part of the reason a tube exit gives (the replanner widens its carry arcs after it).
LEFT_TUBE = "left the tube around the plan"


class Tracker:
    """Follows plans through ``drive`` (see the module docstring). ``ref`` is the plan being
    followed and ``tau`` [s] how far along it (the replanner's warm start reads them)."""

    def __init__(self, drive: Drive, options: TrackingOptions) -> None:
        self.drive = drive
        self.o = options
        self.ref: PlanReference | None = None
        self.tau = 0.0

    def deviation(self, ref: State) -> str | None:
        """Why the estimate is outside the tube around ``ref``, or None."""
        o, e = self.o, self.drive.est.state
        for name, a, b in (
            ("robot", e.T_desk_robot, ref.T_desk_robot),
            ("sheet", e.T_desk_sheet, ref.T_desk_sheet),
        ):
            dp, da = se2.distance(a, b)
            if dp > o.tube_position_m or da > o.tube_angle_rad:
                return (
                    f"the {name} {LEFT_TUBE} "
                    f"({float(dp) * 1000:.1f} mm, {math.degrees(float(da)):.1f} deg)"
                )
        return None

    def track(self, ref: PlanReference) -> str | None:
        """Follow the plan to its end; the reason to replan, or None when it ended.

        The plan's clock ``tau`` advances with the world's, slowed by the factor the command was
        scaled down by to respect the servos' limit (time-scaling: a drive that slips needs a
        larger command, and the plan waits for it rather than running ahead)."""
        d = self.drive
        dt = d.dt
        tau = 0.0
        self.ref, self.tau = ref, 0.0
        limit = d.robot.max_wheel_speed
        while tau < ref.duration - 1e-9:
            why = self.deviation(ref.at(tau)[0])
            if why is not None:
                return why
            ref_state, w_ff = ref.at(tau + dt)  # where the plan is after the step
            u = tracking_wheel_speeds(d.robot, d.est.state, ref_state, w_ff, self.o.gains)
            raw = d.invert(u)
            peak = float(np.abs(raw).max())
            scale = min(1.0, limit / peak) if peak > 0 else 1.0
            w = raw * scale
            bad = d.safety.forbidden(w, dt)
            if bad is not None:
                return f"{BLOCKED} {bad} at the estimate"
            d.tick(w)
            tau += dt * scale
            self.tau = tau
        return None

    def follow_moves(self, moves: list[tuple[FloatArray, float]]) -> str | None:
        """Follow ``moves`` (wheel speeds, duration) as a small plan, with the tracking
        feedback (the servos' errors, the feet held where they stand); a refused command or a
        tube exit ends it early: why (recorded as a ``correction-cut``), else None."""
        d = self.drive
        segments = [Segment(u, dur, "corrective hand move") for u, dur in moves]
        ref = PlanReference(Plan(d.robot, tuple(segments)), d.est.state)
        why = self.track(ref)
        if why is not None:
            d.rec.event(d.physics.time, "correction-cut", why)
        return why
