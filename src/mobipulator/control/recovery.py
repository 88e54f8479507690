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
- **park**: turn, slide, turn back (the corrective phase's parallel park, a small one);
- **hand walk** (last): a pivot about one hand, then about the other. A hand pinned at a
  sheet corner by two edges goes deeper past one of them first in every move above; held still
  while the robot turns about it, then swung about the other hand, it leaves both
  (fig5-parallel-park in the unknown worlds).

A move is taken when every hand, foot and wheel ends 2 mm on its side of the edges (the broken
hand or foot half of ``correction_room_m``), no obstacle is touched, no command of it is
refused by the safety filter at the predicted states, and the motion validator of the planner
(:class:`~mobipulator.planning.motion_check.MotionChecker`, certified between samples) accepts
its kinematic motion from the estimate in the scenario's world with the broken constraints'
margins lowered just enough to admit the start: the move never goes deeper past any edge than
the start already is, nor breaks another constraint on the way. With ``need`` (before a
replan at a corner, :meth:`~mobipulator.control.replanning.Replanner.reposition`) the same
search gives every wheel that room instead. :func:`follow` makes the move as certified.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from mobipulator import se2
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.control.correction import Move, hand_turns, paced
from mobipulator.control.drive import Drive
from mobipulator.control.estimator import predict_mean
from mobipulator.control.options import CorrectionOptions
from mobipulator.planning.motion_check import MotionChecker
from mobipulator.robot import Robot
from mobipulator.schedule import Segment
from mobipulator.se2 import FloatArray
from mobipulator.world import World

#: [m] how far a broken constraint may be before no small move is tried (the planner's
#: refusal is then not a millimetre's slip).
MAX_BROKEN_M = 0.04
#: [m] every hand, foot and wheel ends at least this far on its side of the edges.
MIN_ROOM_M = 0.002
#: [rad] the turns of the turn, turn-and-slide and park moves.
TURNS_RAD = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5)
#: The family name of the hand walks.
WALK = "hand walk"
#: [rad] the pivots of the hand walks (a sheet that lags the hands turns by less than them).
WALK_TURNS_RAD = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)
#: [m] the slides of the turn-and-slide and park moves.
SLIDES_M = (0.01, 0.02, 0.03)
#: [m] what the one-step end of :func:`_ends_with_room` may fall short of the room by and
#: still be checked in full.
_PREFILTER_SLACK_M = 0.001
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
    yield from walks(robot)


def pivot_turns(robot: Robot, hand: int, angle: float) -> FloatArray:
    """Wheel turns [rad] that turn the robot by ``angle`` [rad] relative to the sheet about
    hand ``hand`` (1 or 2), which stays still on the sheet; the other hand alone turns
    (:func:`~mobipulator.planning.primitives.single_hand_pivot`)."""
    turns = np.zeros(4)
    k = 2.0 * robot.b / robot.c
    if hand == 1:
        turns[1] = angle * k
    else:
        turns[0] = -angle * k
    return turns


def walks(robot: Robot) -> Iterator[tuple[str, list[FloatArray]]]:
    """The hand walks, smallest first: a pivot about one hand (it stays where it is on the
    sheet), then one about the other. A hand pinned at a sheet corner by two edges is held
    still while the robot turns about it, then swung off both edges about the other hand."""
    out: list[tuple[float, list[FloatArray]]] = []
    for first in (1, 2):
        for a in WALK_TURNS_RAD:
            for sa in (1.0, -1.0):
                one = pivot_turns(robot, first, sa * a)
                out.append((_rolled(robot, [one]), [one]))
                for b in WALK_TURNS_RAD:
                    for sb in (1.0, -1.0):
                        seq = [one, pivot_turns(robot, 3 - first, sb * b)]
                        out.append((_rolled(robot, seq), seq))
    out.sort(key=lambda s: s[0])
    for _, seq in out:
        yield WALK, seq


def _rolled(robot: Robot, seq: list[FloatArray]) -> float:
    """The size [m] of a move: the most any wheel rolls over it."""
    return robot.c * float(np.sum(np.abs(np.array(seq)), axis=0).max())


