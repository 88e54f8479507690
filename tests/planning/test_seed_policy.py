"""The seed paper's policy: its plans are valid and honest, its maneuvers fire where the paper's do.

Every plan is checked against the exact simulator (an independent run of the whole schedule): no
violation, and the final state the policy predicted, to 1e-6.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.constraints import switch_triggers
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import step
from mobipulator.planning.base import PlanningResult, PlanningStatus, make_planner
from mobipulator.planning.metrics import segment_counts
from mobipulator.planning.seed_maneuvers import misalignment
from mobipulator.planning.seed_path import cut_path
from mobipulator.planning.seed_policy import (
    SeedPolicy,
    count_pattern_changes,
)
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario, default_scenario, load_scenario
from mobipulator.schedule import Segment
from mobipulator.sim.exact import simulate
from support import work

SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml"))


def check_plan(scenario: Scenario, result: PlanningResult) -> None:
    """The plan runs without a violation and ends where the policy said, within the speed limit."""
    result.plan.check_speed_limit()
    sim = simulate(scenario, result.plan)
    assert sim.ok, sim.events
    assert not sim.events
    np.testing.assert_allclose(
        sim.final.T_desk_robot, result.predicted_final.T_desk_robot, rtol=0, atol=1e-6
    )
    np.testing.assert_allclose(
        sim.final.T_sheet_robot, result.predicted_final.T_sheet_robot, rtol=0, atol=1e-6
    )
    dpos, dth = sim.goal_error()
    within = dpos <= scenario.tolerance[0] and dth <= scenario.tolerance[1]
    assert within == (result.status is PlanningStatus.EXACT)


def run_segments(
    robot: Robot, T: np.ndarray, S: np.ndarray, segs: list[Segment]
) -> tuple[np.ndarray, np.ndarray]:
    """State after the segments with the exact model (T_desk_robot, T_sheet_robot)."""
    for seg in segs:
        T, S = step(robot, T, S, seg.wheel_speeds, seg.duration)
    return T, S


def test_example_scenarios_exist() -> None:
    names = {p.stem for p in SCENARIOS}
    assert {"fig5-parallel-park", "fig7-sweep"} <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_example_scenario_gives_a_valid_plan(path: Path) -> None:
    scenario = load_scenario(path)
    result = SeedPolicy().plan(scenario, **work(20.0))
    assert result.status is not PlanningStatus.TIMEOUT, result.reason
    check_plan(scenario, result)


def test_fig5_hand_at_corner_parallel_parks_then_reaches_the_goal() -> None:
    s = load_scenario(Path(__file__).resolve().parents[2] / "scenarios/fig5-parallel-park.toml")
    result = SeedPolicy().plan(s, **work(20.0))
    assert result.status is PlanningStatus.EXACT, result.reason
    check_plan(s, result)
    first = result.stats["triggers"][0]
    assert (first["kind"], first["wheels"], first["where"]) == ("hand_at_corner", [1], "x-y+")
    assert first["step"] == 0 and first["used"] and first["maneuver"] == "parallel_park"
    assert result.stats["maneuvers"] == {"parallel_park": 1, "sweep": 0}
    segs = list(result.plan.segments)
    park = [seg for seg in segs if seg.label.startswith("parallel-park")]
    assert segs[: len(park)] == park  # the plan opens with the maneuver
    T, S = run_segments(s.robot, s.robot_start, s.shape_start, park)
    # The parallel park leaves the sheet where it was and the robot's heading unchanged, and moves
    # the robot to the right on the sheet (away from the corner x-y+), clearing the trigger.
    np.testing.assert_allclose(se2.compose(T, se2.inverse(S)), s.sheet_start, atol=1e-9)
    assert S[2] == pytest.approx(s.shape_start[2], abs=1e-9)
    assert S[1] < s.shape_start[1] - 1e-3
    assert not switch_triggers(s.world, s.robot, S, 0.01)


def test_fig7_hand_and_foot_at_edge_sweeps_then_reaches_the_goal() -> None:
    s = load_scenario(Path(__file__).resolve().parents[2] / "scenarios/fig7-sweep.toml")
    result = SeedPolicy().plan(s, **work(20.0))
    assert result.status is PlanningStatus.EXACT, result.reason
    check_plan(s, result)
    first = result.stats["triggers"][0]
    assert (first["kind"], first["wheels"], first["where"]) == (
        "hand_and_foot_at_edge",
        [1, 4],
        "x-",
    )
    assert first["used"] and first["maneuver"] == "sweep"
    assert result.stats["maneuvers"] == {"parallel_park": 0, "sweep": 1}
    segs = list(result.plan.segments)
    sweep = [seg for seg in segs if seg.label.startswith("sweep")]
    assert segs[: len(sweep)] == sweep
    T, S = run_segments(s.robot, s.robot_start, s.shape_start, sweep)
    # The paper's sweep turns the robot into line with the sheet ("while thetaP != thetaR") and
    # leaves the sheet's heading unchanged.
    assert abs(misalignment(s.shape_start)) == pytest.approx(math.radians(40.0), abs=1e-6)
    assert abs(misalignment(S)) < 1e-6
    assert se2.compose(T, se2.inverse(S))[2] == pytest.approx(s.sheet_start[2], abs=1e-9)
    assert not switch_triggers(s.world, s.robot, S, 0.01)


def easy_task(rng: np.random.Generator, i: int) -> Scenario:
    """An open-desk task: the robot behind the sheet, the goal 5-20 cm ahead of the robot, turned
    by at most 0.3 rad, 3 cm at most to the side."""
    base = default_scenario()
    world = dataclasses.replace(base.world, desk_size=np.array([1.2, 0.9]))
    sheet = np.array([0.6, 0.45, 0.0]) + np.r_[rng.uniform(-0.05, 0.05, 2), rng.uniform(-3, 3)]
    shape = np.array(
        [rng.uniform(-0.185, -0.165), rng.uniform(-0.03, 0.03), rng.uniform(-0.2, 0.2)]
    )
    heading = se2.compose(sheet, np.array([0.0, 0.0, shape[2]]))
    move = np.array([rng.uniform(0.05, 0.2), rng.uniform(-0.03, 0.03), rng.uniform(-0.3, 0.3)])
    goal = se2.compose(heading, move) - np.array([0.0, 0.0, shape[2]])
    return dataclasses.replace(
        base,
        name=f"easy-{i}",
        world=world,
        robot_start=se2.compose(sheet, shape),
        sheet_start=sheet,
        sheet_goal=goal,
    )


def test_easy_open_desk_tasks_are_reached_exactly() -> None:
    rng = np.random.default_rng(20260613)
    for i in range(12):
        s = easy_task(rng, i)
        result = SeedPolicy().plan(s, **work(10.0))
        assert result.status is PlanningStatus.EXACT, (i, result.reason)
        check_plan(s, result)
        assert result.stats["steps"] > 0 and result.stats["path_word"]


def test_a_wider_turning_radius_is_tracked_from_the_true_state() -> None:
    """With R > b no single pattern follows an arc: the policy alternates patterns and corrects
    from where the sheet really is; it still ends within tolerance with a valid plan."""
    s = default_scenario()
    result = SeedPolicy(turning_radius=0.12).plan(s, **work(10.0))
    assert result.status is PlanningStatus.EXACT, result.reason
    check_plan(s, result)
    assert result.stats["turning_radius"] == 0.12
    exact = SeedPolicy().plan(s, **work(10.0))
    assert exact.stats["turning_radius"] == s.robot.b
    assert result.stats["path_length"] > exact.stats["path_length"]


def test_stuck_when_the_robot_would_have_to_leave_the_desk() -> None:
    """The goal near the desk's left edge, robot still behind the sheet: the carried robot runs
    off the desk, which the paper's policy cannot avoid (the search planner can)."""
    s = default_scenario().with_goal([0.17, 0.30, 0.0])
    result = SeedPolicy().plan(s, **work(10.0))
    assert result.status is PlanningStatus.STUCK, result.reason
    assert "wheel_on_desk_" in result.reason and "on the desk would fail" in result.reason
    assert "no control-switch trigger fired" in result.reason
    assert "sheet at (" in result.reason  # where it stopped
    check_plan(s, result)
    assert result.stats["steps"] > 0  # it went as far as it could


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"sheet_goal": np.array([0.75, 0.30, 0.0])}, "off the desk"),
        ({"sheet_size": np.array([0.08, 0.08])}, "too small for the hands"),
        (
            {"obstacles": (np.array([[0.48, 0.3], [0.52, 0.3], [0.52, 0.36], [0.48, 0.36]]),)},
            "obstacle",
        ),
    ],
    ids=["goal-off-desk", "sheet-too-narrow", "obstacle-on-goal"],
)
def test_infeasible_tasks_are_reported_without_searching(
    change: dict[str, Any], words: str
) -> None:
    s = default_scenario()
    if "sheet_goal" in change:
        s = dataclasses.replace(s, **change)
    else:
        s = dataclasses.replace(s, world=dataclasses.replace(s.world, **change))
    result = SeedPolicy().plan(s, **work(10.0))
    assert result.status is PlanningStatus.INFEASIBLE
    assert words in result.reason
    assert result.plan.segments == ()
    assert result.stats["steps"] == 0 and result.stats["path_length"] is None  # no path planned
    np.testing.assert_array_equal(result.predicted_final.T_desk_robot, s.robot_start)


