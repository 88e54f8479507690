"""mobipulator.kinematics against an independent no-slip contact model.

The model below shares no formula with the module under test. It works in desk coordinates: the
unknowns are the robot's twist and the sheet's twist on the desk,
``x = (v_R (2), Om_R, v_P (2), Om_P)`` with ``v_R`` the desk velocity of the chassis centre R and
``v_P`` the desk velocity of the sheet origin P. A wheel i touches its surface at the desk point
``q_i = p_R + Rot(th_R) s_i`` (``s_i`` its position in the robot frame). The chassis point there
moves at ``v_R + Om_R J (q_i - p_R)`` (``J`` the +90 degree rotation); the surface point under it
moves at 0 (desk) or at ``v_P + Om_P J (q_i - p_P)`` (a sheet material point). Rolling without slip
says that their difference is ``c w_i`` along the heading ``r1`` and 0 along ``r2``: eight linear
equations in six unknowns, solved by least squares (QR or SVD). A residual of zero says the eight
constraints are consistent; in side-drag mode they are not for most wheel speeds, which is the
point of that test.

Random cases span robot geometries, poses, shapes and wheel speeds (seeded); every comparison runs
on at least 2,000 of them.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import pytest

from mobipulator import kinematics as kin
from mobipulator import maneuvers, se2
from mobipulator.errors import InvalidValueError
from mobipulator.robot import Robot

Array = np.ndarray

# ------------------------------------------------------------------------------------------
# The independent model (desk coordinates, no formula of mobipulator.kinematics)


def _rot(theta: Array) -> Array:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _perp(v: Array) -> Array:
    """J v: v turned by +90 degrees."""
    return np.stack([-v[..., 1], v[..., 0]], -1)


def _mv(M: Array, v: Array) -> Array:
    return np.einsum("...ij,...j->...i", M, v)


def contact_system(
    pose_R: Array,
    origin_P: Array,
    wheels_body: Array,
    on_sheet: Sequence[bool],
    c: float | Array,
    w: Array,
) -> tuple[Array, Array]:
    """The eight rolling constraints ``A x = rhs``: A (..., 8, 6), rhs (..., 8).

    ``pose_R`` (..., 3) robot pose on the desk, ``origin_P`` (..., 2) sheet origin on the desk,
    ``wheels_body`` (..., 4, 2) wheel contact points in the robot frame, ``on_sheet[i]`` whether
    wheel i rests on the sheet (else on the desk), ``w`` (..., 4) wheel speeds [rad/s].
    """
    pose_R = np.asarray(pose_R, dtype=float)
    origin_P = np.asarray(origin_P, dtype=float)
    w = np.asarray(w, dtype=float)
    batch = np.broadcast_shapes(pose_R.shape[:-1], origin_P.shape[:-1], w.shape[:-1])
    pose_R = np.broadcast_to(pose_R, (*batch, 3))
    origin_P = np.broadcast_to(origin_P, (*batch, 2))
    w = np.broadcast_to(w, (*batch, 4))
    R = _rot(pose_R[..., 2])
    heading, left = R[..., :, 0], R[..., :, 1]
    A = np.zeros((*batch, 8, 6))
    rhs = np.zeros((*batch, 8))
    for i in range(4):
        q = pose_R[..., :2] + _mv(R, np.asarray(wheels_body, dtype=float)[..., i, :])
        for j, e in enumerate((heading, left)):
            row = 2 * i + j
            A[..., row, 0:2] = e
            A[..., row, 2] = np.sum(e * _perp(q - pose_R[..., :2]), -1)
            if on_sheet[i]:
                A[..., row, 3:5] = -e
                A[..., row, 5] = -np.sum(e * _perp(q - origin_P), -1)
            if j == 0:
                rhs[..., row] = c * w[..., i]
    return A, rhs


def contact_solve(
    pose_R: Array,
    origin_P: Array,
    wheels_body: Array,
    on_sheet: Sequence[bool],
    c: float | Array,
    w: Array,
) -> tuple[Array, Array]:
    """Least-squares twists ``x`` (..., 6) and the residual norm ``|A x - rhs|`` (...,)."""
    A, rhs = contact_system(pose_R, origin_P, wheels_body, on_sheet, c, w)
    x = _mv(np.linalg.pinv(A), rhs)
    return x, np.linalg.norm(_mv(A, x) - rhs, axis=-1)


def _layout(a: float | Array, b: float | Array, signs: Sequence[tuple[int, int]]) -> Array:
    """Wheel contact points (..., 4, 2) at (sx a, sy b) for the four sign pairs."""
    a_, b_ = np.asarray(a, dtype=float)[..., None], np.asarray(b, dtype=float)[..., None]
    sx = np.array([p[0] for p in signs], dtype=float)
    sy = np.array([p[1] for p in signs], dtype=float)
    return np.stack([sx * a_, sy * b_], -1)


def dual_drive_wheels(a: float | Array, b: float | Array) -> tuple[Array, tuple[bool, ...]]:
    """Dual-differential-drive layout (KINEMATICS.md §1): hands 1, 2 on the sheet at x = +a."""
    return _layout(a, b, [(1, 1), (1, -1), (-1, 1), (-1, -1)]), (True, True, False, False)


def side_drag_a_wheels(a: float, b: float) -> tuple[Array, tuple[bool, ...]]:
    """Reading A: same wheels; the left side (1, 3) on the desk, the right (2, 4) on the sheet."""
    return _layout(a, b, [(1, 1), (1, -1), (-1, 1), (-1, -1)]), (False, True, False, True)


def side_drag_b_wheels(a: float, b: float) -> tuple[Array, tuple[bool, ...]]:
    """Reading B: 1 left, 3 right a desk axle at x = +a; 2 left, 4 right a sheet axle at x = -a."""
    return _layout(a, b, [(1, 1), (-1, 1), (1, -1), (-1, -1)]), (False, True, False, True)


def sheet_origin_in_desk(pose_R: Array, r_RP: Array) -> Array:
    return pose_R[..., :2] + _mv(_rot(pose_R[..., 2]), r_RP)


def to_robot_axes(pose_R: Array, v_desk: Array) -> Array:
    return _mv(np.swapaxes(_rot(pose_R[..., 2]), -1, -2), v_desk)


def independent_twists(
    a: float, b: float, c: float, pose_R: Array, r_RP: Array, w: Array
) -> dict[str, Array]:
    """Everything the module computes, from the contact solve, in the module's axes."""
    wheels, on_sheet = dual_drive_wheels(a, b)
    p_P = sheet_origin_in_desk(pose_R, r_RP)
    x, residual = contact_solve(pose_R, p_P, wheels, on_sheet, c, w)
    v_R, om_R, v_P, om_P = x[..., 0:2], x[..., 2], x[..., 3:5], x[..., 5]
    # desk velocity of the sheet material point that is under R at this instant
    v_sheet_at_R = v_P + om_P[..., None] * _perp(pose_R[..., :2] - p_P)
    om_R_, om_P_ = om_R[..., None], om_P[..., None]
    return {
        "residual": residual,
        "robot": np.concatenate([to_robot_axes(pose_R, v_R), om_R_], -1),
        "robot_rel_sheet": np.concatenate(
            [to_robot_axes(pose_R, v_R - v_sheet_at_R), om_R_ - om_P_], -1
        ),
        "sheet_at_R": np.concatenate([to_robot_axes(pose_R, v_sheet_at_R), om_P_], -1),
        "sheet_at_P": np.concatenate([to_robot_axes(pose_R, v_P), om_P_], -1),
        "sheet_desk": np.concatenate([v_P, om_P_], -1),
    }


