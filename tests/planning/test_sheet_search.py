"""Issue 13: best-first search in the sheet's space (planning/sheet_search.py)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.kinematics import desk_sheet
from mobipulator.planning.base import PlanningStatus
from mobipulator.planning.hard_tasks import hard_task
from mobipulator.planning.motion_check import MotionChecker
from mobipulator.planning.search import (
    _SHEET_SEARCH_STEPS,
    SearchOptions,
    SheetSearch,
    _levels,
    _Run,
)
from mobipulator.planning.sheet_search import cost_to_go, sheet_search
from mobipulator.planning.sheet_track import LABEL
from mobipulator.schedule import Plan
from mobipulator.sim import simulate
from mobipulator.world import World

A5 = np.array([0.148, 0.21])


def _cell(ctg, P):  # type: ignore[no-untyped-def]
    i, j = round(P[0] / ctg.dxy), round(P[1] / ctg.dxy)
    return float(ctg.table[i, j, round((P[2] % (2 * math.pi)) / ctg.dth) % ctg.table.shape[2]])


def _coarse_search(sc, goal=None, ctg=None):  # type: ignore[no-untyped-def]
    """sheet_search from the task's start with the planner's coarse steps (1.5 cm, 6 degrees)."""
    step_pos, step_ang, _ = _SHEET_SEARCH_STEPS[0]
    robot = sc.robot
    T = np.asarray(sc.robot_start, float)
    S = se2.relative(np.asarray(sc.sheet_start, float), T)
    return sheet_search(
        robot,
        sc.world,
        T,
        S,
        np.asarray(sc.sheet_goal if goal is None else goal, float),
        sc.tolerance,
        robot.max_wheel_speed,
        time.perf_counter() + 120.0,
        MotionChecker(sc.world, robot),
        ctg=ctg,
        step_pos=step_pos,
        step_ang=step_ang,
    )


def test_cost_to_go_is_the_grid_distance_in_free_space_and_infinite_behind_a_wall() -> None:
    goal = np.array([0.6, 0.45, 0.0])
    grid = {"dxy": 0.01, "dth": math.radians(5.0)}
    ctg = cost_to_go(World(np.array([1.2, 0.9]), A5), goal, **grid)
    assert _cell(ctg, goal) == 0.0
    # 26-neighbour grid metric: 1 cm per cell along x or y, 5 degrees counting as 1 cm.
    assert math.isclose(_cell(ctg, goal + np.array([0.10, 0.0, 0.0])), 0.10, abs_tol=1e-9)
    assert math.isclose(
        _cell(ctg, goal + np.array([0.0, 0.0, math.radians(10)])), 0.02, abs_tol=1e-9
    )
    assert math.isclose(
        _cell(ctg, goal + np.array([0.05, 0.05, 0.0])), 0.05 * math.sqrt(2), abs_tol=1e-9
    )
    # The heuristic is never below the exact distance to the goal (it guides inside a cell).
    P = goal + np.array([[0.003, -0.002, 0.01], [0.2, 0.1, 1.0]])
    exact = np.hypot(P[:, 0] - 0.6, P[:, 1] - 0.45) + np.abs(P[:, 2]) * 0.01 / math.radians(5)
    assert np.all(ctg(P) >= exact - 1e-12)
    # A wall across the desk: the sheet cannot get round it.
    wall = np.array([[0.58, -0.1], [0.62, -0.1], [0.62, 1.0], [0.58, 1.0]])
    walled = cost_to_go(World(np.array([1.2, 0.9]), A5, (wall,)), np.array([0.3, 0.45, 0.0]))
    assert walled.dxy > 0.01 and walled.table.size <= 160_000  # coarser on a large desk
    assert np.isfinite(_cell(walled, np.array([0.35, 0.45, 1.0])))
    assert math.isinf(_cell(walled, np.array([0.9, 0.45, 0.0])))
    # The default grid on the small desks: 1 cm x 5 degrees.
    small = cost_to_go(World(np.array([0.5, 0.4]), A5), np.array([0.25, 0.2, 0.0]))
    assert small.dxy == 0.01 and math.isclose(small.dth, math.radians(5.0))


def test_a_passage_narrower_than_a_grid_cell_stays_connected() -> None:
    # small-34: the A4 sheet's goal, tilted 32 degrees on the 0.5 x 0.4 m desk, just fits; a grid
    # that keeps only cells whose centre pose is free holds the goal's cell alone (every other
    # cell infinite, the search stuck at its start). Cells where some pose may be free keep it
    # connected to the start, and the coarse search then reaches the goal.
    sc = hard_task(34, "small").scenario
    goal = np.asarray(sc.sheet_goal, float)
    ctg = cost_to_go(sc.world, goal)
    start = np.asarray(sc.sheet_start, float)
    assert np.isfinite(ctg(start[None])[0])
    res = _coarse_search(sc, ctg=ctg)
    robot = sc.robot
    assert res.reached and res.expansions < 8000, (res.why, res.expansions)
    sim = simulate(sc, Plan(robot, res.segments))
    assert sim.ok and sim.goal_error()[0] <= sc.tolerance[0]


def test_sheet_search_solves_a_task_the_tracker_leaves_against_the_desk_edge() -> None:
    # small-13: the greedy tracker turns the A4 sheet but leaves the robot on the side the goal
    # moves towards, 1 cm short; the search backs up and walks the robot elsewhere.
    sc = hard_task(13, "small").scenario
    robot = sc.robot
    T = np.asarray(sc.robot_start, float)
    S = se2.relative(np.asarray(sc.sheet_start, float), T)
    checker = MotionChecker(sc.world, robot)
    wheel = robot.max_wheel_speed
    goal = np.asarray(sc.sheet_goal, float)
    deadline = time.perf_counter() + 120.0
    res = sheet_search(robot, sc.world, T, S, goal, sc.tolerance, wheel, deadline, checker)
    assert res.reached, res.why
    assert all(
        sg.label == LABEL and np.abs(sg.wheel_speeds).max() <= wheel + 1e-9 for sg in res.segments
    )
    sim = simulate(sc, Plan(robot, res.segments))
    assert sim.ok
    np.testing.assert_allclose(sim.final.T_desk_robot, res.T_desk_robot, atol=1e-6)
    dpos, dth = sim.goal_error()
    assert dpos <= sc.tolerance[0] and dth <= sc.tolerance[1]
    # Deterministic: the same search again expands the same nodes.
    again = sheet_search(robot, sc.world, T, S, goal, sc.tolerance, wheel, deadline, checker)
    assert again.expansions == res.expansions and len(again.segments) == len(res.segments)
    # Out of time at once: nothing expanded, the start returned.
    late = sheet_search(robot, sc.world, T, S, goal, sc.tolerance, wheel, 0.0, checker)
    assert not late.reached and late.expansions == 0 and late.segments == ()
    assert late.why == "the time ran out"


def test_a_goal_within_one_step_is_reached_with_one_step() -> None:
    sc = hard_task(12, "small").scenario
    goal = np.asarray(sc.sheet_start, float) + np.array([0.011, -0.006, math.radians(4.0)])
    res = _coarse_search(sc, goal=goal)
    assert res.reached and len(res.segments) == 1 and res.expansions == 2
    dpos, dth = se2.distance(desk_sheet(res.T_desk_robot, res.T_sheet_robot), goal)
    assert float(dpos) <= sc.tolerance[0] and float(dth) <= sc.tolerance[1]


def test_coarse_steps_turn_the_sheet_on_the_cramped_desk() -> None:
    # small-3 and small-12: A4 turns of 147 and 127 degrees on a 0.5 x 0.4 m desk, the two the
    # planner missed at 5 s with 5 mm / 2 degree steps alone; 1.5 cm / 6 degree steps solve each
    # in a few thousand expansions, and the plans are valid in the exact simulator.
    for seed in (3, 12):
        sc = hard_task(seed, "small").scenario
        res = _coarse_search(sc)
        robot = sc.robot
        assert res.reached and res.expansions < 5000, (seed, res.why, res.expansions)
        assert res.closest <= 0.05
        sim = simulate(sc, Plan(robot, res.segments))
        assert sim.ok, seed
        dpos, dth = sim.goal_error()
        assert dpos <= sc.tolerance[0] and dth <= sc.tolerance[1]


def _stage(seed):  # type: ignore[no-untyped-def]
    """The planner's sheet-space stage on small-desk task ``seed``, given two minutes; its exact
    result (asserted)."""
    sc = hard_task(seed, "small").scenario
    t0 = time.perf_counter()
    run_ = _Run(SearchOptions(), sc, 200.0, t0)
    assert run_.prepare() is None
    run_.deadline = t0 + 120.0
    res = SheetSearch(1, 1.0).run(run_, _levels(run_.o, sc.robot.b)[1])
    assert res is not None and res.status is PlanningStatus.EXACT, res and res.reason
    return sc, res


def test_planner_stage_returns_a_valid_exact_plan() -> None:
    sc, res = _stage(14)
    sim = simulate(sc, res.plan)
    assert sim.ok
    np.testing.assert_allclose(sim.final.T_desk_robot, res.predicted_final.T_desk_robot, atol=1e-6)
    assert sim.goal_error()[0] <= sc.tolerance[0]


def test_planner_stage_goes_on_with_fine_steps_where_the_coarse_ones_run_out(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Coarse steps of 30 cm / 60 degrees: no child fits the small desk, so that search runs out
    # of states at its start; the stage then searches with the next steps, over the same grid.
    import mobipulator.planning.search as search_module

    calls: list[tuple[float, int, bool, int]] = []

    def recording(*args, **kwargs):  # type: ignore[no-untyped-def]
        res = sheet_search(*args, **kwargs)
        calls.append((kwargs["step_pos"], id(kwargs["ctg"]), res.reached, res.expansions))
        return res

    monkeypatch.setattr(search_module, "sheet_search", recording)
    monkeypatch.setattr(
        search_module,
        "_SHEET_SEARCH_STEPS",
        ((0.3, math.radians(60.0), 1.0), (0.015, math.radians(6.0), 1.0)),
    )
    sc, res = _stage(13)
    assert [(c[0], c[2]) for c in calls] == [(0.3, False), (0.015, True)]
    assert calls[0][3] == 1 and calls[0][1] == calls[1][1]  # one expansion; one grid
    assert res.stats["sheet_search_expansions"] == calls[0][3] + calls[1][3]
    assert simulate(sc, res.plan).ok


def test_cramped_desk_keeps_the_budget() -> None:
    # The sheet stages run second on this desk; the cost-to-go grid is one uninterruptible
    # computation, so the stage is skipped when the time left is too short for it.
    from mobipulator.planning.search import SearchPlanner

    # (Work budgets, the same outcome at any load: about 0.3 and 1 s of an idle core.)
    sc = hard_task(13, "small").scenario
    for work in (600, 2000):
        res = SearchPlanner().plan(sc, time_budget=60.0, work_budget=work)
        assert res.budget is not None
        assert res.budget.work_used <= 1.1 * work, (work, res.budget.work_used)
        assert res.status in (PlanningStatus.EXACT, PlanningStatus.TIMEOUT), res.reason


def test_pivot_turns_keep_the_standing_or_the_robot_still() -> None:
    # The sheet turned about the rear axle's midpoint is a carry turning in place (hands still:
    # the standing stays); about the front axle's midpoint the feet stay (the robot stays put on
    # the desk and the hands turn the sheet).
    from mobipulator.planning.sheet_search import _axis_steps, _step_directions
    from mobipulator.planning.sheet_track import numpy_sheet_steps

    sc = hard_task(0, "cramped-halfturn").scenario
    robot = sc.robot
    T = np.asarray(sc.robot_start, float)
    S = np.asarray(sc.shape_start, float)
    P = desk_sheet(T, S)
    ctg = cost_to_go(sc.world, np.asarray(sc.sheet_goal, float))
    step_pos, step_ang = 0.015, math.radians(6.0)
    axes = _axis_steps(step_pos, step_ang)
    pivots = np.array([-robot.a, robot.a])
    goal = np.asarray(sc.sheet_goal, float)
    dirs = _step_directions(ctg, T, P, goal, axes, pivots, step_pos, step_ang)
    turns = dirs[-5:-1]  # rear +, rear -, front +, front - (the goal step last)
    W, _, T1, S1 = numpy_sheet_steps(robot, T, S, turns, np.zeros(4), robot.max_wheel_speed)
    assert len(W) == 4
    np.testing.assert_allclose(W[:2, :2], 0.0, atol=1e-12)  # rear: hands still
    np.testing.assert_allclose(S1[:2], [S, S], atol=1e-12)
    np.testing.assert_allclose(W[2:, 2:], 0.0, atol=1e-12)  # front: feet still
    np.testing.assert_allclose(T1[2:], [T, T], atol=1e-12)
    # Each turns the sheet one step each way: step_ang, or less where the sheet's origin would
    # move more than step_pos (a pivot far from it).
    turned = se2.wrap_angle(desk_sheet(T1, S1)[:, 2] - P[2])
    reach = np.hypot(*(P[:2] - se2.apply(T, np.column_stack([pivots, [0.0, 0.0]]))).T)
    want = np.minimum(step_ang, step_pos / reach)
    np.testing.assert_allclose(turned, np.repeat(want, 2) * [1, -1, 1, -1], atol=1e-12)
