"""The result of one run of the executor: status, the true final state, what happened."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.state import State


class RunStatus(enum.Enum):
    """How a run ended, judged on the TRUE final sheet pose.

    EXACT: the sheet is within the scenario's tolerance of its goal.
    APPROXIMATE: the run went to its end (plan done, corrections spent) outside the tolerance.
    FAILED: the run stopped early for a reason (no plan, camera lost, uncertainty past its
        bound, no safe motion, time limit) and the sheet is outside the tolerance.
    """

    EXACT = "exact"
    APPROXIMATE = "approximate"
    FAILED = "failed"


class EventKind(enum.StrEnum):
    """What a :class:`RunEvent` records (a str: ``kind == "replan"`` holds).

    PLAN, REPLAN: a plan was made (first, or again from the estimate); PLAN_FAILED: none was
    found. OUTLIER: a camera pose refused by the gate; REACQUIRED: the estimate reset to the
    camera's pose; FRAME_DROPPED: a frame the tracker could not use; CAMERA_LOST, CAMERA_BACK:
    no pose fused for a while, and fused again. SLIP_PREDICTED: the slip model refused a move;
    NO_HAND_MOVE: no safe hand-only correction; HANDS_SLIPPED: a hand move missed;
    CORRECTION, CORRECTION_CUT, CORRECTIONS_SPENT: the corrective phase's moves; DONE: the
    sheet within the tolerance; STOP: the run stopped for a reason. IDENTIFIED: the servos'
    lag and dead band fitted anew (OUTLIER also marks a pose the frame gate dropped as a
    one-frame jump); CAMERA_FAULT: a run of them; UNCONFIRMED: the estimate could not get
    sure of arrival;
    RETREAT, RETREAT_FAILED, RETREAT_CUT: a run that gave up went back towards its start.
    RECOVERY: a hand move that put a start breaking a hand or foot constraint right (or
    gave a hand or foot pinned at an edge room before a replan); RECOVERY_CUT: one cut short.
    """

    PLAN = "plan"
    REPLAN = "replan"
    PLAN_FAILED = "plan-failed"
    OUTLIER = "outlier"
    REACQUIRED = "reacquired"
    FRAME_DROPPED = "frame-dropped"
    CAMERA_LOST = "camera-lost"
    CAMERA_BACK = "camera-back"
    SLIP_PREDICTED = "slip-predicted"
    NO_HAND_MOVE = "no-hand-move"
    HANDS_SLIPPED = "hands-slipped"
    CORRECTION = "correction"
    CORRECTION_CUT = "correction-cut"
    CORRECTIONS_SPENT = "corrections-spent"
    DONE = "done"
    STOP = "stop"
    IDENTIFIED = "identified"
    CAMERA_FAULT = "camera-fault"
    UNCONFIRMED = "unconfirmed"
    RETREAT = "retreat"
    RETREAT_FAILED = "retreat-failed"
    RETREAT_CUT = "retreat-cut"
    RECOVERY = "recovery"
    RECOVERY_CUT = "recovery-cut"


@dataclass(frozen=True)
class RunEvent:
    """Something the executor did or noticed, at world time ``time`` [s]; ``kind`` one of
    :class:`EventKind` (a plain string of one is turned into it)."""

    time: float
    kind: EventKind
    detail: str
    data: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", EventKind(self.kind))  # refuses an undeclared kind

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"time": self.time, "kind": self.kind.value, "detail": self.detail}
        out.update(self.data)
        return out


@dataclass(frozen=True)
class RunTrace:
    """Samples of one run, one per control step (angles continuous, not wrapped).

    Attributes:
        times: (N,) [s] world time.
        true_robot, true_sheet: (N, 3) the world's state (the last measurement on the robot).
        est_robot, est_sheet: (N, 3) the estimate (equal to the plan's prediction open loop).
        est_cov_robot, est_cov_sheet: (N, 2, 2) [m^2] covariance of the estimated positions.
        commands: (N, 4) [rad/s] the wheel speeds commanded over the step that starts there.
        measurements: (M, 7) time [s], robot (x, y, theta), sheet (x, y, theta); NaN where a
            pose was not seen.
        measurement_fates: (M, 2) int, what the estimator did with the robot's and the sheet's
            pose of each measurement: an index into :data:`MEASUREMENT_FATES`.
        lost_frames: (L,) [s] times of the frames the camera took and never delivered (its
            dropout), when the sensor reports them (the simulated cameras do).
    """

    times: FloatArray
    true_robot: FloatArray
    true_sheet: FloatArray
    est_robot: FloatArray
    est_sheet: FloatArray
    est_cov_robot: FloatArray
    est_cov_sheet: FloatArray
    commands: FloatArray
    measurements: FloatArray
    measurement_fates: Any = field(default_factory=lambda: np.zeros((0, 2), dtype=int))
    lost_frames: FloatArray = field(default_factory=lambda: np.zeros(0))


#: What became of a pose in a measurement (RunTrace.measurement_fates): not in the frame; fused;
#: refused by the estimator's gate (an outlier); taken as measured after repeated refusals;
#: dropped with its whole frame (older than a frame already fused or than the filter's history).
MEASUREMENT_FATES = ("unseen", "fused", "gated", "reacquired", "late")


@dataclass(frozen=True)
class RunResult:
    """Outcome of :func:`~mobipulator.control.executor.run_closed_loop` or ``run_open_loop``.

    Attributes:
        status: see :class:`RunStatus`.
        reason: one sentence.
        mode: "closed" or "open".
        final: the TRUE final state of the world.
        estimate: the final estimate (the plan's prediction open loop).
        goal_error: (position [m], angle [rad]) of the true sheet from its goal.
        tolerance: the scenario's (position [m], angle [rad]).
        replans: how many times the executor planned again.
        corrections: fine corrective moves made at the end.
        time_s: [s] world time the run took.
        planning_time_s: [s] wall-clock time spent planning (not in ``time_s``: the robot
            stands still while it plans).
        events: what happened, in order.
        plans: (world time the plan started, the plan) of the first plan and every replan.
        trace: the samples.
        plan_starts: the estimated state each plan of ``plans`` starts from (its planned path
            is the plan's kinematics from there).
        arrival: what the executor claims: "confirmed" (it judged the sheet within the
            tolerance by a margin covering its uncertainty), "unconfirmed" (the estimate said
            within the aim but could not get that sure), "none" (no claim: open loop, stopped,
            corrections spent).
        camera_faults: runs of camera poses that jumped and disagreed with each other.
    """

    status: RunStatus
    reason: str
    mode: str
    final: State
    estimate: State
    goal_error: tuple[float, float]
    tolerance: tuple[float, float]
    replans: int
    corrections: int
    time_s: float
    planning_time_s: float
    events: tuple[RunEvent, ...]
    plans: tuple[tuple[float, Plan], ...]
    trace: RunTrace
    plan_starts: tuple[State, ...] = ()
    arrival: str = "none"
    camera_faults: int = 0

    @property
    def reached(self) -> bool:
        return self.status is RunStatus.EXACT

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document of ``mobipulator run``."""
        return {
            "status": self.status.value,
            "reason": self.reason,
            "mode": self.mode,
            "final": _state_dict(self.final),
            "estimate": _state_dict(self.estimate),
            "goal_error": {
                "position_m": self.goal_error[0],
                "angle_rad": self.goal_error[1],
                "angle_deg": math.degrees(self.goal_error[1]),
            },
            "tolerance": {"position_m": self.tolerance[0], "angle_rad": self.tolerance[1]},
            "replans": self.replans,
            "corrections": self.corrections,
            "time_s": self.time_s,
            "planning_time_s": self.planning_time_s,
            "arrival": self.arrival,
            "camera_faults": self.camera_faults,
            "events": [e.to_dict() for e in self.events],
        }


def _state_dict(s: State) -> dict[str, list[float]]:
    return {
        "robot": [float(v) for v in se2.wrap_pose(s.T_desk_robot)],
        "sheet": [float(v) for v in se2.wrap_pose(s.T_desk_sheet)],
    }


def sheet_goal_error(state: State, goal: Any) -> tuple[float, float]:
    """(position [m], angle [rad]) of the sheet of ``state`` from the pose ``goal``."""
    dp, da = se2.distance(state.T_desk_sheet, np.asarray(goal, dtype=float))
    return float(dp), float(da)
