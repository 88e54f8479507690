"""The Physics interface and the ideal model behind it."""

from __future__ import annotations

import numpy as np
import pytest

from mobipulator.errors import InvalidValueError
from mobipulator.physics import SLIP_KINDS, Physics
from mobipulator.robot import Robot
from mobipulator.scenario import default_scenario
from mobipulator.schedule import Plan, segment
from mobipulator.sim import KinematicPhysics, State, simulate


def _start() -> State:
    sc = default_scenario()
    return State(np.asarray(sc.robot_start, float), np.asarray(sc.shape_start, float))


def test_kinematic_physics_is_a_physics() -> None:
    assert isinstance(KinematicPhysics(Robot(), _start()), Physics)


def test_many_small_steps_equal_one_exact_segment() -> None:
    sc = default_scenario()
    w = np.array([1.0, -0.5, 2.0, 1.5])
    phys = KinematicPhysics(sc.robot, _start())
    for _ in range(200):
        phys.step(w, 0.01)
    res = simulate(sc, Plan(sc.robot, (segment(w, 2.0, "x"),)), check_constraints=False)
    np.testing.assert_allclose(phys.state.T_desk_robot, res.final.T_desk_robot, atol=1e-12)
    np.testing.assert_allclose(phys.state.T_sheet_robot, res.final.T_sheet_robot, atol=1e-12)
    assert phys.time == pytest.approx(2.0)
    slip = phys.slip()
    assert np.all(slip.wheel_slip_speed == 0.0)
    assert set(slip.distance) == set(SLIP_KINDS)


def test_reset_restores_state_and_clock() -> None:
    phys = KinematicPhysics(Robot(), _start())
    phys.step([1, 1, 1, 1], 0.5)
    phys.reset(_start())
    assert phys.time == 0.0
    np.testing.assert_array_equal(phys.state.T_desk_robot, _start().T_desk_robot)


@pytest.mark.parametrize(
    ("w", "dt", "field"),
    [
        ([1, 2, 3], 0.1, "wheel_speeds"),
        ([1, 2, 3, np.nan], 0.1, "wheel_speeds"),
        ([0, 0, 0, 0], -1.0, "dt"),
        ([0, 0, 0, 0], float("inf"), "dt"),
    ],
)
def test_bad_step_arguments_name_the_field(w: list[float], dt: float, field: str) -> None:
    phys = KinematicPhysics(Robot(), _start())
    with pytest.raises(InvalidValueError, match=field):
        phys.step(w, dt)


def test_a_wrapper_is_the_inner_world_seen_through_one_door() -> None:
    from mobipulator.physics import PhysicsWrapper

    inner = KinematicPhysics(Robot(), _start())
    outer = PhysicsWrapper(inner)
    assert isinstance(outer, Physics)
    outer.step([1.0, 0.5, 2.0, 1.0], 0.3)
    assert outer.time == inner.time == pytest.approx(0.3)
    assert outer.state is inner.state
    assert outer.slip().distance == inner.slip().distance
    outer.reset(_start())
    assert inner.time == 0.0
