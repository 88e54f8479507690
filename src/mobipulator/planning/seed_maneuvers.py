"""The seed policy's Control Switch Mode: choose and check a parallel park or a sweep.

The paper (Section IV-B) gives the two maneuvers as pseudo code with an iteration count "n"
proportional to the shift wanted. Here the count becomes the pivot angle, and the centring distances
of steps 4 and 8 are chosen too: a small set of candidates is generated, each candidate's end state
is computed with the exact model, and the candidates that leave every trigger well clear come
first (shortest first), then those that clear them, then those that at least improve the most
deeply fired trigger. The first candidate that
the exact simulator runs without a violation is used.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mobipulator import kinematics, maneuvers, se2
from mobipulator.constraints import Trigger, switch_triggers
from mobipulator.robot import Robot
from mobipulator.schedule import Segment
from mobipulator.state import State
from mobipulator.world import World

#: Pivot angles [rad] tried for the parallel park (the paper's "n iterations").
PARK_ANGLES = (0.05, 0.1, 0.15, 0.2, 0.3, 0.45, 0.6)
#: Centring distances [m] tried after the first phase (the paper's step 4).
CENTRE_DISTANCES = (0.0, 0.01, -0.01, 0.02, -0.02, 0.04, -0.04)
#: Fractions of the robot-to-sheet misalignment a sweep takes out, and extra fixed angles [rad].
SWEEP_FRACTIONS = (1.0, 0.75, 0.5, 0.25)
SWEEP_ANGLES = (0.1, 0.2, 0.35, 0.5)


@dataclass(frozen=True)
class Candidate:
    """A maneuver with its parameters and its predicted end state.

    Attributes:
        kind: "parallel_park" or "sweep".
        segments: the schedule.
        end: predicted state at the end (exact model).
        trigger_clearance: smallest trigger clearance at the end [m] (> 0: no trigger fires).
        description: parameters, for the report.
        misalignment: |angle| [rad] between the robot and the sheet's nearest axis at the end
            (what a sweep is for: the paper sweeps "while thetaP != thetaR").
    """

    kind: str
    segments: tuple[Segment, ...]
    end: State
    trigger_clearance: float
    description: str
    misalignment: float = 0.0

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.segments))


def run_segments(robot: Robot, state: State, segments: tuple[Segment, ...]) -> State:
    """State after the segments, with the exact model."""
    return State(*kinematics.run_segments(robot, state.T_desk_robot, state.T_sheet_robot, segments))


def min_trigger_clearance(
    world: World, robot: Robot, T_sheet_robot: np.ndarray, thr: float
) -> float:
    """Smallest clearance of all triggers at a shape [m]; <= 0 means one fires."""
    every = switch_triggers(world, robot, T_sheet_robot, thr, fired_only=False)
    return float(min(t.clearance for t in every))


def misalignment(T_sheet_robot: np.ndarray) -> float:
    """The robot's heading on the sheet relative to the nearest sheet axis, in [-pi/4, pi/4]."""
    th = float(se2.wrap_angle(T_sheet_robot[2]))
    return th - round(th / (math.pi / 2)) * (math.pi / 2)


def parallel_park_candidates(
    world: World,
    robot: Robot,
    state: State,
    slow: float,
    fast: float,
    thr: float,
    budget_left: Callable[[], bool] = lambda: True,
) -> list[Candidate]:
    """Parallel parks (KINEMATICS.md §6) in both directions, pivots slow, centring fast.

    Generation stops early (fewer candidates) when ``budget_left`` turns False.
    """
    out: list[Candidate] = []
    for phi in PARK_ANGLES:
        T = phi * 2 * robot.b / (robot.c * slow)
        for sign in (1.0, -1.0):
            for d in CENTRE_DISTANCES:
                if not budget_left():
                    return out
                segs = maneuvers.parallel_park(robot, sign * slow, T, d=d, centre_speed=fast)
                end = run_segments(robot, state, segs)
                tc = min_trigger_clearance(world, robot, end.T_sheet_robot, thr)
                desc = f"pivot {math.degrees(sign * phi):+.1f} deg, centre {d * 1000:+.0f} mm"
                out.append(Candidate("parallel_park", segs, end, tc, desc))
    return out


def sweep_candidates(
    world: World,
    robot: Robot,
    state: State,
    slow: float,
    fast: float,
    thr: float,
    budget_left: Callable[[], bool] = lambda: True,
) -> list[Candidate]:
    """Sweeps (KINEMATICS.md §6) that turn the robot towards the sheet's nearest axis.

    The sweep turns the robot relative to the sheet by ``-psi`` ((w,0,0,0) then (0,0,w,0)), or by
    ``+psi`` mirrored; the misalignment is the shape's heading modulo 90 degrees. Generation
    stops early when ``budget_left`` turns False.
    """
    rel = misalignment(state.T_sheet_robot)
    angles = {abs(rel) * f for f in SWEEP_FRACTIONS if abs(rel) * f > 1e-3}
    out: list[Candidate] = []
    for psi in sorted(angles | set(SWEEP_ANGLES)):
        T1 = psi * 2 * robot.b / (robot.c * slow)
        for mirrored in (False, True):
            for d in CENTRE_DISTANCES:
                if not budget_left():
                    return out
                segs = maneuvers.sweep(robot, slow, T1, d=d, centre_speed=fast, mirrored=mirrored)
                end = run_segments(robot, state, segs)
                tc = min_trigger_clearance(world, robot, end.T_sheet_robot, thr)
                turn = psi if mirrored else -psi
                desc = f"robot turned {math.degrees(turn):+.1f} deg, centre {d * 1000:+.0f} mm"
                mis = abs(misalignment(end.T_sheet_robot))
                out.append(Candidate("sweep", segs, end, tc, desc, mis))
    return out


def choose(
    candidates: list[Candidate],
    current_clearance: float,
    room: float,
    is_valid: Callable[[tuple[Segment, ...]], bool],
    budget_left: Callable[[], bool],
) -> Candidate | None:
    """The first valid candidate in order of preference, or None.

    Preference: those that leave every trigger at least ``room`` [m] from firing, best aligned
    (sweeps) and then shortest first; then those that clear every trigger, with the most room
    first; then those that improve the smallest trigger clearance, best first. ``is_valid``
    runs the exact constraint check; ``budget_left`` stops the search when the planner's time is
    up.
    """
    roomy = sorted(
        (c for c in candidates if c.trigger_clearance >= room),
        key=lambda c: (round(c.misalignment, 6), c.duration),
    )
    clearing = sorted(
        (c for c in candidates if 0 < c.trigger_clearance < room),
        key=lambda c: -c.trigger_clearance,
    )
    improving = sorted(
        (c for c in candidates if current_clearance < c.trigger_clearance <= 0),
        key=lambda c: -c.trigger_clearance,
    )
    for c in roomy + clearing + improving:
        if not budget_left():
            return None
        if is_valid(c.segments):
            return c
    return None


def maneuver_for(trigger: Trigger) -> str:
    """The paper's answer to a trigger: Fig. 3 -> parallel park, Fig. 6 -> sweep."""
    return "parallel_park" if trigger.kind == "hand_at_corner" else "sweep"