def independent_f_matrix(
    wheels: Array, on_sheet: Sequence[bool], c: float, pose_R: Array, r_RP: Array
) -> Array:
    """Columns = sheet-origin twist (robot axes) for a unit speed on one wheel, (..., 3, 4)."""
    p_P = sheet_origin_in_desk(pose_R, r_RP)
    cols = []
    for i in range(4):
        unit = np.zeros(4)
        unit[i] = 1.0
        x, residual = contact_solve(pose_R, p_P, wheels, on_sheet, c, unit)
        assert np.all(residual < 1e-12)
        cols.append(np.concatenate([to_robot_axes(pose_R, x[..., 3:5]), x[..., 5:6]], -1))
    return np.stack(cols, -1)


def _derivative(a: Array, b: Array, c: Array, y: Array, w: Array) -> Array:
    """d/dt of (robot pose, sheet pose) on the desk; poses as (x, y, theta), unwrapped."""
    wheels, on_sheet = dual_drive_wheels(a, b)
    A, rhs = contact_system(y[..., 0:3], y[..., 3:5], wheels, on_sheet, c, w)
    # The system is consistent (checked elsewhere), so a QR least-squares solve is exact here.
    Q, Rm = np.linalg.qr(A)
    return np.linalg.solve(Rm, np.einsum("...ji,...j->...i", Q, rhs)[..., None])[..., 0]


def integrate_rk4(a: Array, b: Array, c: Array, y0: Array, w: Array, t: Array, n: int) -> Array:
    """Classical RK4 with n equal steps over t (per case) of the contact ODE."""
    h = (t / n)[..., None]
    y = y0.copy()
    for _ in range(n):
        k1 = _derivative(a, b, c, y, w)
        k2 = _derivative(a, b, c, y + 0.5 * h * k1, w)
        k3 = _derivative(a, b, c, y + 0.5 * h * k2, w)
        k4 = _derivative(a, b, c, y + h * k3, w)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def pose_of_sheet_in_robot(pose_R: Array, pose_P: Array) -> Array:
    """T_robot_sheet from two desk poses, by hand (independent of se2)."""
    d = to_robot_axes(pose_R, pose_P[..., :2] - pose_R[..., :2])
    return np.concatenate([d, (pose_P[..., 2] - pose_R[..., 2])[..., None]], -1)


# ------------------------------------------------------------------------------------------
# Random cases


GEOMETRIES = 40
PER_GEOMETRY = 64  # 40 * 64 = 2,560 cases


def random_cases(seed: int) -> list[tuple[Robot, dict[str, Array]]]:
    """Seeded random robots, each with PER_GEOMETRY poses, shapes and wheel speeds.

    A few wheel-speed rows are made special so the exact step meets its straight-line branch
    (w3 = w4, w1 = w2), the null space (all equal) and nearly straight motion.
    """
    rng = np.random.default_rng(seed)
    out = []
    for g in range(GEOMETRIES):
        if g == 0:
            robot = Robot()
        else:
            robot = Robot(
                half_length=float(rng.uniform(0.01, 0.3)),
                half_width=float(rng.uniform(0.01, 0.3)),
                wheel_radius=float(rng.uniform(0.003, 0.1)),
            )
        m = PER_GEOMETRY
        pose_R = np.column_stack(
            [rng.uniform(-1, 1, m), rng.uniform(-1, 1, m), rng.uniform(-math.pi, math.pi, m)]
        )
        scale = robot.a + robot.b
        r_RP = rng.uniform(-3, 3, (m, 2)) * scale
        th_SR = rng.uniform(-math.pi, math.pi, m)
        w = rng.uniform(-6, 6, (m, 4))
        w[0, 3] = w[0, 2]
        w[1, 1] = w[1, 0]
        w[2, :] = w[2, 0]
        w[3, 2:] = w[3, :2]
        # turns small enough for the series branch of the SE(2) exponential, and just above it
        w[4, 3] = w[4, 2] + 1e-7
        w[5, 1] = w[5, 0] - 1e-5
        out.append((robot, {"pose_R": pose_R, "r_RP": r_RP, "th_SR": th_SR, "w": w}))
    return out


CASES = random_cases(20240611)


def magnitude(robot: Robot, w: Array, r_RP: Array | None = None) -> Array:
    """Per-case size of every velocity the model produces, (m, 1): c |w| (1 + (a + |r_RP|) / b)."""
    reach = robot.a + (0.0 if r_RP is None else np.abs(r_RP).max(axis=-1, keepdims=True))
    return robot.c * np.abs(w).max(axis=-1, keepdims=True) * (1 + reach / robot.b)


