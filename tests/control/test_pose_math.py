"""The float SE(2) of the inner loop against mobipulator.se2 and the kinematics."""

from __future__ import annotations

import numpy as np

from mobipulator import se2
from mobipulator.control import pose_math as pm
from mobipulator.kinematics import step
from mobipulator.robot import Robot


def test_against_numpy_se2() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        a, b = rng.normal(size=3) * [1, 1, 4], rng.normal(size=3) * [1, 1, 4]
        np.testing.assert_allclose(pm.compose(tuple(a), tuple(b)), se2.compose(a, b), atol=1e-12)
        np.testing.assert_allclose(pm.inverse(tuple(a)), se2.inverse(a), atol=1e-12)
        xi = rng.normal(size=3) * [1, 1, 1e-7 if rng.random() < 0.3 else 3]
        np.testing.assert_allclose(pm.exp(*xi), se2.exp(xi), atol=1e-12)
        assert abs(pm.wrap(a[2]) - float(se2.wrap_angle(a[2]))) < 1e-12
    assert pm.wrap(-np.pi) == np.pi


def test_step_is_the_kinematics_step() -> None:
    robot = Robot()
    rng = np.random.default_rng(4)
    for _ in range(50):
        T, S, w = rng.normal(size=3), rng.normal(size=3) * 0.1, rng.normal(size=4) * 3
        t = float(rng.uniform(0, 2))
        T1, S1 = pm.step(robot.a, robot.b, robot.c, tuple(T), tuple(S), tuple(w), t)
        T2, S2 = step(robot, T, S, w, t)
        np.testing.assert_allclose(T1, T2, atol=1e-12)
        np.testing.assert_allclose(S1, S2, atol=1e-12)
