"""Result objects of a simulation: what happened, sampled, with the constraint events."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.errors import InvalidValueError
from mobipulator.physics import SLIP_KINDS
from mobipulator.se2 import FloatArray
from mobipulator.state import State


@dataclass(frozen=True)
class Event:
    """A constraint's clearance crossed zero (it became violated).

    Attributes:
        time: [s] from the start of the plan, located to 1e-9 s.
        segment: index of the segment in the plan.
        constraint: name from mobipulator.constraints.CONSTRAINT_NAMES.
        wheel: the wheel concerned, or None.
        description: what the constraint asks for.
        T_desk_robot, T_desk_sheet: poses at the event.
        clearance: [m] the constraint's clearance at ``time`` (<= 0, about zero: the event is
            located just after the crossing).
        point_desk: (2,) [m] desk frame, the witness: where the clearance is attained (the
            wheel's contact point, the sheet corner, or the point of the robot footprint or
            sheet deepest in the obstacle); see :class:`mobipulator.constraints.Witness`.
        boundary_desk: (2,) [m] desk frame, the nearest point of the boundary that was crossed.
        obstacle: index into the scenario's obstacles for obstacle constraints, else None.
        corner: the sheet corner (:data:`mobipulator.geometry.CORNER_NAMES`) for
            sheet_on_desk, else None.
        The witness fields are None when the producer of the event gave none.
    """

    time: float
    segment: int
    constraint: str
    wheel: int | None
    description: str
    T_desk_robot: FloatArray
    T_desk_sheet: FloatArray
    clearance: float | None = None
    point_desk: FloatArray | None = None
    boundary_desk: FloatArray | None = None
    obstacle: int | None = None
    corner: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "violation",
            "time": self.time,
            "segment": self.segment,
            "constraint": self.constraint,
            "wheel": self.wheel,
            "description": self.description,
            "robot": se2.wrap_pose(self.T_desk_robot).tolist(),
            "sheet": se2.wrap_pose(self.T_desk_sheet).tolist(),
            "clearance": self.clearance,
            "point_desk": _point_or_none(self.point_desk),
            "boundary_desk": _point_or_none(self.boundary_desk),
            "obstacle": self.obstacle,
            "corner": self.corner,
        }


def _point_or_none(p: FloatArray | None) -> list[float] | None:
    return None if p is None else [float(v) for v in p]


@dataclass(frozen=True)
class Trajectory:
    """Samples of the motion. Angles are continuous (not wrapped) so they can be plotted.

    Attributes:
        times: (N,) [s].
        T_desk_robot, T_sheet_robot, T_desk_sheet: (N, 3).
        segment: (N,) index of the segment each sample lies in.
        clearances: (N, K) [m] in the order of constraints.CONSTRAINT_NAMES (empty (N, 0) when the
            simulation ran without constraints).
        slip_speed: (N, 5) [m/s] for a stepped run: each wheel's slip speed (wheels 1..4) and the
            sheet's largest slip speed on the desk, over the step that ended at each sample;
            None for the exact ideal simulator (nothing slips).
    """

    times: FloatArray
    T_desk_robot: FloatArray
    T_sheet_robot: FloatArray
    T_desk_sheet: FloatArray
    segment: np.ndarray
    clearances: FloatArray
    slip_speed: FloatArray | None = None


class SimStatus(enum.StrEnum):
    """How a simulation ended. A StrEnum: ``SimStatus.OK == "ok"`` and JSON shows "ok".

    OK: every clearance stayed >= 0 (or constraints were not checked).
    VIOLATED: a constraint was violated (see ``SimResult.events``).
    """

    OK = "ok"
    VIOLATED = "violated"


@dataclass(frozen=True)
class SimResult:
    """What a simulation of a plan from a scenario's start produced.

    Attributes:
        status: :class:`SimStatus` (a string "ok" or "violated" given here is converted).
        events: violations in time order (at most one when the simulation stops at the first).
        trajectory: sampled motion.
        final: state at the end (the event time when stopped there).
        min_clearance: per constraint, (minimum clearance [m], time [s]) over what was simulated.
        end_time: [s] simulated time.
        checked: whether constraints were checked.
        scenario, plan: the inputs, kept so that viewers need nothing else.
        physics: the model that ran: "ideal" or "friction" (or another Physics' ``model``).
        slip: [m] total slip distance of each kind in mobipulator.physics.SLIP_KINDS.
        ideal: for a run of another model, the ideal model's motion of the same plan over the
            same time (the ghost the viewers draw beside the real motion); None otherwise.
    """

    status: SimStatus
    events: tuple[Event, ...]
    trajectory: Trajectory
    final: State
    min_clearance: dict[str, tuple[float, float]]
    end_time: float
    checked: bool
    scenario: Any = field(repr=False)
    plan: Any = field(repr=False)
    physics: str = "ideal"
    slip: dict[str, float] = field(default_factory=lambda: dict.fromkeys(SLIP_KINDS, 0.0))
    ideal: Trajectory | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "status", SimStatus(self.status))
        except ValueError:
            raise InvalidValueError(
                "status", self.status, f"one of {[s.value for s in SimStatus]}"
            ) from None

    @property
    def ok(self) -> bool:
        """No constraint was violated."""
        return self.status is SimStatus.OK

    @property
    def goal_reached(self) -> bool:
        """The sheet ends within the scenario's tolerance of its goal (and the robot of its
        ``robot_goal``, when the scenario has one)."""
        tol_p, tol_a = self.scenario.tolerance
        dpos, dth = self.goal_error()
        if dpos > tol_p or dth > tol_a:
            return False
        robot_goal = getattr(self.scenario, "robot_goal", None)
        if robot_goal is None:
            return True
        rp, ra = se2.distance(self.final.T_desk_robot, robot_goal)
        return float(rp) <= tol_p and float(ra) <= tol_a

    def goal_error(self) -> tuple[float, float]:
        """Final sheet error: (position [m], |angle| [rad]) to the scenario's sheet goal."""
        dpos, dth = se2.distance(self.final.T_desk_sheet, self.scenario.sheet_goal)
        return float(dpos), float(dth)

    def to_dict(self) -> dict[str, Any]:
        dpos, dth = self.goal_error()
        return {
            "status": self.status,
            "final": {
                "robot": se2.wrap_pose(self.final.T_desk_robot).tolist(),
                "sheet": se2.wrap_pose(self.final.T_desk_sheet).tolist(),
                "shape": se2.wrap_pose(self.final.T_sheet_robot).tolist(),
            },
            "events": [e.to_dict() for e in self.events],
            "end_time": self.end_time,
            "plan_duration": float(self.plan.duration),
            "constraints_checked": self.checked,
            "min_clearance": {
                k: {"clearance": (v if np.isfinite(v) else None), "time": t}
                for k, (v, t) in self.min_clearance.items()
            },
            "goal_error": {"position_m": dpos, "angle_rad": dth},
            "goal_reached": self.goal_reached,
            "physics": self.physics,
            "slip": {k: float(self.slip.get(k, 0.0)) for k in SLIP_KINDS},
        }