def _close(actual: Array, expected: Array, scale: Array, rtol: float = 1e-12) -> None:
    """Agreement to ``rtol`` of the case's magnitude ``scale`` (units are mixed within a row)."""
    err = np.abs(np.asarray(actual) - expected) / scale
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= rtol, (
        f"worst relative error {err.max():.3e} at {worst}: got {np.asarray(actual)[worst[:-1]]}, "
        f"expected {expected[worst[:-1]]}"
    )


def test_case_count() -> None:
    assert sum(len(case["w"]) for _, case in CASES) >= 2000


# ------------------------------------------------------------------------------------------
# Self-consistency of the independent model


def test_rolling_constraints_are_consistent_and_determine_both_twists() -> None:
    for robot, case in CASES:
        wheels, on_sheet = dual_drive_wheels(robot.a, robot.b)
        p_P = sheet_origin_in_desk(case["pose_R"], case["r_RP"])
        A, _ = contact_system(case["pose_R"], p_P, wheels, on_sheet, robot.c, case["w"])
        assert np.all(np.linalg.matrix_rank(A) == 6)
        _, residual = contact_solve(case["pose_R"], p_P, wheels, on_sheet, robot.c, case["w"])
        speed = robot.c * np.abs(case["w"]).max(axis=-1)
        assert np.all(residual <= 1e-12 * speed)


# KINEMATICS.md §9: (th_R, r_RP, w, robot, paper@R, f-form, P in U) for a, b, c = 2, 1, 0.5
REFERENCE = [
    (0.0, (0, 0), (0, 0, 1, 1), (0.5, 0, 0), (0.5, 0), (0.5, 0, 0), (0.5, 0)),
    (0.0, (1, -2), (0, 1, 0, 1), (0.25, 0.5, 0.25), (0, 1), (0, 1, 0), (0, 1)),
    (math.pi / 2, (3, 1), (1, 0, 1, 0), (0.25, -0.5, -0.25), (0, -1), (0, -1, 0), (1, 0)),
    (0.0, (1.5, 0.5), (1, 0, 0, 0), (0, 0, 0), (-0.25, -0.5), (-0.375, -0.125, 0.25),
     (-0.375, -0.125)),
    (0.5, (-1, 2), (0, 0, 0, 1), (0.25, 0.5, 0.25), (0.25, 0.5), (-0.25, 0.25, 0.25),
     (-0.339252, 0.0995393)),
    (1.0, (0.7, -0.3), (1, 1, 1, 1), (0.5, 0, 0), (0, 0), (0, 0, 0), (0, 0)),
    (0.0, (2, 1), (0, 1, 0, 0), (0, 0, 0), (-0.25, 0.5), (0, 0, -0.25), (0, 0)),
]  # fmt: skip


@pytest.mark.parametrize("row", REFERENCE, ids=[f"vector{i + 1}" for i in range(len(REFERENCE))])
def test_independent_model_reproduces_reference_table(row: tuple) -> None:
    th, r_RP, w, robot_xi, paper_at_R, f_form, p_in_U = row
    pose_R = np.array([0.3, -0.2, th])
    got = independent_twists(2.0, 1.0, 0.5, pose_R, np.array(r_RP, float), np.array(w, float))
    assert got["residual"] < 1e-12
    np.testing.assert_allclose(got["robot"], robot_xi, atol=1e-6)
    np.testing.assert_allclose(got["sheet_at_R"][:2], paper_at_R, atol=1e-6)
    np.testing.assert_allclose(got["sheet_at_P"], f_form, atol=1e-6)
    np.testing.assert_allclose(got["sheet_desk"][:2], p_in_U, atol=1e-6)


def _parallel_park_independent(d: float, d2: float) -> tuple[Array, Array]:
    """KINEMATICS.md §9 finite-time parallel park, integrated with the contact ODE."""
    a, b, c, T = 2.0, 1.0, 0.5, 0.6
    y = np.array([[0.0, 0.0, 0.0, 0.7, -0.4, 0.3]])
    phases = [((1, 0, 1, 0), T), ((1, 1, 1, 1), d / c), ((0, 1, 0, 1), T), ((1, 1, 1, 1), d2 / c)]
    for w, t in phases:
        ww = np.array([w], float) * np.sign(t)
        y = integrate_rk4(a, b, c, y, ww, np.array([abs(t)]), 400)
    return y[0, :3], y[0, 3:] - np.array([0.7, -0.4, 0.3])


def test_independent_model_reproduces_reference_parallel_park() -> None:
    robot, sheet = _parallel_park_independent(0.0, -0.298876)
    np.testing.assert_allclose(robot, [0.0, -0.022458, 0.0], atol=1e-6)
    np.testing.assert_allclose(sheet, 0.0, atol=1e-10)
    phi = 0.15
    robot, sheet = _parallel_park_independent(-0.5, -(2 * math.sin(phi) - 0.5 * math.cos(phi)))
    np.testing.assert_allclose(robot, [0.0, 0.052261, 0.0], atol=1e-6)
    np.testing.assert_allclose(sheet, 0.0, atol=1e-10)


# ------------------------------------------------------------------------------------------
# Forward kinematics of the module against the independent model


def test_forward_kinematics_match_independent_model() -> None:
    for robot, case in CASES:
        ref = independent_twists(robot.a, robot.b, robot.c, case["pose_R"], case["r_RP"], case["w"])
        w, r_RP, pose_R = case["w"], case["r_RP"], case["pose_R"]
        s = magnitude(robot, w, r_RP)
        _close(kin.robot_twist(robot, w), ref["robot"], s)
        _close(kin.robot_twist_relative_to_sheet(robot, w), ref["robot_rel_sheet"], s)
        _close(kin.sheet_twist_at_robot(robot, w), ref["sheet_at_R"], s)
        _close(kin.sheet_twist_at_origin(robot, w, r_RP), ref["sheet_at_P"], s)
        _close(np.einsum("...ij,...j->...i", kin.f_matrix(robot, r_RP), w), ref["sheet_at_P"], s)
        _close(kin.sheet_velocity_in_desk(robot, w, pose_R, r_RP), ref["sheet_desk"], s)


