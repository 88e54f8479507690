"""Kinematics of the robot and the sheet in dual-differential-drive mode (KINEMATICS.md §2, §8).

All functions are pure and broadcast over leading dimensions: wheel speeds ``w`` are (..., 4) in
rad/s in the wheel numbering of KINEMATICS.md (1 front-left, 2 front-right, 3 rear-left,
4 rear-right), twists are (..., 3) as ``(vx [m/s], vy [m/s], omega [rad/s])``.

The robot is two differential drives sharing a chassis: the feet (3, 4) drive it over the desk and
the hands (1, 2) drive it over the sheet. The state is the pair ``(T_desk_robot, T_sheet_robot)``;
the sheet's pose follows as ``T_desk_sheet = T_desk_robot * inverse(T_sheet_robot)``.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.errors import InvalidValueError
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray

#: Direction of the null space of the sheet map: equal speeds on all four wheels move the robot
#: along its axis and leave the sheet still ("centre the robot").
NULL_SPACE = np.array([1.0, 1.0, 1.0, 1.0])


def _w(w: ArrayLike) -> FloatArray:
    arr = np.asarray(w, dtype=float)
    if arr.shape[-1:] != (4,):
        raise ValueError(f"wheel speeds must have last dimension 4, got shape {arr.shape}")
    return arr


def robot_twist(robot: Robot, w: ArrayLike) -> FloatArray:
    """Robot twist over the desk at R, robot axes: ``(u, v, Om_R)`` (eqs 4-5; feet only).

    ``u = c/2 (w3 + w4)``, ``v = a c/2b (w4 - w3)``, ``Om_R = c/2b (w4 - w3)``.
    """
    W = _w(w)
    a, b, c = robot.a, robot.b, robot.c
    diff = W[..., 3] - W[..., 2]
    return np.stack(
        [0.5 * c * (W[..., 2] + W[..., 3]), a * c / (2 * b) * diff, c / (2 * b) * diff], -1
    )


def robot_twist_relative_to_sheet(robot: Robot, w: ArrayLike) -> FloatArray:
    """Robot twist relative to the sheet at R, robot axes: ``(u', v', Om')`` (hands only).

    ``u' = c/2 (w1 + w2)``, ``v' = -a c/2b (w2 - w1)``, ``Om' = c/2b (w2 - w1)``.
    """
    W = _w(w)
    a, b, c = robot.a, robot.b, robot.c
    diff = W[..., 1] - W[..., 0]
    return np.stack(
        [0.5 * c * (W[..., 0] + W[..., 1]), -a * c / (2 * b) * diff, c / (2 * b) * diff], -1
    )


def sheet_twist_at_robot(robot: Robot, w: ArrayLike) -> FloatArray:
    """Sheet twist at the sheet point under R, robot axes: ``(VRx, VRy, Om_P)``.

    The difference of the two drives: desk-relative minus sheet-relative robot motion.
    """
    return robot_twist(robot, w) - robot_twist_relative_to_sheet(robot, w)


def shift_twist(xi_at_R: ArrayLike, r_RP: ArrayLike) -> FloatArray:
    """Move a twist's reference point from R to the point ``r_RP`` (robot axes, metres)."""
    X = np.asarray(xi_at_R, dtype=float)
    r = np.asarray(r_RP, dtype=float)
    om = X[..., 2]
    return np.stack(
        np.broadcast_arrays(X[..., 0] - om * r[..., 1], X[..., 1] + om * r[..., 0], om), -1
    )


def sheet_twist_at_origin(robot: Robot, w: ArrayLike, r_RP: ArrayLike) -> FloatArray:
    """Sheet twist at the sheet origin P, robot axes: ``(VPx, VPy, Om_P) = F(r_RP) w`` (f-form).

    ``r_RP`` (..., 2) is the position of P relative to R in robot axes [m].
    """
    return shift_twist(sheet_twist_at_robot(robot, w), r_RP)


def f_matrix(robot: Robot, r_RP: ArrayLike) -> FloatArray:
    """The f-form matrix ``F = [f1 f2 f3 f4]``, shape (..., 3, 4) (corrected eq 9)."""
    r = np.asarray(r_RP, dtype=float)
    a, b, c = robot.a, robot.b, robot.c
    k = c / (2 * b)
    xp, yp = r[..., 0], r[..., 1]
    one = np.ones_like(xp)
    rows = [
        [-c / 2 - k * yp, -c / 2 + k * yp, c / 2 + k * yp, c / 2 - k * yp],
        [k * xp - a * k, a * k - k * xp, -k * xp - a * k, k * xp + a * k],
        [k * one, -k * one, -k * one, k * one],
    ]
    return np.stack([np.stack(row, -1) for row in rows], -2)


def r_RP_of(T_sheet_robot: ArrayLike) -> FloatArray:
    """Position of the sheet origin relative to R, robot axes, from the shape ``T_sheet_robot``."""
    return se2.inverse(T_sheet_robot)[..., :2]


def sheet_velocity_in_desk(
    robot: Robot, w: ArrayLike, T_desk_robot: ArrayLike, r_RP: ArrayLike
) -> FloatArray:
    """Velocity of the sheet origin in desk axes and the sheet's rate ``(vx, vy, Om_P)`` (eq 10)."""
    xi = sheet_twist_at_origin(robot, w, r_RP)
    T = se2.as_pose(T_desk_robot)
    c, s = np.cos(T[..., 2]), np.sin(T[..., 2])
    return np.stack(
        np.broadcast_arrays(
            c * xi[..., 0] - s * xi[..., 1], s * xi[..., 0] + c * xi[..., 1], xi[..., 2]
        ),
        -1,
    )


#: Mode codes (index in mobipulator.schedule.MODES; kinematics does not import schedule).
DUAL_MODE, SIDE_DRAG_MODE, NULL_SPACE_MODE = 0, 1, 2
_MODE_NAMES = ("dual", "side-drag", "null-space")


def mode_code(mode: object) -> int:
    """Index of a mode name (or code) in ``("dual", "side-drag", "null-space")``."""
    if isinstance(mode, (int, np.integer)) and 0 <= int(mode) < len(_MODE_NAMES):
        return int(mode)
    if mode in _MODE_NAMES:
        return _MODE_NAMES.index(str(mode))
    raise InvalidValueError("mode", mode, f"one of {list(_MODE_NAMES)}")


def dual_equivalent(w: ArrayLike, mode: ArrayLike = DUAL_MODE) -> FloatArray:
    """Wheel speeds that give, in the dual-mode formulas, the twists the wheels ``w`` give in
    ``mode`` (codes, broadcast over the leading dimensions of ``w``).

    Side drag (KINEMATICS.md §7, reading A): the desk side (1, 3) moves the robot by ``c w1``
    along its axis, the sheet side (2, 4) moves it over the sheet by ``c w2``, neither turns:
    the dual formulas give the same twists for ``(w2, w2, w1, w1)``. Dual and null-space
    segments are their own equivalent (four equal speeds give the same motion in any mode).
    """
    W = _w(w)
    m = np.asarray(mode)
    if not np.any(m == SIDE_DRAG_MODE):
        return W
    side = np.stack([W[..., 1], W[..., 1], W[..., 0], W[..., 0]], -1)
    return np.asarray(np.where((m == SIDE_DRAG_MODE)[..., None], side, W))


def mode_twists(
    robot: Robot, w: ArrayLike, mode: ArrayLike = DUAL_MODE
) -> tuple[FloatArray, FloatArray]:
    """Robot twist over the desk and over the sheet (robot axes at R) for wheels ``w`` in
    ``mode`` (codes): ``(robot_twist, robot_twist_relative_to_sheet)`` of
    :func:`dual_equivalent`."""
    W = dual_equivalent(w, mode)
    return robot_twist(robot, W), robot_twist_relative_to_sheet(robot, W)


def step(
    robot: Robot,
    T_desk_robot: ArrayLike,
    T_sheet_robot: ArrayLike,
    w: ArrayLike,
    t: ArrayLike,
    mode: ArrayLike = DUAL_MODE,
) -> tuple[FloatArray, FloatArray]:
    """Exact motion for wheel speeds ``w`` held constant for ``t`` seconds.

    ``T_desk_robot(t) = T_desk_robot(0) Exp(t (u, v, Om_R))`` and, because the hands drive the
    robot over the sheet the same way, ``T_sheet_robot(t) = T_sheet_robot(0) Exp(t (u', v', Om'))``.
    No integration error: the SE(2) exponential is exact for constant body twists. ``mode``
    (a code, :func:`mode_code`) says which wheels rest on the sheet (:func:`dual_equivalent`).
    """
    tt = np.asarray(t, dtype=float)[..., None]
    xi, xr = mode_twists(robot, w, mode)
    T1 = se2.compose(T_desk_robot, se2.exp(tt * xi))
    S1 = se2.compose(T_sheet_robot, se2.exp(tt * xr))
    return T1, S1


class HeldWheelSpeeds(Protocol):
    """Anything with wheel speeds [rad/s] held for a duration [s]: a plan's Segment."""

    @property
    def wheel_speeds(self) -> ArrayLike: ...

    @property
    def duration(self) -> float: ...


def segment_states(
    robot: Robot,
    T_desk_robot: ArrayLike,
    T_sheet_robot: ArrayLike,
    segments: Iterable[HeldWheelSpeeds],
) -> tuple[FloatArray, FloatArray]:
    """The state at the start of every segment and at the end, exactly (:func:`step`).

    The one copy of "run the segments exactly" that planners, policies, the executor and the
    simulators' callers share. A segment's ``mode`` (default dual) selects its kinematics.
    Returns ``(T_desk_robot, T_sheet_robot)``, each (n + 1, 3).
    """
    T = np.asarray(T_desk_robot, dtype=float)
    S = np.asarray(T_sheet_robot, dtype=float)
    Ts, Ss = [T], [S]
    for seg in segments:
        T, S = step(
            robot, T, S, seg.wheel_speeds, seg.duration, mode_code(getattr(seg, "mode", "dual"))
        )
        Ts.append(T)
        Ss.append(S)
    return np.stack(Ts), np.stack(Ss)


def run_segments(
    robot: Robot,
    T_desk_robot: ArrayLike,
    T_sheet_robot: ArrayLike,
    segments: Iterable[HeldWheelSpeeds],
) -> tuple[FloatArray, FloatArray]:
    """The state after ``segments``, run one after the other exactly (:func:`step`)."""
    T, S = segment_states(robot, T_desk_robot, T_sheet_robot, segments)
    return T[-1], S[-1]


def desk_sheet(T_desk_robot: ArrayLike, T_sheet_robot: ArrayLike) -> FloatArray:
    """Pose of the sheet on the desk from the robot's pose and the shape."""
    return se2.compose(T_desk_robot, se2.inverse(T_sheet_robot))


# --------------------------------------------------------------------------------------------
# Inverse kinematics (KINEMATICS.md §8)


def pinv_at_robot(robot: Robot) -> FloatArray:
    """``F_R^+``: least-norm map from the sheet twist at R (robot axes) to wheel speeds, (4, 3)."""
    a, b, c = robot.a, robot.b, robot.c
    return np.array(
        [[-1, -b / a, b], [-1, b / a, -b], [1, -b / a, -b], [1, b / a, b]], dtype=float
    ) / (2 * c)


def least_norm_wheel_speeds(robot: Robot, xi_R: ArrayLike, lam: ArrayLike = 0.0) -> FloatArray:
    """Wheel speeds (..., 4) that give the sheet twist ``xi_R`` at R (robot axes).

    Returns ``F_R^+ xi_R + lam (1, 1, 1, 1)``: ``lam`` [rad/s] sets the robot's forward speed
    (``c * lam`` m/s) without moving the sheet.
    """
    X = np.asarray(xi_R, dtype=float)
    w = X @ pinv_at_robot(robot).T
    return w + np.asarray(lam, dtype=float)[..., None] * NULL_SPACE


def sheet_twist_request(
    T_desk_robot: ArrayLike, r_RP: ArrayLike, sheet_velocity_desk: ArrayLike
) -> FloatArray:
    """Sheet twist at R in robot axes that moves the sheet origin at ``sheet_velocity_desk``.

    ``sheet_velocity_desk`` is ``(vx, vy, omega)`` of the sheet origin in desk axes; this is
    ``xi_P = (Rot(th_R)^T (vx, vy), omega)`` moved from P to R.
    """
    T = se2.as_pose(T_desk_robot)
    V = np.asarray(sheet_velocity_desk, dtype=float)
    r = np.asarray(r_RP, dtype=float)
    c, s = np.cos(T[..., 2]), np.sin(T[..., 2])
    vpx = c * V[..., 0] + s * V[..., 1]
    vpy = -s * V[..., 0] + c * V[..., 1]
    om = V[..., 2]
    return np.stack(np.broadcast_arrays(vpx + om * r[..., 1], vpy - om * r[..., 0], om), -1)


def wheel_speeds_for_sheet_velocity(
    robot: Robot,
    T_desk_robot: ArrayLike,
    r_RP: ArrayLike,
    sheet_velocity_desk: ArrayLike,
    lam: ArrayLike = 0.0,
) -> FloatArray:
    """Least-norm four-wheel solution for a sheet velocity in desk axes, plus the null space."""
    xi_R = sheet_twist_request(T_desk_robot, r_RP, sheet_velocity_desk)
    return least_norm_wheel_speeds(robot, xi_R, lam)


# --------------------------------------------------------------------------------------------
# Wheel patterns (paper eq 12, KINEMATICS.md §4)

#: The set W of the seed paper, with names that say what the sheet does (unit speed, rad/s).
PATTERNS: dict[str, FloatArray] = {
    "carry": np.array([0.0, 0.0, 1.0, 1.0]),
    "translate-right": np.array([1.0, 0.0, 1.0, 0.0]),
    "translate-left": np.array([0.0, 1.0, 0.0, 1.0]),
    "carry-turn-left": np.array([0.0, 0.0, 0.0, 1.0]),
    "carry-turn-right": np.array([0.0, 0.0, 1.0, 0.0]),
    "sheet-turn-left": np.array([1.0, 0.0, 0.0, 0.0]),
    "sheet-turn-right": np.array([0.0, 1.0, 0.0, 0.0]),
}


def pattern_rotates_robot(pattern: ArrayLike) -> bool:
    """True when the pattern turns the robot on the desk (``w3 != w4``): the slip-prone case."""
    p = np.asarray(pattern, dtype=float)
    return bool(abs(p[3] - p[2]) > 1e-12)


@dataclass(frozen=True)
class PatternStep:
    """One Translation-Mode step: a signed pattern from W run for ``duration``.

    Attributes:
        pattern: name in :data:`PATTERNS`.
        sign: +1 or -1.
        wheel_speeds: (4,) rad/s actually commanded (sign * speed * pattern).
        duration: [s], >= 0.
        residual: norm of the part of the requested sheet step the pattern cannot make, in the
            metric (m, m, rad * length_scale) [m].
    """

    pattern: str
    sign: int
    wheel_speeds: FloatArray
    duration: float
    residual: float


def translation_mode_step(
    robot: Robot,
    T_desk_robot: ArrayLike,
    r_RP: ArrayLike,
    sheet_step_desk: ArrayLike,
    speed: float,
    slow_speed: float | None = None,
    length_scale: float | None = None,
) -> PatternStep:
    """The seed paper's Translation Mode: one pattern from W and its dt for a sheet step.

    ``sheet_step_desk`` is the desired displacement ``(dx, dy, dtheta)`` of the sheet origin in
    desk axes. Every signed pattern of W is tried at ``speed`` [rad/s] (``slow_speed`` when the
    pattern turns the robot, as the paper does to avoid skidding); the one whose sheet velocity best
    matches the step in the metric ``(dx, dy, length_scale * dtheta)`` is chosen and its duration
    is the least-squares time along that direction. The step is exact (to first order) only when it
    lies along one of the 14 signed pattern directions; ``residual`` says how far it is.
    """
    if not (np.isfinite(speed) and speed > 0):
        raise InvalidValueError("speed", speed, "a finite wheel speed > 0 [rad/s]")
    slow = speed if slow_speed is None else float(slow_speed)
    if not (np.isfinite(slow) and slow > 0):
        raise InvalidValueError("slow_speed", slow_speed, "a finite wheel speed > 0 [rad/s]")
    L = robot.a if length_scale is None else float(length_scale)
    metric = np.array([1.0, 1.0, L])
    target = np.asarray(sheet_step_desk, dtype=float) * metric
    best: PatternStep | None = None
    for name, pat in PATTERNS.items():
        s = slow if pattern_rotates_robot(pat) else speed
        for sign in (1, -1):
            w = sign * s * pat
            vel = sheet_velocity_in_desk(robot, w, T_desk_robot, r_RP) * metric
            vv = float(vel @ vel)
            if vv <= 0.0:
                continue
            dt = float(target @ vel) / vv
            if dt < 0.0:
                continue
            residual = float(np.linalg.norm(target - dt * vel))
            if best is None or residual < best.residual - 1e-15:
                best = PatternStep(name, sign, w, dt, residual)
    if best is None:  # only when the step is zero
        return PatternStep("carry", 1, np.zeros(4), 0.0, 0.0)
    return best


def three_pattern_decomposition(
    robot: Robot, T_desk_robot: ArrayLike, r_RP: ArrayLike, sheet_velocity_desk: ArrayLike
) -> list[tuple[str, FloatArray]]:
    """Write a sheet velocity as a sum of three patterns of W run one after the other.

    Returns ``[(name, wheel_speeds * duration_fraction), ...]``: the i-th pattern's signed wheel
    speeds scaled so that running each for the same unit time gives the requested sheet velocity
    (to first order; running them in sequence costs an O(dt^2) error). Of the 35 triples of W the
    one with the smallest total wheel effort (L1) is chosen.
    """
    xi_R = sheet_twist_request(T_desk_robot, r_RP, sheet_velocity_desk)
    names = list(PATTERNS)
    G = {n: sheet_twist_at_robot(robot, PATTERNS[n]) for n in names}
    best: tuple[float, list[tuple[str, FloatArray]]] | None = None
    for triple in itertools.combinations(names, 3):
        A = np.stack([G[n] for n in triple], axis=1)
        if abs(np.linalg.det(A)) < 1e-12 * max(1.0, float(np.abs(A).max()) ** 3):
            continue
        alpha = np.linalg.solve(A, xi_R)
        effort = float(
            sum(abs(al) * np.abs(PATTERNS[n]).sum() for al, n in zip(alpha, triple, strict=True))
        )
        if best is None or effort < best[0]:
            best = (effort, [(n, al * PATTERNS[n]) for al, n in zip(alpha, triple, strict=True)])
    assert best is not None  # W spans the sheet's velocity space whenever a > 0
    return best[1]


# --------------------------------------------------------------------------------------------
# Side-drag mode (KINEMATICS.md §7)


def side_drag_a(robot: Robot, w: ArrayLike, tol: float = 1e-12) -> tuple[FloatArray, FloatArray]:
    """Side-drag mode, reading A (the physical one): wheels 1, 3 on the desk, 2, 4 on the sheet.

    Rolling without slip needs ``w1 = w3`` and ``w2 = w4``. Returns the robot twist over the desk
    and the sheet twist (both robot axes, valid at every point since neither rotates):
    robot ``(c w1, 0, 0)``, sheet ``(c (w1 - w2), 0, 0)``.
    """
    W = _w(w)
    if np.any(np.abs(W[..., 0] - W[..., 2]) > tol) or np.any(np.abs(W[..., 1] - W[..., 3]) > tol):
        raise InvalidValueError(
            "wheel_speeds",
            W.tolist(),
            "w1 = w3 and w2 = w4 (side drag rolls without slip only then)",
        )
    c = robot.c
    zero = np.zeros_like(W[..., 0])
    robot_xi = np.stack([c * W[..., 0], zero, zero], -1)
    sheet_xi = np.stack([c * (W[..., 0] - W[..., 1]), zero, zero], -1)
    return robot_xi, sheet_xi


def side_drag_b_f_matrix(robot: Robot, r_RP: ArrayLike) -> FloatArray:
    """Side-drag reading B: the paper's eq (14) with its signs corrected (KINEMATICS.md §7).

    Only valid for the paper's alternative numbering (wheels 1 left and 3 right a coaxial desk axle
    at x = +a; 2 and 4 a sheet axle at x = -a). Labelled as the paper's formula; the physical robot
    uses :func:`side_drag_a`. Shape (..., 3, 4).
    """
    r = np.asarray(r_RP, dtype=float)
    a, b, c = robot.a, robot.b, robot.c
    k = c / (2 * b)
    xp, yp = r[..., 0], r[..., 1]
    one = np.ones_like(xp)
    rows = [
        [c / 2 + k * yp, -c / 2 - k * yp, c / 2 - k * yp, -c / 2 + k * yp],
        [a * k - k * xp, a * k + k * xp, -a * k + k * xp, -a * k - k * xp],
        [-k * one, k * one, k * one, -k * one],
    ]
    return np.stack([np.stack(row, -1) for row in rows], -2)