def test_time_budget_is_respected() -> None:
    s = load_scenario(Path(__file__).resolve().parents[2] / "scenarios/fig7-sweep.toml")
    # Points every 0.1 mm: unbudgeted this takes about 2.8 s here, far more than either budget
    # (work budgets: the same outcome at any load; about 0.25 and 0.6 s of an idle core).
    for units in (500, 1200):
        result = SeedPolicy(step_length=0.0001).plan(s, time_budget=60.0, work_budget=units)
        assert result.status is PlanningStatus.TIMEOUT
        assert result.budget is not None and result.budget.work_used <= 1.1 * units
        assert f"the work budget of {units} units" in result.reason
        check_plan(s, result)


def test_paper_speeds_slow_when_the_robot_turns() -> None:
    s = load_scenario(Path(__file__).resolve().parents[2] / "scenarios/fig5-parallel-park.toml")
    result = SeedPolicy().plan(s, **work(20.0))
    moves = [seg for seg in result.plan.segments if seg.label.startswith("translation")]
    turning = [seg for seg in moves if seg.wheel_speeds[2] != seg.wheel_speeds[3]]
    straight = [seg for seg in moves if seg.wheel_speeds[2] == seg.wheel_speeds[3]]
    assert turning and straight
    assert all(np.abs(seg.wheel_speeds).max() == pytest.approx(0.1) for seg in turning)
    assert all(np.abs(seg.wheel_speeds).max() == pytest.approx(1.0) for seg in straight)