def test_f_matrix_columns_match_independent_unit_wheel_responses() -> None:
    for robot, case in CASES:
        wheels, on_sheet = dual_drive_wheels(robot.a, robot.b)
        ref = independent_f_matrix(wheels, on_sheet, robot.c, case["pose_R"], case["r_RP"])
        got = kin.f_matrix(robot, case["r_RP"])
        scale = robot.c * (1 + (robot.a + np.abs(case["r_RP"]).max()) / robot.b)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * scale)


def test_f_matrix_factors_as_D_times_H_at_the_robot_centre() -> None:
    H = np.array([[-1, -1, 1, 1], [-1, 1, -1, 1], [1, -1, -1, 1]], float)
    np.testing.assert_allclose(H @ H.T, 4 * np.eye(3))
    for robot, case in CASES[:10]:
        wheels, on_sheet = dual_drive_wheels(robot.a, robot.b)
        ref = independent_f_matrix(wheels, on_sheet, robot.c, case["pose_R"][:1], np.zeros((1, 2)))
        a, b, c = robot.a, robot.b, robot.c
        D = np.diag([c / 2, a * c / (2 * b), c / (2 * b)])
        np.testing.assert_allclose(ref[0], D @ H, atol=1e-12 * c * (1 + a / b + 1 / b))
        np.testing.assert_allclose(kin.f_matrix(robot, np.zeros(2)), D @ H, atol=1e-15)


def test_r_RP_of_shape_matches_hand_computation() -> None:
    rng = np.random.default_rng(5)
    pose_R = np.column_stack([rng.uniform(-1, 1, (2000, 2)), rng.uniform(-3, 3, 2000)])
    pose_P = np.column_stack([rng.uniform(-1, 1, (2000, 2)), rng.uniform(-3, 3, 2000)])
    T_robot_sheet = pose_of_sheet_in_robot(pose_R, pose_P)
    T_sheet_robot = se2.inverse(T_robot_sheet)
    np.testing.assert_allclose(kin.r_RP_of(T_sheet_robot), T_robot_sheet[:, :2], atol=1e-14)


# ------------------------------------------------------------------------------------------
# The exact step against a fine RK4 integration of the contact ODE


def test_exact_step_matches_rk4_integration_of_contact_model() -> None:
    """``step`` against RK4 with n and 2n steps.

    The tolerance is not a guess: for a 4th-order method the error of the 2n-step result is
    about |y_2n - y_n| / 15 (Richardson). We require the module to be within 10x that estimate
    (plus rounding), and the estimate itself to be small, so the test is neither loose nor vacuous.
    Durations are chosen so no body turns more than 2 rad, keeping h * Om <= 0.025.
    """
    n = 80
    rng = np.random.default_rng(77)
    per_case = [
        (
            robot,
            case,
            rng.uniform(-math.pi, math.pi, len(case["w"])),
            rng.uniform(0.05, 2, len(case["w"])),
        )
        for robot, case in CASES
    ]
    geometry = np.concatenate(
        [
            np.tile([robot.a, robot.b, robot.c], (len(case["w"]), 1))
            for robot, case, _, _ in per_case
        ]
    )
    a, b, c = geometry.T
    y0s, ts, gots, travels = [], [], [], []
    for robot, case, dth, t_max in per_case:
        pose_R, r_RP, w = case["pose_R"], case["r_RP"], case["w"]
        pose_P = np.column_stack([sheet_origin_in_desk(pose_R, r_RP), pose_R[:, 2] + dth])
        ref = independent_twists(robot.a, robot.b, robot.c, pose_R, r_RP, w)
        rate = np.maximum(np.abs(ref["robot"][:, 2]), np.abs(ref["sheet_desk"][:, 2]))
        t = np.minimum(t_max, 2.0 / np.maximum(rate, 1e-9))
        T_sheet_robot = se2.inverse(pose_of_sheet_in_robot(pose_R, pose_P))
        T_desk_robot_t, T_sheet_robot_t = kin.step(robot, pose_R, T_sheet_robot, w, t)
        T_desk_sheet_t = se2.compose(T_desk_robot_t, se2.inverse(T_sheet_robot_t))
        y0s.append(np.column_stack([pose_R, pose_P]))
        ts.append(t)
        gots.append(np.column_stack([T_desk_robot_t, T_desk_sheet_t]))
        # distance travelled, so that the bound is relative
        travels.append((np.abs(ref["robot"]).max(-1) + np.abs(ref["sheet_desk"]).max(-1)) * t)
    y0, t, got = np.concatenate(y0s), np.concatenate(ts), np.concatenate(gots)
    travel = np.concatenate(travels) + 1e-3
    w = np.concatenate([case["w"] for _, case in CASES])
    y_n = integrate_rk4(a, b, c, y0, w, t, n)
    y_2n = integrate_rk4(a, b, c, y0, w, t, 2 * n)
    estimate = np.abs(y_2n - y_n).max(-1) / 15.0
    assert np.all(estimate <= 1e-7 * travel), estimate.max()
    err = np.abs(got - y_2n).max(-1)
    bad = err > 10 * estimate + 1e-12 * travel
    assert not np.any(bad), (
        f"a, b, c {geometry[bad][0]}, w {w[bad][0]}, t {t[bad][0]}: "
        f"step {got[bad][0]}, rk4 {y_2n[bad][0]}"
    )


def _exp_by_series(xi: Array, terms: int = 30) -> Array:
    """SE(2) exponential from the Taylor series of the 3 x 3 twist matrix (for |theta| <= 0.1)."""
    M = np.zeros((*xi.shape[:-1], 3, 3))
    M[..., 0, 1], M[..., 1, 0] = -xi[..., 2], xi[..., 2]
    M[..., 0, 2], M[..., 1, 2] = xi[..., 0], xi[..., 1]
    term = np.broadcast_to(np.eye(3), M.shape).copy()
    total = term.copy()
    for k in range(1, terms):
        term = term @ M / k
        total = total + term
    return np.stack([total[..., 0, 2], total[..., 1, 2], xi[..., 2]], -1)


