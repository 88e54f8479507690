"""Maneuvers: the net effect of the generated schedules, run with kinematics.step, against the
closed forms of KINEMATICS.md §6 on seeded random parameters and robots."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import desk_sheet, step
from mobipulator.maneuvers import (
    centre,
    parallel_park,
    parallel_park_net,
    sheet_parallel_park,
    sheet_parallel_park_net,
    sweep,
    sweep_net,
)
from mobipulator.robot import Robot
from mobipulator.schedule import Segment


def run(robot: Robot, T: np.ndarray, S: np.ndarray, segments: tuple[Segment, ...]) -> tuple:
    for s in segments:
        T, S = step(robot, T, S, s.wheel_speeds, s.duration)
    return T, S


def random_robot(rng: np.random.Generator) -> Robot:
    return Robot(
        half_length=float(rng.uniform(0.03, 0.1)),
        half_width=float(rng.uniform(0.02, 0.08)),
        wheel_radius=float(rng.uniform(0.005, 0.03)),
    )


def random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    T = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi)])
    S = np.array([*rng.uniform(-0.2, 0.2, 2), rng.uniform(-math.pi, math.pi)])
    return T, S


def in_start_axes(T0: np.ndarray, X0: np.ndarray, X1: np.ndarray) -> np.ndarray:
    """Translation of X from X0 to X1 in the axes of T0, and X's rotation."""
    d = se2.apply_inverse(T0, X1[:2]) - se2.apply_inverse(T0, X0[:2])
    return np.array([d[0], d[1], X1[2] - X0[2]])


CASES = 40