def follow(drive: Drive, move: RecoveryMove, slack: float = 5e-4) -> str | None:
    """Make ``move`` as it was certified: its wheel speeds through the estimated servo errors
    (:meth:`~mobipulator.control.drive.Drive.command`), without the tracking feedback, every
    step checked by the safety filter against the estimate of that moment. A step may take a
    broken constraint at most ``slack`` [m] deeper than the move started from (the bound the
    motion validator certified it under: the tracker's own check refuses any step deeper,
    and its feedback on a sheet that lags the hands nudges the pinned hand by a fraction of a
    millimetre at the first step); the reason when a step is refused, else None."""
    d = drive
    begin, _, _ = d.safety.clearances(np.zeros(4), d.dt)
    broken = begin < 0
    for u, duration in move.moves:
        for _ in range(max(1, round(duration / d.dt))):
            w = d.command(u)
            now, ahead, margin = d.safety.clearances(w, d.dt)
            bad = (ahead < margin) & (ahead < now - 1e-9)  # the safety filter's rule
            bad &= ~(broken & (ahead >= begin - slack))
            if bad.any():
                i = int(np.argmin(np.where(bad, ahead, np.inf)))
                return f"the recovery's next step would break {CONSTRAINTS[i].name}"
            d.tick(w)
    return None


def _ends_with_room(drive: Drive, candidates: list[list[Move]], least: float) -> list[bool]:
    """Whether each candidate may end with ``least`` [m] of room everywhere: its end
    predicted from the estimate in one step per move (the steps of the safety filter's
    prediction give the same end to rounding under constant wheel speeds), all clearances in
    one batch, with 1 mm to spare. A cheap first pass: most candidates of a hand pinned at a
    corner end short of the room, and the full check (every control step of every move) is
    then made only for the others."""
    d = drive
    ends = []
    for moves in candidates:
        x = d.est.x
        for u, duration in moves:
            x = predict_mean(d.robot, x, d.servo.target(d.command(u)), duration)
        ends.append(x[:6])
    X = np.array(ends).reshape(-1, 6)
    T = X[:, 0:3]
    S = se2.compose(se2.inverse(X[:, 3:6]), T)
    M = clearance_matrix(d.sc.world, d.robot, T, S)
    ok = (M[:, :9].min(axis=1) >= least - _PREFILTER_SLACK_M) & (
        M[:, 9:].min(axis=1) >= -_PREFILTER_SLACK_M
    )
    return [bool(v) for v in ok]


def find_recovery(
    drive: Drive, options: CorrectionOptions, need: float = 0.0
) -> RecoveryMove | None:
    """The smallest recovery move from the estimate (see the module docstring), or None when
    nothing is short of ``need`` [m] (0: nothing is broken), the break is more than
    :data:`MAX_BROKEN_M`, or no move passes. With ``need`` > 0 the move gives every hand,
    foot and wheel ``need`` of room (a hand pinned at a sheet corner before a replan)."""
    d = drive
    now, _, _ = d.safety.clearances(np.zeros(4), d.dt)
    worst = float(now[:9].min())  # hands, feet, wheels on the desk, the sheet on the desk
    if worst >= need or worst < -MAX_BROKEN_M or not np.isfinite(worst):
        return None
    room = options.correction_room_m
    least = max(MIN_ROOM_M, need)
    contact = float(now[:4].min()) < 0
    checker = MotionChecker(relaxed_world(d.sc.world, now), d.robot)
    start = d.est.state
    tried = list(candidate_turns(d.robot, worst - need, room))
    paced_moves = [
        [paced(t, options.correction_speed, options.min_move_s, d.dt) for t in turns_list]
        for _, turns_list in tried
    ]
    hopeful = _ends_with_room(d, paced_moves, least)
    for (kind, turns_list), moves, hope in zip(tried, paced_moves, hopeful, strict=True):
        if not hope:
            continue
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
        if float(after[:9].min()) < least or float(after[9:].min()) < 0:
            continue
        if contact and kind in ("hand", "feet") and float(after[:4].min()) < 0.5 * room:
            continue
        segments = tuple(Segment(u, duration, "recovery") for u, duration in moves)
        if not checker.check_one(start.T_desk_robot, start.T_sheet_robot, segments):
            continue
        return RecoveryMove(kind, _rolled(d.robot, turns_list), tuple(moves), worst)
    return None