def test_step_exponential_keeps_full_precision_for_small_turns() -> None:
    """Nearly straight segments are the common case (carry, slide, centre). The closed form
    ``(1 - cos t) / t`` cancels catastrophically for small t, so the exponential must not use it
    there; the series of the twist matrix is an independent reference."""
    rng = np.random.default_rng(31)
    theta = np.concatenate([np.logspace(-9, -1, 400), -np.logspace(-9, -1, 400)])
    xi = np.column_stack([rng.uniform(-1, 1, (len(theta), 2)), theta])
    got = se2.exp(xi)
    np.testing.assert_allclose(got, _exp_by_series(xi), rtol=0, atol=1e-15)


def test_step_with_zero_duration_and_zero_speed_is_identity() -> None:
    robot, case = CASES[1]
    T_sheet_robot = se2.inverse(np.column_stack([case["r_RP"], case["th_SR"]]))
    out_R, out_S = kin.step(robot, case["pose_R"], T_sheet_robot, case["w"], 0.0)
    np.testing.assert_allclose(out_R, case["pose_R"], atol=1e-15)
    np.testing.assert_allclose(out_S, T_sheet_robot, atol=1e-15)
    out_R, out_S = kin.step(robot, case["pose_R"], T_sheet_robot, np.zeros(4), 3.0)
    np.testing.assert_allclose(out_R, case["pose_R"], atol=1e-15)
    np.testing.assert_allclose(out_S, T_sheet_robot, atol=1e-15)


# ------------------------------------------------------------------------------------------
# Inverse kinematics


def _random_sheet_twists(robot: Robot, rng: np.random.Generator, m: int) -> Array:
    """Sheet twists at R reachable with wheel speeds of order 1 rad/s."""
    c, a, b = robot.c, robot.a, robot.b
    return rng.normal(size=(m, 3)) * np.array([c, a * c / b, c / b])


def test_least_norm_wheel_speeds_reproduce_the_requested_twist() -> None:
    rng = np.random.default_rng(11)
    for robot, case in CASES:
        xi_R = _random_sheet_twists(robot, rng, len(case["w"]))
        lam = rng.uniform(-5, 5, len(xi_R))
        w_star = kin.least_norm_wheel_speeds(robot, xi_R)
        for w in (w_star, kin.least_norm_wheel_speeds(robot, xi_R, lam)):
            ref = independent_twists(robot.a, robot.b, robot.c, case["pose_R"], case["r_RP"], w)
            _close(ref["sheet_at_R"], xi_R, magnitude(robot, w, case["r_RP"]))
        # minimum norm: orthogonal to the independent model's null space of the sheet map
        wheels, on_sheet = dual_drive_wheels(robot.a, robot.b)
        F = independent_f_matrix(wheels, on_sheet, robot.c, case["pose_R"][:1], case["r_RP"][:1])
        _, s, vt = np.linalg.svd(F[0])
        assert s[-1] > 1e-9 * s[0]
        null = vt[-1]
        np.testing.assert_allclose(np.abs(null), 0.5, atol=1e-12)
        np.testing.assert_allclose(w_star @ null, 0.0, atol=1e-12 * np.abs(w_star).max())


def test_adding_the_null_space_moves_only_the_robot() -> None:
    for robot, case in CASES:
        lam = case["w"][:, 0]
        w = lam[:, None] * np.ones(4)
        ref = independent_twists(robot.a, robot.b, robot.c, case["pose_R"], case["r_RP"], w)
        speed = robot.c * np.abs(lam) + 1e-300
        assert np.all(np.abs(ref["sheet_desk"]).max(-1) <= 1e-12 * speed / min(1.0, robot.b))
        expected = np.column_stack([robot.c * lam, np.zeros_like(lam), np.zeros_like(lam)])
        _close(ref["robot"], expected, magnitude(robot, w))
        np.testing.assert_allclose(kin.NULL_SPACE, np.ones(4))


def test_sheet_velocity_request_round_trip_through_independent_model() -> None:
    rng = np.random.default_rng(12)
    for robot, case in CASES:
        m = len(case["w"])
        v = rng.normal(size=(m, 3)) * np.array([robot.c, robot.c, robot.c / robot.b])
        w = kin.wheel_speeds_for_sheet_velocity(robot, case["pose_R"], case["r_RP"], v)
        ref = independent_twists(robot.a, robot.b, robot.c, case["pose_R"], case["r_RP"], w)
        _close(ref["sheet_desk"], v, magnitude(robot, w, case["r_RP"]))


def test_three_pattern_decomposition_sums_to_the_request() -> None:
    rng = np.random.default_rng(13)
    names = set(kin.PATTERNS)
    for robot, case in CASES[:8]:
        for i in range(8):
            pose_R, r_RP = case["pose_R"][i], case["r_RP"][i]
            v = rng.normal(size=3) * np.array([robot.c, robot.c, robot.c / robot.b])
            parts = kin.three_pattern_decomposition(robot, pose_R, r_RP, v)
            assert len(parts) == 3 and {n for n, _ in parts} <= names
            total = np.zeros(3)
            for _, w in parts:
                total += independent_twists(robot.a, robot.b, robot.c, pose_R, r_RP, w)[
                    "sheet_desk"
                ]
            np.testing.assert_allclose(total, v, rtol=0, atol=1e-10 * np.abs(v).max())


