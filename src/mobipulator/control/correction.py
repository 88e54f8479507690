"""The closed loop's corrector: the fine corrective moves at the end of a plan.

:class:`Corrector` stands still, compares the estimated sheet with its goal and, until the
:class:`~mobipulator.control.arrival.ArrivalJudge` gives its verdict, makes small moves: by the
hands alone (the feet stand still; a sideways error takes a parallel park of the sheet under
the robot), checked safe by the safety filter and, with ``slip_check``, reliable in the nominal
friction model; else one four-wheel move from the inverse kinematics (KINEMATICS.md §8: the
least-norm solution for the remaining sheet error plus the null-space slide that keeps the
hands and feet furthest from their limits). An error beyond ``correction_radius_m`` /
``correction_angle_rad`` is handed back to be planned for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobipulator.control.arrival import ArrivalJudge, Verdict, finish_tolerance
from mobipulator.control.drive import Drive
from mobipulator.control.estimator import SHEET
from mobipulator.control.options import ExecutorOptions
from mobipulator.control.tracker import Tracker
from mobipulator.kinematics import (
    NULL_SPACE,
    r_RP_of,
    sheet_twist_request,
    wheel_speeds_for_sheet_velocity,
)
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray, wrap_angle

#: The share of the position error at H that may be sideways for a hand move without a park
#: (forward and turn only) to be tried: it leaves the sideways part as it is.
SIDE_SHARE = 0.5

#: A move: wheel speeds [rad/s] held for a duration [s].
Move = tuple[FloatArray, float]


def hand_turns(robot: Robot, forward: float, turn: float) -> FloatArray:
    """Wheel turns [rad] of a move by the hands alone (feet still): the sheet moves by
    ``forward`` [m] along the robot's axis and turns by ``turn`` [rad] about H, the centre
    of the hands' axle (the only sheet motions the hands make: nothing sideways at H)."""
    c, k = robot.c, robot.c / (2 * robot.b)
    total, diff = -2.0 * forward / c, -turn / k  # w1 + w2, w2 - w1
    return np.array([(total - diff) / 2, (total + diff) / 2, 0.0, 0.0])


def paced(turns: FloatArray, speed: float, min_move_s: float, dt: float) -> Move:
    """The wheel speeds [rad/s] (what the wheels should turn at, not a command) and the
    duration that turn the wheels by ``turns`` [rad] at no more than ``speed`` [rad/s], in
    whole control steps ``dt`` [s] of at least ``min_move_s`` [s]."""
    peak = float(np.abs(turns).max())
    duration = max(peak / speed, min_move_s)
    duration = math.ceil(duration / dt - 1e-9) * dt
    return turns / duration, duration


#: [m/rad] how the share of a four-wheel move is weighed: an angle counts as a 0.1 m lever.
_WEIGHT = np.array([1.0, 1.0, 0.1])


@dataclass
class _Phase:
    """What one corrective phase carries from move to move: the last move's kind and the
    error before it (in tolerances), the last four-wheel move's error before it and what it
    asked for, the gain of the next four-wheel move, the judge's waits so far and whether
    the last look asked for more frames."""

    last: tuple[str, float] | None = None
    asked: tuple[FloatArray, FloatArray] | None = None
    gain: float = 1.0
    waits: int = 0
    wait: bool = False


