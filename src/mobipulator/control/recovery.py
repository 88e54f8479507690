"""The recovery move: one small move that puts an estimate breaking a constraint by a little
back inside the constraints, so the planner can be asked again.

The planner refuses a start that breaks a constraint ("the start breaks a constraint: hand 1
... fails by 2.7 mm"). In worlds that hold the sheet back or skid the feet that happens at the
start and, more often, in the middle of a plan, when the tracker refused a step ("the next step
would break hand_on_sheet_1") and the estimate is already a millimetre or two past the edge.
The moves tried, smallest first within each family:

- **straight** (as before): the hands alone along the robot's axis (the sheet slides under the
  standing robot) or the feet alone (the robot carries the sheet);
- **turn**: the hands turn the sheet about H, the centre of their axle: a hand near a side edge
  of the sheet moves off it by ``b (cos phi - cos(phi + theta))`` (``phi`` the robot's heading
  on the sheet), a hand near the front or back edge by about ``b theta``;
- **turn and slide**: a turn, then a straight hand move: H itself moves sideways on the sheet
  by ``s sin(phi + theta)``, which no straight move does (a hand at a sheet corner, broken on
  the side edge: fig5-parallel-park);
- **park**: turn, slide, turn back (the corrective phase's parallel park, a small one).

A move is taken when every hand, foot and wheel ends 2 mm on its side of the edges (the broken
hand or foot half of ``correction_room_m``), no obstacle is touched, no command of it is
refused by the safety filter at the predicted states, and the motion validator of the planner
(:class:`~mobipulator.planning.motion_check.MotionChecker`, certified between samples) accepts
its kinematic motion from the estimate in the scenario's world with the broken constraints'
margins lowered just enough to admit the start: the move never goes deeper past any edge than
the start already is, nor breaks another constraint on the way.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from mobipulator.control.correction import Move, hand_turns, paced
from mobipulator.control.drive import Drive
from mobipulator.control.options import CorrectionOptions
from mobipulator.planning.motion_check import MotionChecker
from mobipulator.robot import Robot
from mobipulator.schedule import Segment
from mobipulator.se2 import FloatArray
from mobipulator.world import World

#: [m] how far a broken constraint may be before no small move is tried (the planner's
#: refusal is then not a millimetre's slip).
MAX_BROKEN_M = 0.02
#: [m] every hand, foot and wheel ends at least this far on its side of the edges.
MIN_ROOM_M = 0.002
#: [rad] the turns of the turn, turn-and-slide and park moves.
TURNS_RAD = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5)
#: [m] the slides of the turn-and-slide and park moves.
SLIDES_M = (0.01, 0.02, 0.03)
#: Clearance columns (mobipulator.constraints.CONSTRAINTS) by the margin they include.
_MARGIN_COLUMNS = {"hands": (0, 2), "feet": (2, 4), "desk": (4, 8), "sheet": (8, 9)}


@dataclass(frozen=True)
class RecoveryMove:
    """A recovery move: its family (``kind``), its size [m] (the largest distance a wheel
    rolls, for the smallest-first order), its paced moves (wheel speeds [rad/s] the wheels
    should turn at, duration [s]) and the worst clearance [m] it starts from (negative)."""

    kind: str
    size: float
    moves: tuple[Move, ...]
    broken_m: float


def relaxed_world(world: World, now: FloatArray, slack: float = 5e-4) -> World:
    """``world`` with the margin of each broken constraint (clearances ``now`` [m], in the
    order of :data:`~mobipulator.constraints.CONSTRAINTS`) lowered by its deficit plus
    ``slack`` [m]: the world in which the start is just valid."""
    m = world.margins
    lowered = {}
    for name, (i, j) in _MARGIN_COLUMNS.items():
        worst = float(np.min(now[i:j]))
        if worst < 0:
            lowered[name] = getattr(m, name) + worst - slack
    return replace(world, margins=replace(m, **lowered)) if lowered else world


def candidate_turns(
    robot: Robot, worst: float, room: float
) -> Iterator[tuple[str, list[FloatArray]]]:
    """The wheel turns [rad] of each move tried, as (family, turns of each of its moves): the
    straight moves first (the deficit ``worst`` [m] plus ``room`` [m], then twice the room),
    then the turns, turn-and-slides and parks, smallest first (see the module docstring)."""
    c = robot.c
    for extra in (room, 2 * room):
        for kind in ("hand", "feet"):
            for sign in (1.0, -1.0):
                f = sign * (extra - worst)
                if kind == "hand":
                    yield "hand", [hand_turns(robot, f, 0.0)]
                else:
                    yield "feet", [np.array([0.0, 0.0, f / c, f / c])]
    shaped: list[tuple[float, str, list[FloatArray]]] = []
    for theta_abs in TURNS_RAD:
        for ts in (1.0, -1.0):
            theta = ts * theta_abs
            turn = hand_turns(robot, 0.0, theta)
            shaped.append((_rolled(robot, [turn]), "hand turn", [turn]))
            for slide_abs in SLIDES_M:
                for ss in (1.0, -1.0):
                    slide = hand_turns(robot, ss * slide_abs, 0.0)
                    back = hand_turns(robot, 0.0, -theta)
                    for kind, seq in (
                        ("hand turn and slide", [turn, slide]),
                        ("hand park", [turn, slide, back]),
                    ):
                        shaped.append((_rolled(robot, seq), kind, seq))
    shaped.sort(key=lambda s: s[0])
    for _, kind, seq in shaped:
        yield kind, seq


def _rolled(robot: Robot, seq: list[FloatArray]) -> float:
    """The size [m] of a move: the most any wheel rolls over it."""
    return robot.c * float(np.sum(np.abs(np.array(seq)), axis=0).max())


def find_recovery(drive: Drive, options: CorrectionOptions) -> RecoveryMove | None:
    """The smallest recovery move from the estimate (see the module docstring), or None when
    nothing is broken, the break is more than :data:`MAX_BROKEN_M`, or no move passes."""
    d = drive
    now, _, _ = d.safety.clearances(np.zeros(4), d.dt)
    worst = float(now[:9].min())  # hands, feet, wheels on the desk, the sheet on the desk
    if worst >= 0 or worst < -MAX_BROKEN_M or not np.isfinite(worst):
        return None
    room = options.correction_room_m
    contact = float(now[:4].min()) < 0
    checker = MotionChecker(relaxed_world(d.sc.world, now), d.robot)
    start = d.est.state
    for kind, turns_list in candidate_turns(d.robot, worst, room):
        moves = [paced(t, options.correction_speed, options.min_move_s, d.dt) for t in turns_list]
        x = d.est.x
        refused = False
        for u, duration in moves:
            w = d.command(u)
            if d.safety.forbidden(w, duration, start=x) is not None:
                refused = True
                break
            x = d.safety.predict(w, duration, x)
        if refused:
            continue
        after, _, _ = d.safety.clearances(np.zeros(4), d.dt, start=x)
        if float(after[:9].min()) < MIN_ROOM_M or float(after[9:].min()) < 0:
            continue
        if contact and kind in ("hand", "feet") and float(after[:4].min()) < 0.5 * room:
            continue
        segments = tuple(Segment(u, duration, "recovery") for u, duration in moves)
        if not checker.check_one(start.T_desk_robot, start.T_sheet_robot, segments):
            continue
        return RecoveryMove(kind, _rolled(d.robot, turns_list), tuple(moves), worst)
    return None