def test_three_pattern_decomposition_takes_the_smallest_effort() -> None:
    """The promise: of every triple of W that can produce the request, the least L1 effort.

    Each pattern's sheet velocity comes from the independent contact model; the effort of the
    returned decomposition must equal the brute-force minimum and, on these requests, be
    strictly below the largest, so that a reversed comparison fails.
    """
    rng = np.random.default_rng(21)
    names = list(kin.PATTERNS)
    strictly_smaller = 0
    for robot, case in CASES[:6]:
        for i in range(6):
            pose_R, r_RP = case["pose_R"][i], case["r_RP"][i]
            v = rng.normal(size=3) * np.array([robot.c, robot.c, robot.c / robot.b])
            G = {
                n: independent_twists(robot.a, robot.b, robot.c, pose_R, r_RP, kin.PATTERNS[n])[
                    "sheet_desk"
                ]
                for n in names
            }
            efforts = []
            for triple in itertools.combinations(names, 3):
                A = np.stack([G[n] for n in triple], axis=1)
                if abs(np.linalg.det(A)) < 1e-9 * float(np.abs(A).max()) ** 3:
                    continue
                alpha = np.linalg.solve(A, v)
                pairs = zip(alpha, triple, strict=True)
                efforts.append(sum(abs(a) * np.abs(kin.PATTERNS[n]).sum() for a, n in pairs))
            parts = kin.three_pattern_decomposition(robot, pose_R, r_RP, v)
            got = sum(float(np.abs(w).sum()) for _, w in parts)
            assert got == pytest.approx(min(efforts), rel=1e-9)
            strictly_smaller += got < max(efforts) * (1 - 1e-6)
    assert strictly_smaller == 36


def test_translation_mode_is_exact_only_along_signed_pattern_directions() -> None:
    rng = np.random.default_rng(14)
    robot = Robot()
    speed = 2.0
    for _ in range(50):
        pose_R = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-3, 3)])
        r_RP = rng.uniform(-0.2, 0.2, 2)
        for name, pattern in kin.PATTERNS.items():
            for sign in (1, -1):
                w = sign * speed * pattern
                v = independent_twists(robot.a, robot.b, robot.c, pose_R, r_RP, w)["sheet_desk"]
                dt = rng.uniform(0.1, 1.0)
                chosen = kin.translation_mode_step(robot, pose_R, r_RP, v * dt, speed)
                assert chosen.residual <= 1e-12, (name, sign, chosen)
                got = independent_twists(
                    robot.a, robot.b, robot.c, pose_R, r_RP, chosen.wheel_speeds
                )["sheet_desk"]
                np.testing.assert_allclose(got * chosen.duration, v * dt, atol=1e-12)
        # a generic request is not along any of the 14 directions
        v = rng.normal(size=3) * np.array([robot.c, robot.c, robot.c / robot.b])
        assert kin.translation_mode_step(robot, pose_R, r_RP, v, speed).residual > 1e-6


# ------------------------------------------------------------------------------------------
# Side-drag mode


def test_side_drag_a_rolls_only_when_each_side_spins_together() -> None:
    rng = np.random.default_rng(21)
    for robot, case in CASES:
        wheels, on_sheet = side_drag_a_wheels(robot.a, robot.b)
        pose_R, r_RP, w = case["pose_R"], case["r_RP"], case["w"].copy()
        p_P = sheet_origin_in_desk(pose_R, r_RP)
        _, residual = contact_solve(pose_R, p_P, wheels, on_sheet, robot.c, w)
        # Independent lower bound: the desk pair alone leaves a residual of c|w1 - w3| / sqrt 2
        # (and likewise the sheet pair), since both wheels of a pair must have the same speed.
        mismatch = np.hypot(w[:, 0] - w[:, 2], w[:, 1] - w[:, 3])
        np.testing.assert_allclose(
            residual,
            robot.c * mismatch / math.sqrt(2),
            rtol=1e-9,
            atol=1e-12 * magnitude(robot, w).max(),
        )
        for i in range(len(w)):
            if mismatch[i] > 0:
                with pytest.raises(InvalidValueError):
                    kin.side_drag_a(robot, w[i])
            else:  # the special rows of random_cases that spin each side together
                kin.side_drag_a(robot, w[i])
        # consistent wheel speeds: the module matches the contact solve
        w[:, 2], w[:, 3] = w[:, 0], w[:, 1]
        x, residual = contact_solve(pose_R, p_P, wheels, on_sheet, robot.c, w)
        assert np.all(residual <= 1e-12 * robot.c * np.abs(w).max(-1))
        robot_xi, sheet_xi = kin.side_drag_a(robot, w)
        ref_robot = np.column_stack([to_robot_axes(pose_R, x[:, 0:2]), x[:, 2]])
        _close(robot_xi, ref_robot, magnitude(robot, w, r_RP))
        # neither body turns, so the sheet twist is the same at every point: check it at P and
        # at a random other sheet point
        assert np.all(np.abs(x[:, 5]) <= 1e-12 * robot.c * np.abs(w).max(-1) / robot.b)
        _close(
            sheet_xi,
            np.column_stack([to_robot_axes(pose_R, x[:, 3:5]), x[:, 5]]),
            magnitude(robot, w, r_RP),
        )
        q = p_P + rng.normal(size=p_P.shape)
        v_q = x[:, 3:5] + x[:, 5:6] * _perp(q - p_P)
        _close(sheet_xi[:, :2], to_robot_axes(pose_R, v_q), magnitude(robot, w, r_RP))


def _printed_eq13(robot: Robot, w: Array) -> Array:
    """Seed paper eq (13), as printed: robot twist at R in side-drag mode."""
    a, b, c = robot.a, robot.b, robot.c
    return np.stack(
        [c / 2 * (w[..., 0] + w[..., 2]), a * c / (2 * b) * (w[..., 0] - w[..., 2]),
         -c / (2 * b) * (w[..., 0] - w[..., 2])], -1,
    )  # fmt: skip


def _printed_eq14(robot: Robot, r_RP: Array) -> Array:
    """Seed paper eq (14), as printed (the (x_p, y_p) terms have the wrong sign)."""
    a, b, c = robot.a, robot.b, robot.c
    k = c / (2 * b)
    xp, yp = r_RP[..., 0], r_RP[..., 1]
    one = np.ones_like(xp)
    rows = [
        [c / 2 - k * yp, -c / 2 + k * yp, c / 2 + k * yp, -c / 2 - k * yp],
        [a * k + k * xp, a * k - k * xp, -k * xp - a * k, k * xp - a * k],
        [-k * one, k * one, k * one, -k * one],
    ]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def _kinematics_md_eq14(robot: Robot, r_RP: Array) -> Array:
    """KINEMATICS.md §7, corrected eq (14), transcribed as a fixture."""
    a, b, c = robot.a, robot.b, robot.c
    k = c / (2 * b)
    xp, yp = r_RP[..., 0], r_RP[..., 1]
    f1 = [c / 2 + k * yp, a * k - k * xp, -k + 0 * xp]
    f2 = [-c / 2 - k * yp, a * k + k * xp, k + 0 * xp]
    f3 = [c / 2 - k * yp, -a * k + k * xp, k + 0 * xp]
    f4 = [-c / 2 + k * yp, -a * k - k * xp, -k + 0 * xp]
    return np.stack([np.stack(f, -1) for f in (f1, f2, f3, f4)], -1)


