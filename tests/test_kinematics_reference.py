"""Every reference vector of KINEMATICS.md §9, to 1e-9 (the table itself is printed to 1e-6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.kinematics import (
    NULL_SPACE,
    f_matrix,
    least_norm_wheel_speeds,
    robot_twist,
    sheet_twist_at_origin,
    sheet_twist_at_robot,
    sheet_velocity_in_desk,
    side_drag_a,
    side_drag_b_f_matrix,
    step,
)
from mobipulator.robot import Robot

R = Robot(half_length=2.0, half_width=1.0, wheel_radius=0.5)
p_R = np.array([0.3, -0.2])

# (#, th_R, r_RP, w, robot, paper@R, f-form, P in U)
TABLE = [
    (1, 0.0, (0, 0), (0, 0, 1, 1), (0.5, 0, 0), (0.5, 0), (0.5, 0, 0), (0.5, 0)),
    (2, 0.0, (1, -2), (0, 1, 0, 1), (0.25, 0.5, 0.25), (0, 1), (0, 1, 0), (0, 1)),
    (3, math.pi / 2, (3, 1), (1, 0, 1, 0), (0.25, -0.5, -0.25), (0, -1), (0, -1, 0), (1, 0)),
    (
        4,
        0.0,
        (1.5, 0.5),
        (1, 0, 0, 0),
        (0, 0, 0),
        (-0.25, -0.5),
        (-0.375, -0.125, 0.25),
        (-0.375, -0.125),
    ),
    (
        5,
        0.5,
        (-1, 2),
        (0, 0, 0, 1),
        (0.25, 0.5, 0.25),
        (0.25, 0.5),
        (-0.25, 0.25, 0.25),
        (-0.339252, 0.0995393),
    ),
    (6, 1.0, (0.7, -0.3), (1, 1, 1, 1), (0.5, 0, 0), (0, 0), (0, 0, 0), (0, 0)),
    (7, 0.0, (2, 1), (0, 1, 0, 0), (0, 0, 0), (-0.25, 0.5), (0, 0, -0.25), (0, 0)),
]


@pytest.mark.parametrize("row", TABLE, ids=[f"vector{r[0]}" for r in TABLE])
def test_reference_vector(row: tuple) -> None:
    _, th, r_RP, w, robot, paper_R, fform, p_U = row
    w = np.array(w, dtype=float)
    T_desk_robot = np.array([*p_R, th])
    np.testing.assert_allclose(robot_twist(R, w), robot, atol=1e-9)
    np.testing.assert_allclose(sheet_twist_at_robot(R, w)[:2], paper_R, atol=1e-9)
    np.testing.assert_allclose(sheet_twist_at_origin(R, w, r_RP), fform, atol=1e-9)
    np.testing.assert_allclose(f_matrix(R, np.array(r_RP, float)) @ w, fform, atol=1e-9)
    # The table prints P in U to six significant digits.
    np.testing.assert_allclose(sheet_velocity_in_desk(R, w, T_desk_robot, r_RP)[:2], p_U, atol=1e-6)


def test_vector5_desk_velocity_full_precision() -> None:
    # (-0.25, 0.25) rotated by 0.5 rad, computed here in closed form to full precision.
    c, s = math.cos(0.5), math.sin(0.5)
    expect = (-0.25 * c - 0.25 * s, -0.25 * s + 0.25 * c)
    got = sheet_velocity_in_desk(R, [0, 0, 0, 1], [0.3, -0.2, 0.5], [-1, 2])
    np.testing.assert_allclose(got[:2], expect, atol=1e-12)


def test_printed_f2_would_fail_vector7() -> None:
    k = R.c / (2 * R.b)
    x_p, y_p = 2.0, 1.0
    printed_f2 = np.array([-R.c / 2 + k * y_p, k * x_p + R.a * k, +k])
    assert not np.allclose(printed_f2, f_matrix(R, [x_p, y_p])[:, 1])
    np.testing.assert_allclose(f_matrix(R, [x_p, y_p])[:, 1], [0.0, 0.0, -0.25], atol=1e-12)


def test_f_matrix_structure_at_origin() -> None:
    a, b, c = R.a, R.b, R.c
    D = np.diag([c / 2, a * c / (2 * b), c / (2 * b)])
    H = np.array([[-1, -1, 1, 1], [-1, 1, -1, 1], [1, -1, -1, 1]], dtype=float)
    np.testing.assert_allclose(f_matrix(R, [0.0, 0.0]), D @ H, atol=1e-12)
    np.testing.assert_allclose(f_matrix(R, [0.4, -0.9]) @ NULL_SPACE, 0.0, atol=1e-12)
    sv = np.linalg.svd(f_matrix(R, [0.0, 0.0]), compute_uv=False)
    np.testing.assert_allclose(sorted(sv), sorted([c, a * c / b, c / b]), rtol=1e-12)


def test_inverse_reproduces_twist_and_null_space() -> None:
    rng = np.random.default_rng(7)
    xi = rng.normal(size=(200, 3))
    lam = rng.normal(size=200)
    w = least_norm_wheel_speeds(R, xi, lam)
    np.testing.assert_allclose(sheet_twist_at_robot(R, w), xi, atol=1e-12)
    w0 = least_norm_wheel_speeds(R, xi)
    np.testing.assert_allclose(w0 @ NULL_SPACE, 0.0, atol=1e-12)  # least norm is orthogonal to it
    np.testing.assert_allclose(robot_twist(R, w)[:, 0] - robot_twist(R, w0)[:, 0], R.c * lam)


def test_finite_parallel_park_reference() -> None:
    # KINEMATICS.md §9, finite time: a,b,c = 2,1,0.5, w = 1, T = 0.6, paper at (0.7, -0.4, 0.3).
    T_desk_robot = np.zeros(3)
    T_desk_sheet = np.array([0.7, -0.4, 0.3])
    S = se2.relative(T_desk_sheet, T_desk_robot)

    def run(d: float) -> tuple[np.ndarray, np.ndarray]:
        T, Sh = T_desk_robot, S
        T, Sh = step(R, T, Sh, [1, 0, 1, 0], 0.6)
        T, Sh = step(R, T, Sh, np.sign(d or 1) * NULL_SPACE, abs(d) / R.c)
        T, Sh = step(R, T, Sh, [0, 1, 0, 1], 0.6)
        phi = R.c * 0.6 / (2 * R.b)
        d2 = -(2 * R.b * math.sin(phi) + d * math.cos(phi))
        T, Sh = step(R, T, Sh, np.sign(d2) * NULL_SPACE, abs(d2) / R.c)
        return T, se2.compose(T, se2.inverse(Sh))

    T, P = run(0.0)
    np.testing.assert_allclose(T, [0.0, -0.022458, 0.0], atol=1e-6)
    np.testing.assert_allclose(P, T_desk_sheet, atol=1e-12)
    T, P = run(-0.5)
    np.testing.assert_allclose(T[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(T[1], 0.052261, atol=1e-6)
    np.testing.assert_allclose(P, T_desk_sheet, atol=1e-12)


def test_side_drag_a() -> None:
    robot_xi, sheet_xi = side_drag_a(R, [2.0, 0.5, 2.0, 0.5])
    np.testing.assert_allclose(robot_xi, [1.0, 0, 0])
    np.testing.assert_allclose(sheet_xi, [0.75, 0, 0])
    with pytest.raises(ValueError, match="w1 = w3"):
        side_drag_a(R, [1.0, 0.0, 0.5, 0.0])


def test_side_drag_b_is_the_corrected_eq14() -> None:
    k = R.c / (2 * R.b)
    x_p, y_p = 0.3, -0.7
    F = side_drag_b_f_matrix(R, [x_p, y_p])
    np.testing.assert_allclose(F[:, 0], [R.c / 2 + k * y_p, R.a * k - k * x_p, -k])
    np.testing.assert_allclose(F[:, 3], [-R.c / 2 + k * y_p, -R.a * k - k * x_p, -k])
