"""Sheet-first motion: hands and feet together move the sheet holonomically (a planner stage).

With all four wheels driving, the sheet's twist is any twist (KINEMATICS.md §8: the map from the
four wheel speeds to the sheet twist has rank 3, its null space is the null-space slide), so the
sheet can follow *any* path on the desk -- in particular turn about its own centre, which no carry
can (a carry turns robot and sheet about a point of the rear-axle line, outside the sheet) and
which a desk barely wider than the sheet's diagonal demands. What the path does not fix is the
robot: for a sheet twist the wheel speeds form a one-parameter family (the null-space speed
``lam``), and the robot's standing on the sheet drifts (turning the sheet about a point ``x_p``
ahead of the robot's centre turns the robot relative to the sheet by ``(a + x_p) / 2a`` times the
sheet's turn).

:func:`track` follows a list of sheet waypoints with short constant-wheel-speed segments (each
exact, an SE(2) exponential, and certified by the motion validator): per step it tries the
null-space speeds on a grid and seeded perturbations of the sheet's step, scores each end state by
its distance to the waypoint plus a penalty for standing within ``comfort`` [m] of a constraint,
and keeps the best one the validator certifies. It stops when the last waypoint is reached, when
no candidate is valid (the standing has run out), when no waypoint is passed for a while, or at
the deadline; the search planner finishes from where it stopped
(:mod:`mobipulator.planning.search`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from mobipulator import se2
from mobipulator.kinematics import (
    desk_sheet,
    least_norm_wheel_speeds,
    pinv_at_robot,
    r_RP_of,
    sheet_twist_request,
    step,
)
from mobipulator.planning.budget import now
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.robot import Robot
from mobipulator.schedule import Segment
from mobipulator.se2 import FloatArray
from mobipulator.world import World

# The compiled twin of sheet_steps and of the sheet-space search's node work, registered by
# try-import: setup.py builds it where a C compiler is present (optional).
_kernel: ModuleType | None
try:
    from mobipulator.planning import _sheet_kernel as _kernel
except ImportError:
    _kernel = None

#: Label of the segments of this module (dual mode, all four wheels driving).
LABEL = "sheet move"
#: Score (in steps) of a reversal of the robot's forward speed over the desk or the sheet.
_REVERSAL = 0.3


@dataclass(frozen=True)
class TrackResult:
    """What :func:`track` reached: its segments, the end state, the waypoints passed."""

    segments: tuple[Segment, ...]
    T_desk_robot: FloatArray
    T_sheet_robot: FloatArray
    reached: int  # waypoints passed (len(waypoints) when the last one was reached)
    why: str
    #: segments done when each waypoint passed was passed
    passed: tuple[int, ...] = ()


def turning_points(
    world: World, sheet_start: FloatArray, sheet_goal: FloatArray, share: float = 0.6
) -> list[FloatArray]:
    """Where to turn the sheet, best first: the desk's centre; the points nearest the goal's and
    the start's positions where the sheet can turn whole (its circumcircle on the desk); and
    points ``share`` of the way from the centre to the edge of that region, along x and y (the
    robot's standing runs out at different headings at each). Only the centre where the sheet
    cannot turn whole anywhere on the desk."""
    desk = np.asarray(world.desk_size, float)
    centre = 0.5 * desk
    radius = 0.5 * float(np.hypot(*world.sheet_size))
    slack = 0.5 * desk - radius
    out = [centre]
    if np.any(slack < 0.0):
        return out  # the sheet turns whole nowhere: the centre is where it comes closest
    for P in (sheet_goal, sheet_start):
        out.append(centre + np.clip(np.asarray(P[:2], float) - centre, -slack, slack))
    for axis in (0, 1):
        if slack[axis] > 1e-3:
            for sign in (1.0, -1.0):
                p = centre.copy()
                p[axis] += sign * share * slack[axis]
                out.append(p)
    # Distinct points only (a start or goal at the centre gives the centre again).
    distinct: list[FloatArray] = []
    for p in out:
        if all(float(np.hypot(*(p - q))) > 1e-3 for q in distinct):
            distinct.append(p)
    return distinct


def turn_at_centre(
    world: World,
    sheet_start: FloatArray,
    sheet_goal: FloatArray,
    centre: FloatArray | None = None,
) -> list[FloatArray]:
    """Sheet waypoints: to ``centre`` (default the desk's) at the start heading, turn there the
    shorter way round in steps of 3 degrees, then to the goal pose."""
    c = 0.5 * np.asarray(world.desk_size, float) if centre is None else np.asarray(centre, float)
    cx, cy = float(c[0]), float(c[1])
    th0 = float(sheet_start[2])
    dth = float(se2.wrap_angle(float(sheet_goal[2]) - th0))
    n = int(abs(dth) / math.radians(3.0)) + 1
    out = [np.array([cx, cy, th0])]
    out += [np.array([cx, cy, th0 + dth * i / n]) for i in range(1, n + 1)]
    out.append(np.asarray(sheet_goal, float))
    return out


def sheet_steps(
    robot: Robot,
    T: FloatArray,
    S: FloatArray,
    V: FloatArray,
    lam: FloatArray,
    wheel: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Segments that move the sheet by the desk displacements ``V`` (n, 3) from ``(T, S)``.

    Each is the least-norm wheel speeds for ``V`` done in unit time plus the null-space speed
    ``lam`` (n,), scaled so that the fastest wheel runs at ``wheel`` [rad/s] (the duration
    scaled the other way); all-zero rows are dropped. Returns the wheel speeds (m, 4), the
    durations (m,) and the exact end states (m, 3), (m, 3). In the compiled kernel where it
    gives the same bits (:func:`kernel_robot`), else in numpy (:func:`numpy_sheet_steps`).
    """
    V = np.ascontiguousarray(V, dtype=float)
    r = kernel_robot(robot) if len(V) >= 2 else None
    if r is None:
        return numpy_sheet_steps(robot, T, S, V, lam, wheel)
    assert _kernel is not None
    n = len(V)
    W, dur, T1, S1 = np.empty((n, 4)), np.empty(n), np.empty((n, 3)), np.empty((n, 3))
    m = _kernel.steps(
        r,
        np.ascontiguousarray(T, dtype=float),
        np.ascontiguousarray(S, dtype=float),
        V,
        np.ascontiguousarray(np.broadcast_to(lam, (n,)), dtype=float),
        float(wheel),
        W,
        dur,
        T1,
        S1,
    )
    return W[:m], dur[:m], T1[:m], S1[:m]


def numpy_sheet_steps(
    robot: Robot,
    T: FloatArray,
    S: FloatArray,
    V: FloatArray,
    lam: FloatArray,
    wheel: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`sheet_steps` in numpy: the reference the kernel is held to."""
    W = least_norm_wheel_speeds(robot, sheet_twist_request(T, r_RP_of(S), V), lam)
    top = np.abs(W).max(-1)
    keep = top > 1e-12
    W, top = W[keep], top[keep]
    f = wheel / top
    W = W * f[:, None]
    dur = 1.0 / f
    T1, S1 = step(robot, T, S, W, dur)
    return W, dur, T1, S1


#: Use the compiled kernel where it is built (False: numpy throughout, the reference).
KERNEL = True


def kernel_robot(robot: Robot) -> FloatArray | None:
    """The kernel's constants of ``robot`` (the twist factors of
    :func:`~mobipulator.kinematics.robot_twist` and
    :func:`~mobipulator.kinematics.robot_twist_relative_to_sheet`, then
    :func:`~mobipulator.kinematics.pinv_at_robot`), or None where the kernel is not used: not
    built, switched off (:data:`KERNEL`), or not the same to the bit as numpy here."""
    if not KERNEL or _kernel is None:
        return None
    return _robot_block(robot)


@functools.cache
def _robot_block(robot: Robot) -> FloatArray | None:
    a, b, c = robot.a, robot.b, robot.c
    r = np.array([0.5 * c, a * c / (2 * b), c / (2 * b), -a * c / (2 * b)])
    r = np.concatenate([r, pinv_at_robot(robot).reshape(-1)])
    return r if _agrees(robot, r) else None


def _agrees(robot: Robot, r: FloatArray) -> bool:
    """Whether the kernel's steps equal numpy's to the bit on seeded random moves of ``robot``.
    numpy hands the least-norm product to BLAS, whose rounding depends on the machine's kernel
    (the C kernel sums the fused chain of the usual x86-64 one): where they differ, numpy
    stays the reference and the kernel is not used."""
    assert _kernel is not None
    rng = np.random.default_rng(20261225)
    for n in (2, 7, 32, 35, 40):
        T = rng.uniform(-1.0, 1.0, 3)
        S = rng.uniform(-0.2, 0.2, 3)
        V = rng.normal(0.0, 0.01, (n, 3))
        lam = rng.normal(0.0, 2.0, n)
        want = numpy_sheet_steps(robot, T, S, V, lam, 2.0)
        out = np.empty((n, 4)), np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        m = _kernel.steps(r, T, S, V, lam, 2.0, *out)
        got = [x[:m] for x in out]
        if not all(np.array_equal(g, w) for g, w in zip(got, want, strict=True)):
            return False
    return True


def scaled_step(d: FloatArray, step_pos: float, step_ang: float, whole: bool = False) -> FloatArray:
    """The sheet displacement ``d`` (x, y, theta; the turn wrapped) scaled to one step: its
    larger part, position or turn, as long as the step's; with ``whole``, never lengthened."""
    d = np.array(d, float)
    d[2] = se2.wrap_angle(d[2])
    k = min(
        step_pos / max(float(np.hypot(d[0], d[1])), 1e-12),
        step_ang / max(abs(float(d[2])), 1e-12),
    )
    return d * (min(k, 1.0) if whole else k)


def _distance(P: FloatArray, goal: FloatArray, pos: float, ang: float) -> FloatArray:
    """Distance of sheet poses ``P`` (n, 3) to ``goal`` in units of a step."""
    d = se2.relative(P, goal)
    return np.hypot(d[..., 0], d[..., 1]) / pos + np.abs(se2.wrap_angle(d[..., 2])) / ang


@dataclass(frozen=True)
class _Steps:
    """How :func:`track` draws and scores its candidate steps."""

    step_pos: float  # [m]
    step_ang: float  # [rad]
    candidates: int
    comfort: float  # [m]
    wheel: float  # [rad/s]

    def draw(
        self, rng: np.random.Generator, P: FloatArray, goal: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Candidate sheet displacements (n, 3) from pose ``P`` towards ``goal`` and their
        null-space speeds (n,): the step to the goal with a grid of null-space speeds, then
        random perturbations of it with random speeds."""
        n_grid = self.candidates // 3
        wheel = self.wheel
        V = np.tile(
            scaled_step(goal - P, self.step_pos, self.step_ang, whole=True), (self.candidates, 1)
        )
        lam = np.empty(self.candidates)
        lam[:n_grid] = np.linspace(-2.0 * wheel, 2.0 * wheel, n_grid)
        m = self.candidates - n_grid
        V[n_grid:] *= rng.uniform(-0.5, 1.0, (m, 1))
        V[n_grid:, :2] += rng.normal(0.0, 0.6 * self.step_pos, (m, 2))
        V[n_grid:, 2] += rng.normal(0.0, 0.5 * self.step_ang, m)
        lam[n_grid:] = rng.uniform(-2.0 * wheel, 2.0 * wheel, m)
        return V, lam

    def options(
        self,
        robot: Robot,
        checker: MotionChecker,
        T: FloatArray,
        S: FloatArray,
        V: FloatArray,
        lam: FloatArray,
        goal: FloatArray,
        last_u: float,
        last_ur: float,
    ) -> list[tuple[float, tuple[Segment, ...], FloatArray, FloatArray]]:
        """The ten best-scored steps from ``(T, S)`` by displacements ``V`` and null-space speeds
        ``lam``: (score, segments, end state), best first. The score is the distance left to
        ``goal`` in steps, plus a penalty for clearance under ``comfort`` and for reversing the
        robot's forward speed over the desk (``last_u``: its last sign) or over the sheet
        (``last_ur``); steps that end in a violation are dropped."""
        W, dur, T1, S1 = sheet_steps(robot, T, S, V, lam, self.wheel)
        C = checker.clearances(T1, S1).min(-1)
        score = _distance(desk_sheet(T1, S1), goal, self.step_pos, self.step_ang)
        score = score + 6.0 * np.clip(self.comfort - C, 0.0, None) / self.comfort
        # Keep the robot's forward speed over the desk and over the sheet of one sign where
        # that costs little: every sign change is a reversal of the plan.
        u, ur = W[:, 2] + W[:, 3], W[:, 0] + W[:, 1]
        score = score + _REVERSAL * ((u * last_u < 0) + (ur * last_ur < 0))
        score[C < 0.0] = np.inf
        options: list[tuple[float, tuple[Segment, ...], FloatArray, FloatArray]] = [
            (float(score[i]), (Segment(W[i], float(dur[i]), LABEL),), T1[i], S1[i])
            for i in range(len(score))
            if np.isfinite(score[i])
        ]
        options.sort(key=lambda o: o[0])
        return options[:10]


def track(
    robot: Robot,
    world: World,
    T: FloatArray,
    S: FloatArray,
    waypoints: Sequence[FloatArray],
    wheel: float,
    deadline: float,
    checker: MotionChecker,
    seed: int = 0,
    step_pos: float = 0.004,
    step_ang: float = math.radians(1.5),
    candidates: int = 32,
    comfort: float = 0.008,
    max_steps: int = 2000,
    stall: int = 60,
) -> TrackResult:
    """Follow ``waypoints`` (sheet poses on the desk) from the state ``(T, S)``.

    ``wheel`` [rad/s] is the fastest wheel of every segment; a waypoint counts as passed within
    0.6 steps (``step_pos`` [m] and ``step_ang`` [rad] make one step), the last one within 0.3;
    it gives up when ``stall`` steps pass no waypoint (the sheet circles one it cannot reach).
    Seeded (``seed``): the same call gives the same segments.
    """
    rng = np.random.default_rng(seed)
    steps = _Steps(step_pos, step_ang, candidates, comfort, wheel)
    T = np.asarray(T, float)
    S = np.asarray(S, float)
    segs: list[Segment] = []
    passed: list[int] = []
    wi = 0
    why = "reached the last waypoint"
    last_u = last_ur = 0.0
    since = 0  # steps since the last waypoint was passed
    for _ in range(max_steps):
        if now() > deadline:
            why = "the time ran out"
            break
        if since > stall:
            why = f"no waypoint passed in {stall} steps"
            break
        since += 1
        P = desk_sheet(T, S)
        goal = waypoints[wi]
        d = float(_distance(P, goal, step_pos, step_ang))
        last = wi == len(waypoints) - 1
        if last and d < 0.3:
            wi += 1
            passed.append(len(segs))
            break
        if not last and d < 0.6:
            wi += 1
            passed.append(len(segs))
            since = 0
            continue
        V, lam = steps.draw(rng, P, goal)
        options = steps.options(robot, checker, T, S, V, lam, goal, last_u, last_ur)
        good = np.flatnonzero(checker.check([Candidate(T, S, o[1]) for o in options]))
        if good.size == 0:
            why = "no step keeps the robot's standing valid"
            break
        _, chosen, T, S = options[int(good[0])]
        for sg in chosen:
            w = sg.wheel_speeds
            last_u = float(np.sign(w[2] + w[3])) or last_u
            last_ur = float(np.sign(w[0] + w[1])) or last_ur
        segs.extend(chosen)
    else:
        why = f"{max_steps} steps were not enough"
    return TrackResult(tuple(segs), T, S, wi, why, tuple(passed))
