"""check_task: each certain reason of infeasibility is reported, and feasible tasks pass."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.planning.base import PlanningStatus
from mobipulator.planning.feasibility import check_task, goal_standings, hands_fit
from mobipulator.planning.grasps import random_standings
from mobipulator.planning.search import SearchPlanner
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario, default_scenario
from mobipulator.world import Margins, World
from support import work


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


# --- no standing fits at the goal (goal_standings) ------------------------------------------

BIG = Robot(half_length=0.06, half_width=0.12, wheel_radius=0.0127, wheel_width=0.008)


def _dead_end(width: float) -> Scenario:
    """An A4 sheet carried into a dead-end corridor of ``width`` (walls along x from 0.75 m to
    the desk's x+ edge) by a robot with a 0.24 m hand track: the sheet's centre fits through
    (it needs 0.22 m), the robot's 0.248 m footprint, turned to get both hands on the sheet,
    does not at 0.24 m."""
    half = width / 2
    walls = (
        np.array(
            [
                [0.75, 0.3 - half - 0.02],
                [1.25, 0.3 - half - 0.02],
                [1.25, 0.3 - half],
                [0.75, 0.3 - half],
            ]
        ),
        np.array(
            [
                [0.75, 0.3 + half],
                [1.25, 0.3 + half],
                [1.25, 0.3 + half + 0.02],
                [0.75, 0.3 + half + 0.02],
            ]
        ),
    )
    world = World(np.array([1.2, 0.6]), np.array([0.297, 0.21]), walls)
    start = np.array([0.3, 0.3, 0.0])
    S = random_standings(
        np.random.default_rng(0), BIG, world.sheet_half_extent, 2000, world.margins
    )
    C = clearance_matrix(world, BIG, se2.compose(start, S), S).min(-1)
    assert C.max() >= 0.0
    return dataclasses.replace(
        default_scenario(),
        world=world,
        robot=BIG,
        robot_start=se2.compose(start, S[int(np.argmax(C))]),
        sheet_start=start,
        sheet_goal=np.array([1.2 - 0.015 - 0.1485, 0.3, 0.0]),
        robot_goal=None,
    )


def test_no_standing_at_the_goal_is_proved_infeasible() -> None:
    sc = _dead_end(0.24)
    found = goal_standings(sc.world, sc.robot, sc.sheet_goal)
    assert found.outcome == "none" and found.cells > 6144
    reason = check_task(sc)
    assert reason is not None and "no standing of the robot" in reason
    # Dense sampling of the standings agrees (a sanity check of the proof, not a proof).
    rng = np.random.default_rng(1)
    hx, hy = sc.world.sheet_half_extent + math.hypot(BIG.a, BIG.b)
    S = np.c_[
        rng.uniform(-hx, hx, 40_000), rng.uniform(-hy, hy, 40_000), rng.uniform(-4, 4, 40_000)
    ]
    C = clearance_matrix(sc.world, BIG, se2.compose(sc.sheet_goal, S), S).min(-1)
    assert C.max() < 0.0
    # The search planner says so at once, without searching.
    res = SearchPlanner().plan(sc, **work(5.0))
    assert res.status is PlanningStatus.INFEASIBLE and res.stats["expansions"] == 0


def test_a_standing_that_fits_is_found_and_valid() -> None:
    sc = _dead_end(0.27)
    found = goal_standings(sc.world, sc.robot, sc.sheet_goal)
    assert found.outcome == "found" and 1 <= len(found.standings) <= 16
    C = clearance_matrix(
        sc.world, BIG, se2.compose(sc.sheet_goal, found.standings), found.standings
    )
    assert np.all(C >= 0.0)
    assert check_task(sc) is None


def test_checks_respect_the_deadline() -> None:
    # A deadline already past: no proof is attempted (None: no reason found in time), except
    # the instant hand-size test; with time, the same tasks are refused.
    s = default_scenario()
    box = np.array([[0.48, 0.32], [0.52, 0.32], [0.52, 0.36], [0.48, 0.36]])
    on_goal = dataclasses.replace(s, world=dataclasses.replace(s.world, obstacles=(box,)))
    for sc in (on_goal, _dead_end(0.24)):
        assert check_task(sc) is not None
        assert check_task(sc, deadline=0.0) is None
    assert goal_standings(s.world, s.robot, s.sheet_goal, deadline=0.0).outcome == "unknown"
    tiny = dataclasses.replace(s.world, sheet_size=np.array([0.08, 0.08]))
    assert check_task(dataclasses.replace(s, world=tiny), deadline=0.0) is not None
