"""check_task: each certain reason of infeasibility is reported, and feasible tasks pass."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobipulator.planning.feasibility import check_task, hands_fit
from mobipulator.robot import Robot
from mobipulator.scenario import default_scenario
from mobipulator.world import Margins, World


def test_default_scenario_passes() -> None:
    assert check_task(default_scenario()) is None


def test_goal_off_the_desk() -> None:
    s = default_scenario()
    bad = dataclasses.replace(s, sheet_goal=np.array([0.75, 0.30, 0.0]))
    reason = check_task(bad)
    assert reason is not None and "off the desk" in reason
    # The A4 sheet's half length is 0.1485 m: the x+ corners stick out by 0.75 + 0.1485 - 0.80.
    assert f"{0.75 + 0.1485 - 0.80:.4f}" in reason


def test_obstacle_on_the_goal() -> None:
    s = default_scenario()
    box = np.array([[0.48, 0.32], [0.52, 0.32], [0.52, 0.36], [0.48, 0.36]])
    world = dataclasses.replace(s.world, obstacles=(box,))
    reason = check_task(dataclasses.replace(s, world=world))
    assert reason is not None and "obstacles[0]" in reason


def test_sheet_too_small_for_the_hands() -> None:
    s = default_scenario()
    world = dataclasses.replace(s.world, sheet_size=np.array([0.08, 0.08]))
    reason = check_task(dataclasses.replace(s, world=world))
    assert reason is not None and "too small for the hands" in reason


def test_hands_fit_is_exact_at_the_diagonal() -> None:
    """A square whose inset half-diagonal equals b is the boundary case."""
    robot = Robot()
    margins = Margins()
    inset = 0.5 * robot.wheel_width + margins.hands
    h = robot.b / math.sqrt(2.0) + inset  # inset box half extent b / sqrt(2): diagonal 2b
    for scale, expected in ((1.0 + 1e-9, True), (1.0 - 1e-6, False)):
        side = 2 * h * scale
        world = World(np.array([1.0, 1.0]), np.array([side, side]), margins=margins)
        assert hands_fit(world, robot) is expected
    # A long narrow strip is fine as long as it is longer than the track plus margins.
    strip = World(np.array([1.0, 1.0]), np.array([0.05, 0.3]), margins=margins)
    assert hands_fit(strip, robot)


def test_start_that_breaks_a_constraint() -> None:
    s = default_scenario()
    bad = dataclasses.replace(s, robot_start=np.array([0.30, 0.30, 0.0]))  # feet on the sheet
    reason = check_task(bad)
    assert reason is not None and "foot_off_sheet" in reason


def test_final_robot_pose_off_the_desk() -> None:
    s = default_scenario()
    bad = dataclasses.replace(s, robot_goal=np.array([0.79, 0.34, 0.3]))
    reason = check_task(bad)
    assert reason is not None and "final robot pose" in reason
