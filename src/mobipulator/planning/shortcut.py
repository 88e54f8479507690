"""Plan shortcuts: replace runs of segments by one or two exact segments (a planner pass).

The robot is two unicycles (:mod:`mobipulator.planning.primitives`): the feet (wheels 3, 4) drive
the rear-axle midpoint ``Q = T_desk_robot * (-a, 0, 0)`` over the desk, the hands (wheels 1, 2)
drive the front-axle midpoint ``H = T_sheet_robot * (+a, 0, 0)`` over the sheet, and each pair of
wheels drives its unicycle alone. A constant-wheel-speed segment therefore moves ``Q`` along one
arc (of any radius, a turn in place and a straight line included) and ``H`` along another, over
the same time. Two arcs -- a *biarc* -- join any two unicycle poses: with the first arc's turn
``phi1`` chosen, the second's is what remains of the heading change, and the arcs' lengths solve
a 2 x 2 linear system (the chords of arcs of signed length ``l`` and turn ``phi`` are
``l sinc(phi / 2)`` along the mean heading). So any two states of a plan are joined by two
segments: segment ``k`` runs the feet's ``k``-th arc and the hands' ``k``-th arc together, and
its duration is set by the wheel that turns the most.

:func:`shortcut` walks a plan's states and, from each, replaces the longest run of segments it can
by such a junction (concurrent arcs; or the hands' biarc then the feet's, or the other way round:
a regrasp and a carry) when the junction is cheaper under the cost weights (duration, switches,
reversals, rotation, together time, counted with the neighbouring segments) and the certified
motion validator accepts it. Consecutive segments of the same wheel speeds and mode are merged
first (exact: a constant twist). The junction ends on the replaced run's end state to 1e-9, so the
rest of the plan runs as before. Work is counted in candidate motions checked, so that a run's
result depends on the plan and the limit, not on the machine (a deadline of the planning clock,
:func:`~mobipulator.planning.budget.now`, is a guard only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mobipulator import se2
from mobipulator.kinematics import segment_states
from mobipulator.planning.budget import now
from mobipulator.planning.metrics import CostWeights, cost_of
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.robot import Robot
from mobipulator.schedule import MAX_SEGMENT_DURATION, Segment
from mobipulator.se2 import FloatArray

#: Labels of the junction segments by what moves: the hands only, the feet only, or both.
LABELS = {
    (True, False): "regrasp (shortcut)",
    (False, True): "carry (shortcut)",
    (True, True): "sheet move (shortcut)",
}
#: First-arc turns [rad] tried per biarc (besides 0, the whole turn and half of it).
_TURNS = np.linspace(-math.pi, math.pi, 17)[1:-1]
#: Biarcs kept per unicycle (the cheapest by wheel travel), combined pairwise.
_KEEP = 3
#: Junctions checked per run (the cheapest).
_CHECKED = 4
#: How far the junction may end from the state it replaces (position [m], angle [rad]).
_EXACT = 1e-9


@dataclass(frozen=True)
class ShortcutResult:
    """What :func:`shortcut` made: the segments, the motions checked, the runs replaced, the
    cost before and after (the weights' seconds-equivalent)."""

    segments: tuple[Segment, ...]
    checks: int
    replaced: int
    cost_before: float
    cost_after: float


def _sinc(x: float) -> float:
    return 1.0 - x * x / 6.0 if abs(x) < 1e-6 else math.sin(x) / x


def biarcs(A: FloatArray, B: FloatArray) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Pairs of arcs ``((l1, phi1), (l2, phi2))`` (signed length [m], turn [rad]) that take a
    unicycle from pose ``A`` to pose ``B`` (x, y, heading), the heading turning the shorter way
    round; an empty arc is ``(0, 0)``. Empty when ``A == B``."""
    x0, y0, th0 = (float(v) for v in A)
    dx, dy = float(B[0]) - x0, float(B[1]) - y0
    dth = float(se2.wrap_angle(float(B[2]) - th0))
    out: list[tuple[tuple[float, float], tuple[float, float]]] = []
    if abs(dth) < 1e-12:
        dist = math.hypot(dx, dy)
        if dist < 1e-12:
            return out
        # Parallel chords: an S-curve whose two arcs turn opposite ways by the same angle.
        alpha = float(se2.wrap_angle(math.atan2(dy, dx) - th0))
        for half, sign in ((alpha, 1.0), (float(se2.wrap_angle(alpha + math.pi)), -1.0)):
            if abs(half) >= 0.5 * math.pi - 1e-9:
                continue
            phi = 2.0 * half
            ell = sign * 0.5 * dist / _sinc(0.5 * phi)
            out.append(((ell, phi), (ell, -phi)))
        return out
    for phi1 in (0.0, dth, 0.5 * dth, *(float(p) for p in _TURNS)):
        phi2 = dth - phi1
        if abs(phi2) >= 2 * math.pi - 1e-6:
            continue
        a1, a2 = th0 + 0.5 * phi1, th0 + phi1 + 0.5 * phi2
        s1, s2 = _sinc(0.5 * phi1), _sinc(0.5 * phi2)
        # [cos a1 s1, cos a2 s2; sin a1 s1, sin a2 s2] (l1, l2) = (dx, dy)
        det = s1 * s2 * math.sin(a2 - a1)
        if abs(det) < 1e-9:
            continue
        l1 = (dx * math.sin(a2) - dy * math.cos(a2)) * s2 / det
        l2 = (dy * math.cos(a1) - dx * math.sin(a1)) * s1 / det
        out.append(((l1, phi1), (l2, phi2)))
    return out


def _travel(robot: Robot, arcs: tuple[tuple[float, float], tuple[float, float]]) -> float:
    """[m] the wheels' travel over a biarc plus a reversal's worth where its arcs go opposite
    ways (the ranking of biarcs before their costs are counted)."""
    b = robot.b
    total = sum(abs(length) + b * abs(turn) for length, turn in arcs)
    (l1, _), (l2, _) = arcs
    if l1 * l2 < 0.0:
        total += 0.05
    return total


def _best_biarcs(
    robot: Robot, A: FloatArray, B: FloatArray, curvature: float = math.inf
) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The cheapest biarcs from ``A`` to ``B`` that turn no tighter than ``curvature`` [1/m]."""
    arcs = biarcs(A, B)
    if not arcs:
        return [((0.0, 0.0), (0.0, 0.0))] if _same(A, B) else []
    if math.isfinite(curvature):
        arcs = [
            ar
            for ar in arcs
            if all(abs(turn) <= curvature * abs(length) + 1e-9 for length, turn in ar)
        ]
    arcs.sort(key=lambda ar: _travel(robot, ar))
    return arcs[:_KEEP]


@dataclass(frozen=True)
class Limits:
    """What a junction may do that the run it replaces did: turn the feet's unicycle (``Q``
    over the desk) and the hands' (``H`` over the sheet) no tighter than ``feet`` and ``hands``
    [1/m] (inf: turns in place allowed), and drive feet and hands at once only with
    ``together`` -- so a shortcut brings in no sharper turn and no new way of moving (a closed
    loop widens its carry arcs after a skid, and moving both drives at once slips more)."""

    feet: float = math.inf
    hands: float = math.inf
    together: bool = True

    @staticmethod
    def of(robot: Robot, segs: Sequence[Segment]) -> Limits | None:
        """The limits of a run; None when it has a segment of another contact mode than dual
        (its wheels do not drive the two unicycles as above: the run is kept)."""
        feet = hands = 0.0
        together = False
        for sg in segs:
            if sg.mode != "dual":
                return None
            w1, w2, w3, w4 = (float(x) for x in sg.wheel_speeds)
            kf, kh = _curvature(robot, w3, w4), _curvature(robot, w1, w2)
            feet, hands = max(feet, kf), max(hands, kh)
            together = together or (kf >= 0.0 and kh >= 0.0)
        return Limits(feet, hands, together)


def _curvature(robot: Robot, right: float, left: float) -> float:
    """[1/m] of a unicycle driven by wheel speeds (right, left): inf for a turn in place, -1
    when it does not move."""
    u, om = 0.5 * (right + left), (left - right) / (2.0 * robot.b)
    if u == 0.0 and om == 0.0:
        return -1.0
    return math.inf if u == 0.0 else abs(om / u)


def _same(A: FloatArray, B: FloatArray) -> bool:
    return (
        math.hypot(float(B[0] - A[0]), float(B[1] - A[1])) < _EXACT
        and abs(float(se2.wrap_angle(float(B[2] - A[2])))) < _EXACT
    )


class _TooLong(Exception):
    """A junction's segment longer than :data:`~mobipulator.schedule.MAX_SEGMENT_DURATION`."""


def _segment(
    robot: Robot, hands: tuple[float, float], feet: tuple[float, float], wheel: float
) -> Segment | None:
    """One segment running the hands' arc ``(l, phi)`` and the feet's together at the fastest
    wheel speed ``wheel``; None when neither moves. Raises _TooLong for a segment longer than
    a plan may hold (a near-degenerate biarc: never a shortcut)."""
    b, c = robot.b, robot.c
    (lh, ph), (lf, pf) = hands, feet
    theta = np.array([(lh - b * ph) / c, (lh + b * ph) / c, (lf - b * pf) / c, (lf + b * pf) / c])
    top = float(np.abs(theta).max())
    if top < 1e-12:
        return None
    t = top / wheel
    if not t <= MAX_SEGMENT_DURATION:
        raise _TooLong
    moves = (bool(np.any(theta[:2] != 0.0)), bool(np.any(theta[2:] != 0.0)))
    return Segment(theta / t, t, LABELS[moves])


def junctions(
    robot: Robot,
    X0: tuple[FloatArray, FloatArray],
    X1: tuple[FloatArray, FloatArray],
    wheel: float,
    limits: Limits | None = None,
) -> list[tuple[Segment, ...]]:
    """Motions of one to four segments from state ``X0`` to state ``X1`` (each a pair
    ``(T_desk_robot, T_sheet_robot)``): the feet's and the hands' biarcs run together, and run
    one after the other (hands first: a regrasp, then a carry; and feet first), within
    ``limits`` (none by default). Each ends on ``X1`` to 1e-9."""
    lim = Limits() if limits is None else limits
    off = np.array([robot.a, 0.0, 0.0])
    Q0, Q1 = se2.compose(X0[0], -off), se2.compose(X1[0], -off)
    H0, H1 = se2.compose(X0[1], off), se2.compose(X1[1], off)
    # Arc curvatures in the unicycles' own units: ``Q`` and ``H`` move as the wheels' mean.
    feet = _best_biarcs(robot, Q0, Q1, lim.feet)
    hands = _best_biarcs(robot, H0, H1, lim.hands)
    none = (0.0, 0.0)
    out: list[tuple[Segment, ...]] = []

    def add(pairs: Sequence[tuple[tuple[float, float], tuple[float, float]]]) -> None:
        both = any(h != none and f != none for h, f in pairs)
        if both and not lim.together:
            return
        try:
            segs = [_segment(robot, h, f, wheel) for h, f in pairs]
        except _TooLong:
            return
        out.append(tuple(s for s in segs if s is not None))

    for f in feet:
        for h in hands:
            add([(h[0], f[0]), (h[1], f[1])])
    if feet and hands:
        f, h = feet[0], hands[0]
        add([(h[0], none), (h[1], none), (none, f[0]), (none, f[1])])
        add([(none, f[0]), (none, f[1]), (h[0], none), (h[1], none)])
    exact = []
    for segs in out:
        if not segs:
            continue
        T, S = run_scalar(robot, X0[0], X0[1], segs)
        if _same(T, X1[0]) and _same(S, X1[1]):
            exact.append(segs)
    return exact


_Pose = tuple[float, float, float]


def _exp_step(P: _Pose, u: float, v: float, om: float) -> _Pose:
    """``P * Exp((u, v, om))`` (a pose times the exponential of a twist over unit time)."""
    if abs(om) < 1e-6:
        p, q = 1.0 - om * om / 6.0, om / 2.0 - om**3 / 24.0
    else:
        h = math.sin(0.5 * om)
        p, q = math.sin(om) / om, 2.0 * h * h / om
    dx, dy = p * u - q * v, q * u + p * v
    x, y, th = P
    cs, sn = math.cos(th), math.sin(th)
    return (x + cs * dx - sn * dy, y + sn * dx + cs * dy, th + om)


def run_scalar(
    robot: Robot, T: FloatArray, S: FloatArray, segs: Sequence[Segment]
) -> tuple[FloatArray, FloatArray]:
    """The state after dual-mode ``segs`` from ``(T, S)``: the exact motion of
    :func:`~mobipulator.kinematics.step` (the SE(2) exponentials of the twists over the desk and
    over the sheet) in scalar arithmetic, without numpy's per-call cost on single poses."""
    a, b, c = robot.a, robot.b, robot.c
    Tp: _Pose = (float(T[0]), float(T[1]), float(T[2]))
    Sp: _Pose = (float(S[0]), float(S[1]), float(S[2]))
    for sg in segs:
        w1, w2, w3, w4 = (float(x) * sg.duration for x in sg.wheel_speeds)
        om = c / (2 * b) * (w4 - w3)
        Tp = _exp_step(Tp, 0.5 * c * (w3 + w4), a * om, om)
        om_s = c / (2 * b) * (w2 - w1)
        Sp = _exp_step(Sp, 0.5 * c * (w1 + w2), -a * om_s, om_s)
    return np.array(Tp), np.array(Sp)


def merge_repeats(segments: Sequence[Segment]) -> list[Segment]:
    """Consecutive segments of equal wheel speeds and mode as one (the same exact motion)."""
    out: list[Segment] = []
    for sg in segments:
        if sg.duration <= 0.0:
            continue
        last = out[-1] if out else None
        if (
            last is not None
            and last.mode == sg.mode
            and np.array_equal(last.wheel_speeds, sg.wheel_speeds)
        ):
            out[-1] = Segment(last.wheel_speeds, last.duration + sg.duration, last.label, last.mode)
        else:
            out.append(sg)
    return out


def _states(
    robot: Robot, T0: FloatArray, S0: FloatArray, segs: Sequence[Segment]
) -> list[tuple[FloatArray, FloatArray]]:
    T, S = segment_states(robot, T0, S0, segs)
    return list(zip(T, S, strict=True))


def shortcut(
    robot: Robot,
    T0: FloatArray,
    S0: FloatArray,
    segments: Sequence[Segment],
    wheel: float,
    checker: MotionChecker,
    weights: CostWeights,
    max_checks: int = 1500,
    deadline: float = math.inf,
    window: int = 40,
    passes: int = 2,
) -> ShortcutResult:
    """Shorten a valid plan from ``(T0, S0)``: from each state, the longest run of segments (at
    most ``window``) that a cheaper junction of :func:`junctions` replaces, certified by
    ``checker``; up to ``passes`` passes and ``max_checks`` candidate motions checked (the
    ``deadline`` of the planning clock :func:`~mobipulator.planning.budget.now` is a guard).
    Every junction runs at wheel speeds no faster than ``wheel`` [rad/s]. The result is as
    valid as the input (the validator's certificate) and never costlier."""
    segs = merge_repeats(segments)
    before = cost_of(robot, list(segments), weights)
    checks = replaced = 0
    for _ in range(passes):
        X = _states(robot, T0, S0, segs)
        n = len(segs)
        out: list[Segment] = []
        i = 0
        changed = False
        while i < n:
            step = 1
            if checks < max_checks and now() < deadline:
                step, new, used = _longest(
                    robot, X, segs, out, i, wheel, checker, weights, window, deadline
                )
                checks += used
                if new is not None:
                    out.extend(new)
                    replaced += 1
                    changed = True
                    i += step
                    continue
            out.append(segs[i])
            i += 1
        segs = merge_repeats(out)
        if not changed:
            break
    after = cost_of(robot, segs, weights)
    if after > before:  # merging never costs more; a guard all the same
        segs, after = merge_repeats(segments), cost_of(robot, list(segments), weights)
    return ShortcutResult(tuple(segs), checks, replaced, before, after)


def _longest(
    robot: Robot,
    X: list[tuple[FloatArray, FloatArray]],
    segs: list[Segment],
    done: list[Segment],
    i: int,
    wheel: float,
    checker: MotionChecker,
    weights: CostWeights,
    window: int,
    deadline: float = math.inf,
) -> tuple[int, tuple[Segment, ...] | None, int]:
    """(segments replaced, junction, motions checked) from state ``i``: a far state within
    ``window`` that a cheaper, valid junction reaches; (1, None, checks) when none does.

    Runs are probed longest first on a geometric ladder of lengths, then bisected between the
    longest that worked and the next longer one (a junction over a longer run is less often
    valid, though not always: a second pass picks up what this misses)."""
    n = len(segs)
    top = min(n - i, window)
    if top < 2:
        return 1, None, 0
    used = 0

    def attempt(m: int) -> tuple[Segment, ...] | None:
        nonlocal used
        if now() >= deadline:
            return None
        j = i + m
        prev, nxt = done[-1:], segs[j : j + 1]
        old = cost_of(robot, prev + segs[i:j] + nxt, weights)
        lim = Limits.of(robot, segs[i:j])
        if lim is None:
            return None
        cands = [
            (c, js)
            for js in junctions(robot, X[i], X[j], wheel, lim)
            for c in [cost_of(robot, prev + list(js) + nxt, weights)]
            if c < old - 1e-9
        ]
        if not cands:
            return None
        cands.sort(key=lambda cj: cj[0])
        cands = cands[:_CHECKED]
        ok = checker.check([Candidate(X[i][0], X[i][1], js) for _, js in cands], refute_first=True)
        used += len(cands)
        for (_, js), good in zip(cands, ok, strict=True):
            if good:
                return js
        return None

    ladder = sorted({top, *(m for m in (32, 24, 16, 12, 8, 6, 4, 3, 2) if m < top)}, reverse=True)
    failed = top + 1
    for m in ladder:
        js = attempt(m)
        if js is None:
            failed = m
            continue
        best_m, best = m, js
        lo, hi = m, failed  # lo works, hi does not (or is past the window)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            js = attempt(mid)
            if js is None:
                hi = mid
            else:
                lo, best_m, best = mid, mid, js
        return best_m, best, used
    return 1, None, used