def test_side_drag_b_matches_corrected_eq14_and_not_the_printed_one() -> None:
    for robot, case in CASES:
        wheels, on_sheet = side_drag_b_wheels(robot.a, robot.b)
        pose_R, r_RP = case["pose_R"], case["r_RP"]
        ref = independent_f_matrix(wheels, on_sheet, robot.c, pose_R, r_RP)
        atol = 1e-12 * robot.c * (1 + (robot.a + np.abs(r_RP).max()) / robot.b)
        np.testing.assert_allclose(kin.side_drag_b_f_matrix(robot, r_RP), ref, rtol=0, atol=atol)
        np.testing.assert_allclose(_kinematics_md_eq14(robot, r_RP), ref, rtol=0, atol=atol)
        # every (x_p, y_p) term of the printed (14) has the wrong sign: the error is exactly
        # twice those terms, so it vanishes only at r_RP = 0
        err = np.abs(_printed_eq14(robot, r_RP) - ref)[..., :2, :].max(axis=(-1, -2))
        k = robot.c / (2 * robot.b)
        np.testing.assert_allclose(err, 2 * k * np.abs(r_RP).max(-1), rtol=1e-9)
        # printed eq (13) is the robot twist of reading B (desk axle 1, 3 at x = +a) ...
        p_P = sheet_origin_in_desk(pose_R, r_RP)
        x, _ = contact_solve(pose_R, p_P, wheels, on_sheet, robot.c, case["w"])
        ref_robot = np.column_stack([to_robot_axes(pose_R, x[:, 0:2]), x[:, 2]])
        _close(_printed_eq13(robot, case["w"]), ref_robot, magnitude(robot, case["w"], r_RP))
        # ... and not of reading A, where the robot never turns
        turning = case["w"][:, 0] != case["w"][:, 2]
        assert np.all(np.abs(_printed_eq13(robot, case["w"])[turning, 2]) > 0)


# ------------------------------------------------------------------------------------------
# The seed paper's printed eq (9): a regression fixture that must disagree


def printed_eq9(robot: Robot, r_RP: Array) -> Array:
    """Seed paper eq (9) exactly as printed (f2 has two sign errors). Shape (..., 3, 4)."""
    a, b, c = robot.a, robot.b, robot.c
    k = c / (2 * b)
    xp, yp = r_RP[..., 0], r_RP[..., 1]
    one = np.ones_like(xp)
    rows = [
        [-c / 2 - k * yp, -c / 2 + k * yp, c / 2 + k * yp, c / 2 - k * yp],
        [k * xp - a * k, k * xp + a * k, -k * xp - a * k, k * xp + a * k],
        [k * one, k * one, -k * one, k * one],
    ]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def test_printed_eq9_disagrees_with_independent_model_and_module() -> None:
    for robot, case in CASES:
        ref = independent_twists(robot.a, robot.b, robot.c, case["pose_R"], case["r_RP"], case["w"])
        w, r_RP = case["w"], case["r_RP"]
        printed = np.einsum("...ij,...j->...i", printed_eq9(robot, r_RP), w)
        k = robot.c / (2 * robot.b)
        # f1, f3, f4 are right; f2 is off by (0, 2k x_p, 2k): the sheet's rate is always wrong
        np.testing.assert_allclose(printed[:, 2] - ref["sheet_at_P"][:, 2], 2 * k * w[:, 1])
        np.testing.assert_allclose(
            printed[:, 1] - ref["sheet_at_P"][:, 1],
            2 * k * r_RP[:, 0] * w[:, 1],
            atol=1e-12 * robot.c * (1 + np.abs(r_RP).max() / robot.b) * 6,
        )
        module = np.einsum("...ij,...j->...i", kin.f_matrix(robot, r_RP), w)
        generic = np.abs(w[:, 1]) > 1e-3
        assert np.all(np.abs(module - printed)[generic, 2] > 1e-3 * k)
        # eq (11) holds with the corrected f2 and fails with the printed one
        F = kin.f_matrix(robot, r_RP)
        P = printed_eq9(robot, r_RP)
        eq11 = np.broadcast_to([0.0, robot.a * robot.c / robot.b, 0.0], F[..., 1].shape)
        np.testing.assert_allclose(F[..., 1] + F[..., 3], eq11, rtol=0, atol=1e-15)
        assert np.all(np.abs((P[..., 1] + P[..., 3])[..., 2] - robot.c / robot.b) < 1e-12)


LETTER = (0.2794, 0.2159)  # sheet length along the robot's heading, width [m]


def feasible_shapes(robot: Robot, n: int) -> Array:
    """Sheet-centre offsets r_RP (sheet aligned with the robot) with both hands on the sheet and
    both feet off it, on an n x n grid."""
    length, width = LETTER
    xs = np.linspace(-0.4, 0.4, n)
    X, Y = np.meshgrid(xs, xs)
    r = np.column_stack([X.ravel(), Y.ravel()])
    wheels, _ = dual_drive_wheels(robot.a, robot.b)
    inside = np.stack(
        [
            (np.abs(wheels[i, 0] - r[:, 0]) < length / 2)
            & (np.abs(wheels[i, 1] - r[:, 1]) < width / 2)
            for i in range(4)
        ],
        -1,
    )
    keep = inside[:, 0] & inside[:, 1] & ~inside[:, 2] & ~inside[:, 3]
    return r[keep]