@pytest.mark.parametrize("seed", range(CASES))
def test_parallel_park_net(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    robot = random_robot(rng)
    w = float(rng.choice([-1, 1]) * rng.uniform(0.5, 6))
    T_ph = float(rng.uniform(0.1, 2.0))
    d = float(rng.uniform(-0.05, 0.05))
    d2 = None if seed % 2 else float(rng.uniform(-0.05, 0.05))
    T0, S0 = random_state(rng)
    T1, S1 = run(robot, T0, S0, parallel_park(robot, w, T_ph, d, d2))
    robot_net, sheet_net = parallel_park_net(robot, w, T_ph, d, d2)
    np.testing.assert_allclose(se2.relative(T0, T1), robot_net, atol=1e-12)
    np.testing.assert_allclose(desk_sheet(T1, S1), desk_sheet(T0, S0), atol=1e-12)
    np.testing.assert_array_equal(sheet_net, np.zeros(3))
    # The closed form of §6, written out here.
    phi = robot.c * w * T_ph / (2 * robot.b)
    dd2 = -(2 * robot.b * math.sin(phi) + d * math.cos(phi)) if d2 is None else d2
    b = robot.b
    expected = [
        2 * b * math.sin(phi) + d * math.cos(phi) + dd2,
        -2 * b * (1 - math.cos(phi)) - d * math.sin(phi),
        0.0,
    ]
    np.testing.assert_allclose(robot_net, expected, atol=1e-15)
    if d2 is None:
        assert abs(robot_net[0]) < 1e-15  # a pure sideways shift


def test_parallel_park_reference_values() -> None:
    """KINEMATICS.md §9, finite time."""
    robot = Robot(half_length=2.0, half_width=1.0, wheel_radius=0.5)
    T0 = np.zeros(3)
    S0 = se2.inverse([0.7, -0.4, 0.3])  # sheet at (0.7, -0.4, 0.3) with the robot at the origin
    T1, S1 = run(robot, T0, S0, parallel_park(robot, 1.0, 0.6, 0.0, -0.298876))
    np.testing.assert_allclose(T1, [0.0, -0.022458, 0.0], atol=1e-6)
    np.testing.assert_allclose(desk_sheet(T1, S1), [0.7, -0.4, 0.3], atol=1e-12)
    T1, _ = run(robot, T0, S0, parallel_park(robot, 1.0, 0.6, -0.5))
    assert T1[1] == pytest.approx(0.052261, abs=1e-6)
    assert abs(T1[0]) < 1e-12 and abs(T1[2]) < 1e-12


@pytest.mark.parametrize("mirrored", [False, True])
@pytest.mark.parametrize("seed", range(CASES // 2))
def test_sweep_net(seed: int, mirrored: bool) -> None:
    rng = np.random.default_rng(2000 + seed)
    robot = random_robot(rng)
    w = float(rng.choice([-1, 1]) * rng.uniform(0.5, 6))
    T1 = float(rng.uniform(0.1, 2.0))
    d = float(rng.uniform(-0.05, 0.05))
    T0, S0 = random_state(rng)
    Te, Se = run(robot, T0, S0, sweep(robot, w, T1, d, mirrored=mirrored))
    robot_net, sheet_net = sweep_net(robot, w, T1, d, mirrored=mirrored)
    np.testing.assert_allclose(se2.relative(T0, Te), robot_net, atol=1e-12)
    P0, P1 = desk_sheet(T0, S0), desk_sheet(Te, Se)
    np.testing.assert_allclose(in_start_axes(T0, P0, P1), sheet_net, atol=1e-12)
    # Independent closed form: the robot is centred to (d, 0), then turns by -psi about the
    # wheel-4 contact (d - a, -b) (mirrored: +psi about the wheel-3 contact (d - a, +b)).
    a, b = robot.a, robot.b
    psi = robot.c * w * T1 / (2 * b)
    sgn = -1.0 if mirrored else 1.0
    q = np.array([d - a, -sgn * b])
    ang = -sgn * psi
    p = q + se2.rotation(ang) @ (np.array([d, 0.0]) - q)
    np.testing.assert_allclose(robot_net, [p[0], p[1], ang], atol=1e-15)
    L = d - 2 * a
    np.testing.assert_allclose(
        sheet_net, [L * (1 - math.cos(psi)), sgn * L * math.sin(psi), 0], atol=1e-15
    )


@pytest.mark.parametrize("seed", range(CASES))
def test_sheet_parallel_park_net(seed: int) -> None:
    rng = np.random.default_rng(3000 + seed)
    robot = random_robot(rng)
    w = float(rng.uniform(0.5, 6))
    psi = float(rng.choice([-1, 1]) * rng.uniform(0.01, 0.6))
    s = float(rng.choice([-1, 1]) * rng.uniform(0.005, 0.06))
    T0, S0 = random_state(rng)
    segs = sheet_parallel_park(robot, w, psi, s)
    Te, Se = run(robot, T0, S0, segs)
    np.testing.assert_allclose(Te, T0, atol=1e-15)  # the robot stays still
    P0, P1 = desk_sheet(T0, S0), desk_sheet(Te, Se)
    net = in_start_axes(T0, P0, P1)
    np.testing.assert_allclose(net, sheet_parallel_park_net(robot, psi, s), atol=1e-12)
    np.testing.assert_allclose(net, [s * (1 - math.cos(psi)), s * math.sin(psi), 0.0], atol=1e-12)
    # The first phase turns the sheet by psi.
    _, S1 = run(robot, T0, S0, segs[:1])
    assert desk_sheet(T0, S1)[2] - P0[2] == pytest.approx(psi, abs=1e-12)


def test_centre_moves_robot_not_sheet() -> None:
    robot = Robot(0.06, 0.045, 0.0127)
    T0, S0 = np.array([0.2, 0.3, 0.7]), np.array([-0.1, 0.02, 0.1])
    for dist in (0.03, -0.02):
        segs = centre(robot, dist, 2.0)
        assert len(segs) == 1 and segs[0].duration == pytest.approx(abs(dist) / (robot.c * 2.0))
        T1, S1 = run(robot, T0, S0, segs)
        np.testing.assert_allclose(se2.relative(T0, T1), [dist, 0, 0], atol=1e-15)
        np.testing.assert_allclose(desk_sheet(T1, S1), desk_sheet(T0, S0), atol=1e-15)
    assert centre(robot, 0.0, 2.0) == ()


def test_generators_refuse_bad_parameters() -> None:
    robot = Robot()
    with pytest.raises(InvalidValueError, match="T"):
        parallel_park(robot, 1.0, 0.0)
    with pytest.raises(InvalidValueError, match="w"):
        parallel_park(robot, math.nan, 1.0)
    with pytest.raises(InvalidValueError, match="T1"):
        sweep(robot, 1.0, -1.0)
    with pytest.raises(InvalidValueError, match="speed"):
        centre(robot, 0.01, 0.0)
    with pytest.raises(InvalidValueError, match="distance"):
        centre(robot, math.inf, 1.0)
    with pytest.raises(InvalidValueError, match="w"):
        sheet_parallel_park(robot, -1.0, 0.1, 0.01)
    with pytest.raises(InvalidValueError, match="psi"):
        sheet_parallel_park(robot, 1.0, math.nan, 0.01)