def test_speeds_are_clamped_to_the_robot() -> None:
    s = default_scenario()
    slow_robot = dataclasses.replace(s.robot, max_wheel_speed=0.5)
    s = dataclasses.replace(s, robot=slow_robot)
    result = SeedPolicy(fast_speed=2.0, slow_speed=0.8).plan(s, **work(10.0))
    assert result.stats["fast_speed"] == 0.5 and result.stats["slow_speed"] == 0.5
    assert max(np.abs(seg.wheel_speeds).max() for seg in result.plan.segments) <= 0.5
    check_plan(s, result)


def test_options_are_checked() -> None:
    with pytest.raises(TypeError, match="unknown option 'speed'"):
        SeedPolicy(speed=1.0)
    with pytest.raises(InvalidValueError, match=r"seed\.step_length"):
        SeedPolicy(step_length=0.0)
    with pytest.raises(InvalidValueError, match=r"seed\.turning_radius"):
        SeedPolicy(turning_radius=-1.0)
    with pytest.raises(InvalidValueError, match=r"seed\.max_maneuvers"):
        SeedPolicy(max_maneuvers=1.5)
    with pytest.raises(InvalidValueError, match="time_budget"):
        SeedPolicy().plan(default_scenario(), time_budget=0.0)


def test_registry_builds_the_seed_policy() -> None:
    planner = make_planner("seed", step_length=0.01)
    assert isinstance(planner, SeedPolicy) and planner.name == "seed"
    assert planner.options.step_length == 0.01


def test_pattern_change_counts() -> None:
    segs = [
        Segment(np.array([0.0, 0.0, 1.0, 1.0]), 1.0),
        Segment(np.array([0.0, 0.0, 2.0, 2.0]), 1.0),  # same pattern, faster: no change
        Segment(np.array([0.0, 0.0, 0.0, 0.1]), 1.0),  # change
        Segment(np.array([1.0, 1.0, 0.0, 0.0]), 1.0),  # change
        Segment(np.array([0.0, 0.0, 0.0, 0.0]), 0.0),  # zero duration: ignored
        Segment(np.array([0.0, 0.0, -0.1, 0.0]), 1.0),  # change
        Segment(np.array([0.0, 0.0, 1.0, 1.0]), 1.0),  # change
    ]
    assert count_pattern_changes(segs) == 4


def test_stats_use_the_shared_switch_and_reversal_definitions() -> None:
    s = load_scenario(Path(__file__).resolve().parents[2] / "scenarios/fig5-parallel-park.toml")
    result = SeedPolicy().plan(s, **work(20.0))
    counts = segment_counts(s.robot, result.plan.segments)
    assert result.stats["switches"] == counts["switches"]
    assert result.stats["reversals"] == counts["reversals"]
    assert result.stats["pattern_changes"] == count_pattern_changes(result.plan.segments)
    # The parallel park mixes robot-only centring with carrying moves: switches happen.
    assert result.stats["switches"] >= 2


def test_cut_path_points_are_exact_and_close() -> None:
    """Points every step or less, each segment end a point, arcs of the stated radius."""
    q0 = np.array([0.1, 0.2, 0.3])
    parts = [("L", 0.05), ("S", -0.031), ("R", 0.02)]
    r, h = 0.045, 0.01
    pts, seg, kinds = cut_path(q0, parts, r, h)
    assert len(pts) == 5 + 4 + 2
    assert kinds.count("S") == 4 and list(seg) == [0] * 5 + [1] * 4 + [2] * 2
    prev = np.vstack([q0, pts[:-1]])
    gaps = np.hypot(*(pts[:, :2] - prev[:, :2]).T)
    assert gaps.max() <= h + 1e-12
    # End of the L arc: heading + 0.05 / r, position on the circle of radius r about the centre.
    centre = q0[:2] + r * np.array([-math.sin(q0[2]), math.cos(q0[2])])
    end_L = pts[4]
    assert end_L[2] == pytest.approx(q0[2] + 0.05 / r, abs=1e-12)
    assert math.dist(end_L[:2], centre) == pytest.approx(r, abs=1e-12)
    # The straight runs backwards along the heading.
    d = pts[8, :2] - end_L[:2]
    np.testing.assert_allclose(d, -0.031 * np.array([math.cos(end_L[2]), math.sin(end_L[2])]))