def printed_eq9_worst_errors(robot: Robot, n: int = 81) -> dict[str, float]:
    """Worst relative error of the sheet centre's linear velocity (printed vs independent) over the
    feasible shapes of a letter sheet, for each pattern of W that uses wheel 2."""
    r_RP = feasible_shapes(robot, n)
    pose_R = np.zeros((len(r_RP), 3))
    out = {}
    for name in ("translate-left", "sheet-turn-right"):
        w = kin.PATTERNS[name]
        ref = independent_twists(robot.a, robot.b, robot.c, pose_R, r_RP, w)["sheet_at_P"]
        printed = np.einsum("...ij,...j->...i", printed_eq9(robot, r_RP), w)
        rel = np.linalg.norm(printed[:, :2] - ref[:, :2], axis=-1) / np.linalg.norm(
            ref[:, :2], axis=-1
        )
        out[name] = float(rel.max())
    return out


def test_printed_eq9_worst_velocity_error_on_the_default_robot() -> None:
    """The printed f2 is wrong by far more than a rounding: with the sheet centre as origin,
    'translate-left' (0,w,0,w) has a relative velocity error of x_p / a and 'sheet-turn-right'
    (0,w,0,0) one of 2|x_p| / |P - Q1| (Q1 the hand-1 contact). Check those closed forms on the
    independent model and that the worst is well above 45 %."""
    robot = Robot()
    r_RP = feasible_shapes(robot, 81)
    assert len(r_RP) > 100
    worst = printed_eq9_worst_errors(robot)
    q1 = np.array([robot.a, robot.b])
    assert worst["translate-left"] == pytest.approx(np.abs(r_RP[:, 0]).max() / robot.a, rel=1e-9)
    expected_turn = (2 * np.abs(r_RP[:, 0]) / np.linalg.norm(r_RP - q1, axis=-1)).max()
    assert worst["sheet-turn-right"] == pytest.approx(expected_turn, rel=1e-9)
    assert min(worst.values()) > 0.45


# ------------------------------------------------------------------------------------------
# The maneuvers' closed forms (KINEMATICS.md §6) against the contact ODE


def _run_independent(
    robots: Sequence[Robot], schedules: Sequence[Sequence], sheet_start: Array, n: int
) -> Array:
    """Integrate the contact ODE through one schedule per case (all of the same length), each
    from the robot at the origin, heading 0: returns (cases, 6) final robot and sheet poses."""
    a = np.array([r.a for r in robots])
    b = np.array([r.b for r in robots])
    c = np.array([r.c for r in robots])
    y = np.column_stack([np.zeros((len(robots), 3)), sheet_start])
    for k in range(len(schedules[0])):
        w = np.array([sched[k].wheel_speeds for sched in schedules], dtype=float)
        t = np.array([sched[k].duration for sched in schedules])
        y = integrate_rk4(a, b, c, y, w, t, n)
    return y


def _maneuver_cases(seed: int, count: int) -> tuple[list[Robot], Array, Array, Array, Array]:
    """Robots, pivot speeds w, pivot durations T (each pivot turns <= 1 rad), centring distances d
    (never 0, so every schedule has the same segments) and sheet start poses."""
    rng = np.random.default_rng(seed)
    robots = [Robot()] + [
        Robot(
            half_length=float(rng.uniform(0.03, 0.2)),
            half_width=float(rng.uniform(0.03, 0.2)),
            wheel_radius=float(rng.uniform(0.005, 0.05)),
        )
        for _ in range(count - 1)
    ]
    w = rng.choice([-1.0, 1.0], count) * rng.uniform(0.5, 5, count)
    T = rng.uniform(0.1, 1.0, count) * np.array([2 * r.b / r.c for r in robots]) / np.abs(w)
    d = rng.choice([-1.0, 1.0], count) * rng.uniform(0.01, 0.1, count)
    sheet = np.column_stack([rng.uniform(-0.3, 0.3, (count, 2)), rng.uniform(-3, 3, count)])
    return robots, w, T, d, sheet


def _check_net(got: Array, robot_net: Array, sheet_start: Array, sheet_shift: Array) -> None:
    """Nets in the robot's starting axes, which are the desk axes here (robot at the origin)."""
    np.testing.assert_allclose(got[:, :3], robot_net, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[:, 3:] - sheet_start, sheet_shift, rtol=0, atol=1e-9)


def test_parallel_park_closed_form_matches_contact_ode() -> None:
    robots, w, T, d, sheet = _maneuver_cases(41, 200)
    for d2 in (None, 0.013):
        args = list(zip(robots, w, T, d, strict=True))
        schedules = [maneuvers.parallel_park(r, *x, d2=d2) for r, *x in args]
        nets = [maneuvers.parallel_park_net(r, *x, d2=d2) for r, *x in args]
        got = _run_independent(robots, schedules, sheet, 100)
        _check_net(got, np.array([n[0] for n in nets]), sheet, np.array([n[1] for n in nets]))
        if d2 is None:  # the default d2 makes the shift purely sideways
            np.testing.assert_allclose(got[:, 0], 0.0, atol=1e-9)


def test_sweep_closed_form_matches_contact_ode() -> None:
    robots, w, T, d, sheet = _maneuver_cases(42, 200)
    for mirrored in (False, True):
        args = list(zip(robots, w, T, d, strict=True))
        schedules = [maneuvers.sweep(r, *x, mirrored=mirrored) for r, *x in args]
        nets = [maneuvers.sweep_net(r, *x, mirrored=mirrored) for r, *x in args]
        got = _run_independent(robots, schedules, sheet, 100)
        _check_net(got, np.array([n[0] for n in nets]), sheet, np.array([n[1] for n in nets]))


def test_sheet_parallel_park_closed_form_matches_contact_ode() -> None:
    robots, w, _, d, sheet = _maneuver_cases(43, 200)
    for psi in (0.4, -0.3):
        args = list(zip(robots, np.abs(w), 2 * d, strict=True))
        schedules = [maneuvers.sheet_parallel_park(r, ww, psi, s) for r, ww, s in args]
        shift = np.array([maneuvers.sheet_parallel_park_net(r, psi, s) for r, _, s in args])
        got = _run_independent(robots, schedules, sheet, 100)
        _check_net(got, np.zeros((len(robots), 3)), sheet, shift)