class Corrector:
    """The corrective phase of one run (see the module docstring); ``corrections`` counts the
    moves made."""

    def __init__(
        self,
        drive: Drive,
        tracker: Tracker,
        judge: ArrivalJudge,
        scenario: Scenario,
        options: ExecutorOptions,
    ) -> None:
        self.drive, self.tracker, self.judge = drive, tracker, judge
        self.sc = scenario
        self.o = options.corrector
        self.settle_s = options.settle_s
        self.tolerance = finish_tolerance(scenario, options.finish)
        self.corrections = 0
        self.cuts = 0
        self.hands_slip = False

    def paced(self, turns: FloatArray) -> Move:
        """:func:`paced` at ``correction_speed``, ``min_move_s``."""
        return paced(turns, self.o.correction_speed, self.o.min_move_s, self.drive.dt)

    def correct(self) -> str | None:
        """The fine corrective phase; the reason to replan, or None when it is over: look at
        the still sheet (:meth:`look`), learn from the last move (:meth:`learn_share`,
        :meth:`note_hand_miss`), let the judge decide inside the finish tolerance, hand an
        error too large back, else choose a move (:meth:`choose`) and make it (:meth:`make`),
        at most ``max_corrections`` times, not counting up to as many moves cut short."""
        o = self.o
        tol_p, tol_a = self.tolerance
        phase = _Phase()
        while True:
            delta, ep, ea = self.look(phase)
            now = self.drive.physics.time
            size = ep / tol_p + ea / tol_a
            self.learn_share(phase, delta)
            self.note_hand_miss(phase, size, now)
            if ep <= tol_p and ea <= tol_a:
                if self.judge.judge(ep, ea, phase.waits) is Verdict.WAIT:
                    phase.waits += 1
                    phase.wait = True  # stand still for more frames, keeping those seen
                    continue
                return None
            if ep > o.correction_radius_m or ea > o.correction_angle_rad:
                return (
                    f"the sheet is {ep * 1000:.1f} mm, {math.degrees(ea):.1f} deg from its goal: "
                    "too far for a corrective move"
                )
            if self.corrections - min(self.cuts, o.max_corrections) >= o.max_corrections:
                self.drive.rec.event(
                    now,
                    "corrections-spent",
                    f"{o.max_corrections} corrective moves made",
                    position_m=ep,
                    angle_rad=ea,
                )
                return None
            chosen = self.choose(phase, delta)
            if chosen is None:
                return "no corrective move is safe at the estimate"
            moves, kind = chosen
            phase.last = (kind, size)
            if self.make(moves, kind, ep, ea, now) is not None:
                # Cut midway (a tube exit, the safety filter at the estimate): the sheet is
                # left where no move meant it, so a fresh look and another move follow, not
                # the end of the phase (fig7-sweep, unknown world 119: the tenth move, cut
                # after the first turn of a park, left the sheet 8.7 mm / 9.2 deg off).
                self.cuts += 1

    def look(self, phase: _Phase) -> tuple[FloatArray, float, float]:
        """Stand still until the estimate can judge the sheet; its error to the goal (as
        :meth:`~mobipulator.control.drive.Drive.estimated_error`). The judge starts a new
        count of still poses unless the last look asked it to wait for more."""
        d = self.drive
        if not phase.wait:
            self.judge.stood_still()
        phase.wait = False
        # After a four-wheel move the estimate's covariance is inflated on purpose (the
        # skid), so it moves as the frames come in whether the sheet does or not: no
        # waiting for it to stand still then (fig5-parallel-park, friction seed 29 of
        # test_replans: 5.2 mm instead of 0.58 mm with the waits).
        still = phase.last is None or phase.last[0] != "four-wheel"
        self.settle(still)
        while d.lost_reported:
            # No pose fused lately: the estimate cannot judge the end; wait for the camera
            # (the uncertainty bound or the world-time limit ends a wait that lasts).
            self.settle(still)
        return d.estimated_error()

    def learn_share(self, phase: _Phase, delta: FloatArray) -> None:
        """After a four-wheel move: the share of it the sheet made (the feet skid), from the
        error ``delta`` now; the next one asks for that much more, up to
        ``correction_gain_max`` times the error (``phase.gain``)."""
        if phase.asked is None:
            return
        before, req = phase.asked
        got = (before - delta) * _WEIGHT
        want = req * _WEIGHT
        share = float(got @ want) / max(float(want @ want), 1e-18)
        gmax = self.o.correction_gain_max
        phase.gain = min(max(1.0 / max(share, 1.0 / gmax), 1.0), gmax)
        phase.asked = None

    def note_hand_miss(self, phase: _Phase, size: float, now: float) -> None:
        """A hand move that left more than half its error (``size``, in tolerances) without
        the slip check: the hands slipped (they cannot turn the sheet when its friction's
        moment about H is too large), so four wheels for the rest of the run. With the slip
        check the friction model has already dropped the sequences that slip; a miss there is
        the servos' or the camera's, and the feedback takes it."""
        last = phase.last
        missed = last is not None and last[0] == "hands" and size > 0.5 * last[1]
        if missed and not self.o.slip_check:
            self.hands_slip = True
            self.drive.rec.event(now, "hands-slipped", "a hand move missed: four-wheel moves now")

    def choose(self, phase: _Phase, delta: FloatArray) -> tuple[list[Move], str] | None:
        """The next move for the error ``delta``: hand moves when allowed and safe, else one
        four-wheel move asking ``phase.gain`` times the error (the plain error when that is
        not safe); with its kind, "hands" or "four-wheel". None when no move is safe."""
        o = self.o
        hands = o.correction_moves == "hands" and not self.hands_slip
        moves = self.hand_moves(delta) if hands else None
        if moves is not None:
            return moves, "hands"
        move = self.corrective_move(phase.gain * delta)
        if move is None and phase.gain > 1.0:
            phase.gain = 1.0
            move = self.corrective_move(delta)
        if move is None:
            return None
        phase.asked = (delta.copy(), phase.gain * delta)
        return [move], "four-wheel"

    def make(self, moves: list[Move], kind: str, ep: float, ea: float, now: float) -> str | None:
        """Make the chosen move (counted, its event at ``now`` with the error ``ep`` [m],
        ``ea`` [rad] it is to remove): hand moves followed with the tracking feedback, a
        four-wheel move streamed while the safety filter allows it, then the estimate's
        poses widened by the error it was to remove (``skid_std_fraction``). Why the move
        was cut short, or None when it was made in full."""
        d, o = self.drive, self.o
        tol_p, tol_a = self.tolerance
        self.corrections += 1
        d.rec.event(
            now,
            "correction",
            f"corrective move {self.corrections} ({kind})",
            position_m=ep,
            angle_rad=ea,
            duration_s=sum(dur for _, dur in moves),
            moves=len(moves),
        )
        cut: str | None = None
        if kind == "hands":
            cut = self.tracker.follow_moves(moves)
        else:
            for w, duration in moves:
                for _ in range(round(duration / d.dt)):
                    cut = d.safety.forbidden(w, d.dt)
                    if cut is not None:
                        break
                    d.tick(w)
        if kind == "four-wheel" and o.skid_std_fraction > 0:
            # A four-wheel move may have skidded by as much as it was meant to move: let
            # the camera, not the prediction, say where the sheet went.
            # At most a quarter of the uncertainty bound, which stops the run.
            k = o.skid_std_fraction
            so = d.o.safety
            d.est.inflate(
                min(k * max(ep, tol_p), 0.25 * so.uncertainty_bound_m),
                min(k * max(ea, tol_a), 0.25 * so.uncertainty_bound_rad),
            )
        return cut

    def settle(self, still: bool = True) -> None:
        """Stand still for a settle, then (``still``) up to ``still_waits`` times
        ``still_wait_s`` more while the estimated sheet still moves: a sheet that lagged the
        hands catches up after they stop, and the camera shows it late, so a move chosen at
        the end of a fixed settle was chosen on an estimate millimetres from the truth
        (a4-carry, unknown world seed 200: 1.8 mm estimated, 7.0 mm true)."""
        d, o = self.drive, self.o
        d.stand_still(self.settle_s)
        if not still:
            return
        tol_p, tol_a = self.tolerance
        for _ in range(o.still_waits):
            # Not less than one frame's noise: the camera alone moves the estimate by less.
            noise_p, noise_a = d.est.last_noise
            still_p = max(3e-4, o.still_share * tol_p, noise_p)
            still_a = max(o.still_share * tol_a, noise_a)
            before = d.est.x[SHEET].copy()
            d.stand_still(o.still_wait_s)
            moved = d.est.x[SHEET] - before
            if (
                math.hypot(moved[0], moved[1]) < still_p
                and abs(float(wrap_angle(moved[2]))) < still_a
            ):
                break

    def timed(self, turns: FloatArray) -> Move:
        """The command and duration that turn the wheels by ``turns`` [rad] at no more than
        ``correction_speed``, in whole control steps of at least ``min_move_s``."""
        u, duration = self.paced(turns)
        return self.drive.command(u), duration

    def corrective_move(self, delta: FloatArray) -> Move | None:
        """Wheel speeds and duration of the safest small four-wheel move that removes ``delta``."""
        d = self.drive
        e = d.est.state
        r_RP = r_RP_of(e.T_sheet_robot)
        base = wheel_speeds_for_sheet_velocity(d.robot, e.T_desk_robot, r_RP, delta)
        c = d.robot.c
        best: tuple[float, FloatArray, float] | None = None
        for slide in (0.0, 0.005, -0.005, 0.01, -0.01, 0.02, -0.02):
            turns = base + (slide / c) * NULL_SPACE  # [rad] each wheel turns over the move
            if float(np.abs(turns).max()) <= 0:
                continue
            w, duration = self.timed(turns)
            if d.safety.forbidden(w, duration) is not None:
                continue
            _, ahead, _ = d.safety.clearances(w, duration)
            score = float(ahead[:4].min())  # room of hands and feet on the sheet
            if self.o.correction_moves == "hands" and score >= self.o.correction_room_m:
                # The smallest slide that leaves room: a slide of the robot over the sheet
                # drags the sheet when a foot skids, so the move is no longer than it must be.
                return w, duration
            if best is None or score > best[0] + 1e-4:
                best = (score, w, duration)
        return None if best is None else (best[1], best[2])

    def safe_sequence(self, moves: list[Move], room: float) -> bool:
        """No move of the sequence is refused at the state predicted from the estimate, and
        the hands keep ``room`` [m] inside the sheet and the feet outside it (a foot near the
        sheet's edge pins the sheet where the hands must turn it)."""
        safety = self.drive.safety
        x = self.drive.est.x
        for w, duration in moves:
            if safety.forbidden(w, duration, start=x) is not None:
                return False
            _, ahead, _ = safety.clearances(w, duration, start=x)
            if float(ahead[:4].min()) < room:
                return False
            x = safety.predict(w, duration, x)
        return True

    def hand_candidates(self, delta: FloatArray) -> list[list[FloatArray]]:
        """Sequences of wheel turns [rad] of hand-only moves that remove ``delta``, best first.

        In robot axes at H the error is (forward, sideways, turn). Forward and turn take one
        hand move. Sideways takes a parallel park of the sheet under the standing robot: turn it
        by ``theta`` about H, slide it by ``s`` along the robot's axis, turn it back: every point
        moves by ``(s cos theta, -s sin theta)``; the last move also takes forward and turn."""
        robot = self.drive.robot
        e = self.drive.est.state
        xi = sheet_twist_request(e.T_desk_robot, r_RP_of(e.T_sheet_robot), delta)
        forward, turn = float(xi[0]), float(xi[2])
        side = float(xi[1] + robot.a * xi[2])
        tol_p, _ = self.tolerance
        candidates: list[list[FloatArray]] = []
        if abs(side) <= self.o.hand_side_tolerance * tol_p:
            candidates.append([hand_turns(robot, forward, turn)])
        else:
            # Parks of turns up to hand_max_turn_rad and slides up to hand_max_slide_m, those
            # that leave the least sideways error first, the gentlest turn among equals (a
            # partial park: the next move does the rest); then no park (forward and turn).
            smax = self.o.hand_max_slide_m
            parks: list[tuple[float, float, float]] = []
            for mag in (0.05, 0.1, 0.15, 0.2, 0.3):
                theta_abs = min(mag, self.o.hand_max_turn_rad)
                for sign in (1.0, -1.0):
                    theta = sign * theta_abs
                    full = -side / math.sin(theta)
                    top = math.copysign(min(abs(full), smax), full)
                    for frac in (1.0, 0.5, 0.25):
                        slide = frac * top
                        left = abs(side + slide * math.sin(theta))
                        parks.append((round(left / 2e-4), theta, slide))
            parks.sort(key=lambda p: (p[0], abs(p[1]), abs(p[2])))
            seen: set[tuple[float, float]] = set()
            for _, theta, slide in parks:
                key = (round(theta, 6), round(slide, 6))
                if key in seen:
                    continue
                seen.add(key)
                candidates.append(
                    [
                        hand_turns(robot, 0.0, theta),
                        hand_turns(robot, slide, 0.0),
                        hand_turns(robot, 0.0, -theta),
                        hand_turns(robot, forward - slide * math.cos(theta), turn),
                    ]
                )
            if abs(side) <= SIDE_SHARE * math.hypot(forward, side):
                # No park: forward and turn alone, unless the error is mostly sideways, which
                # they leave as it is (a5-edge, unknown world 216: ten such moves at the desk's
                # edge, where no park was safe, took the sheet from 5.6 mm to 6.9 mm; a
                # four-wheel move can move it sideways).
                candidates.append([hand_turns(robot, forward, turn)])
        return [[t for t in c if float(np.abs(t).max()) > 1e-9] for c in candidates]

    def hand_moves(self, delta: FloatArray) -> list[Move] | None:
        """Moves by the hands alone (the feet stand still, so nothing skids) that remove
        ``delta`` as (wheel speeds, duration), or None when none is safe (and, with
        ``slip_check``, reliable in the nominal friction model).

        Safe: no move of the sequence is refused at the state predicted from the estimate,
        and the hands keep ``correction_room_m`` inside the sheet and the feet outside it
        (when no candidate does, a single move may keep half of it: not a park).
        Reliable: in each friction world of :class:`~mobipulator.control.slip.SlipPredictor`
        the sheet ends within ``slip_tolerance`` of the finish tolerance of where the ideal
        kinematics puts it (a hand turn can slip, e.g. with a foot on the sheet's edge)."""
        d = self.drive
        tol_p, tol_a = self.tolerance
        k = self.o.slip_tolerance
        unsafe = 0
        candidates = [c for c in self.hand_candidates(delta) if c]
        # Single moves without the room are tried again with half of it (never deeper than
        # the safety filter allows) before a four-wheel move, which skids: a foot 9 mm off the
        # sheet's edge left a4-long-desk (unknown world 113) to ten four-wheel moves, 3.1 mm off.
        # Not a park: its first turn, made alone when the rest is cut (a tube exit, the safety
        # filter), leaves the sheet turned (a5-edge, unknown world 116 harsh: a half-room
        # park cut after its first turn, 0.56 mm / 0.95 deg -> 3.4 mm / 4.1 deg).
        tries = [(c, self.o.correction_room_m) for c in candidates]
        while tries:
            turns_list, room = tries.pop(0)
            moves = [self.paced(t) for t in turns_list]
            commands = [(d.command(u), dur) for u, dur in moves]
            if not self.safe_sequence(commands, room):
                if room == self.o.correction_room_m:
                    unsafe += 1
                    if len(turns_list) == 1:
                        tries.append((turns_list, 0.5 * room))
                continue
            if d.slip is not None and self.o.slip_check:
                mp, ma = d.slip.miss(d.est.state, moves)
                if mp > k * tol_p or ma > k * tol_a:
                    d.rec.event(
                        d.physics.time,
                        "slip-predicted",
                        "a hand sequence would slip in the friction model: not used",
                        position_m=mp,
                        angle_rad=ma,
                    )
                    continue
            return moves
        d.rec.event(
            d.physics.time,
            "no-hand-move",
            f"no hand sequence is safe and reliable ({unsafe} unsafe)",
        )
        return None
