"""Issue 13: hard tasks, the broad-phased validator, the reachability proof, finer restarts."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mobipulator import geometry, se2
from mobipulator.constraints import clearance_matrix
from mobipulator.planning.base import PlanningStatus
from mobipulator.planning.hard_tasks import HARD_CATEGORIES, hard_task
from mobipulator.planning.motion_check import _FAR, MotionChecker
from mobipulator.planning.primitives import rear_axle_pose, run, single_hand_pivot, turn_in_place
from mobipulator.planning.reachability import separated
from mobipulator.planning.search import SearchPlanner
from mobipulator.robot import DEFAULT_ROBOT
from mobipulator.scenario import load_scenario
from mobipulator.sim import simulate
from mobipulator.world import World
from support import work

ROOT = Path(__file__).resolve().parents[2]


def test_rectangle_clearance_pairs_equals_rectangle_clearance() -> None:
    rng = np.random.default_rng(3)
    for _ in range(30):
        T = np.c_[rng.uniform(-0.3, 0.3, (40, 2)), rng.uniform(-3, 3, 40)]
        size = rng.uniform(0.05, 0.3, 2)
        k = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.02, 0.15, k)
        poly = np.c_[rad * np.cos(ang), rad * np.sin(ang)] + rng.uniform(-0.1, 0.1, 2)
        ref = geometry.rectangle_clearance(T, size, poly)
        padded = np.concatenate([poly, np.repeat(poly[-1:], 2, 0)])  # 2 repeated vertices
        got = geometry.rectangle_clearance_pairs(T, size, np.broadcast_to(padded, (40, k + 2, 2)))
        np.testing.assert_allclose(got, ref, atol=1e-12)


def test_broad_phase_is_a_lower_bound_and_exact_near_obstacles() -> None:
    task = hard_task(0, "clutter")
    world, robot = task.scenario.world, task.scenario.robot
    rng = np.random.default_rng(0)
    T = np.c_[rng.uniform(0, world.desk_size[0], 3000), rng.uniform(0, world.desk_size[1], 3000)]
    T = np.c_[T, rng.uniform(-np.pi, np.pi, 3000)]
    S = np.broadcast_to(task.scenario.shape_start, T.shape)
    exact = clearance_matrix(world, robot, T, S)
    got = MotionChecker(world, robot)._clear(T, S)
    assert np.all(got <= exact + 1e-12)
    near = exact[:, -2:] < _FAR - world.margins.obstacles
    np.testing.assert_allclose(got[:, -2:][near], exact[:, -2:][near], atol=1e-12)
    assert near.any() and (~near).any()


def test_turn_in_place_turns_robot_and_sheet_about_the_rear_axle() -> None:
    T0 = np.array([0.3, 0.2, 0.4])
    S0 = np.array([-0.1, 0.02, 0.1])
    T1, S1 = run(DEFAULT_ROBOT, T0, S0, (turn_in_place(DEFAULT_ROBOT, -0.5, 4.0),))
    np.testing.assert_allclose(S1, S0, atol=1e-12)  # hands still: the sheet is carried
    Q0, Q1 = rear_axle_pose(DEFAULT_ROBOT, T0), rear_axle_pose(DEFAULT_ROBOT, T1)
    np.testing.assert_allclose(Q1[:2], Q0[:2], atol=1e-12)
    assert math.isclose(float(se2.wrap_angle(Q1[2] - Q0[2])), -0.5, abs_tol=1e-12)


@pytest.mark.parametrize("hand", [1, 2])
def test_single_hand_pivot_keeps_that_hand_still_on_the_sheet(hand: int) -> None:
    T0 = np.array([0.3, 0.2, 0.4])
    S0 = np.array([-0.1, 0.02, 0.1])
    seg = single_hand_pivot(DEFAULT_ROBOT, hand, 0.3, 4.0)
    T1, S1 = run(DEFAULT_ROBOT, T0, S0, (seg,))
    np.testing.assert_allclose(T1, T0, atol=1e-12)  # feet still: the robot stays put
    p = DEFAULT_ROBOT.wheel_positions()[hand - 1]
    np.testing.assert_allclose(se2.apply(S1, p), se2.apply(S0, p), atol=1e-12)
    assert math.isclose(float(S1[2] - S0[2]), 0.3, abs_tol=1e-12)
    assert np.abs(seg.wheel_speeds).max() == 4.0


@pytest.mark.parametrize("category", HARD_CATEGORIES)
def test_hard_tasks_are_valid_and_reproducible(category: str) -> None:
    a, b = hard_task(1, category), hard_task(1, category)
    sc = a.scenario
    np.testing.assert_array_equal(a.scenario.sheet_goal, b.scenario.sheet_goal)
    start = clearance_matrix(sc.world, sc.robot, sc.robot_start, sc.shape_start)
    assert start.min() >= 0.0
    if category == "small-witness":
        assert a.witness is not None
        sim = simulate(sc, a.witness)
        assert sim.ok and sim.goal_error()[0] < 1e-9
    if category == "clutter":
        assert 3 <= len(sc.world.obstacles) <= 6


def _walled(gap: float) -> object:
    """a4-corner on a 1.2 m desk, sheet goal on the far side of a wall with a gap of ``gap``."""
    sc = load_scenario(ROOT / "scenarios" / "a4-corner.toml")
    W, D = 1.2, 0.6
    x = 0.83
    wall = np.array([[x - 0.01, gap], [x + 0.01, gap], [x + 0.01, D + 0.05], [x - 0.01, D + 0.05]])
    world = World(np.array([W, D]), sc.world.sheet_size, (wall,), sc.world.margins)
    return replace(sc, world=world, sheet_goal=np.array([1.0, 0.3, 0.0]))


def test_wall_across_the_desk_is_infeasible_at_once_whatever_the_budget() -> None:
    sc = _walled(-0.05)
    res = SearchPlanner().plan(sc, time_budget=1e9)  # type: ignore[arg-type]
    # At once: counted in work units (about 2 s of an idle core is 4000), not on the wall clock.
    assert res.budget is not None and res.budget.work_used < 4000
    assert res.status is PlanningStatus.INFEASIBLE
    assert "another free region" in res.reason and res.stats["expansions"] == 0
    # A gap the sheet fits through (its centre needs 2 x 0.11 m) is no proof.
    open_ = _walled(0.25)
    assert separated(open_.world, open_.sheet_start, open_.sheet_goal) is None  # type: ignore[attr-defined]
    # Nor is a proof claimed once the deadline has passed.
    assert separated(sc.world, sc.sheet_start, sc.sheet_goal, deadline=0.0) is None  # type: ignore[attr-defined]


def test_small_desk_is_solved_by_a_finer_restart() -> None:
    # The starting resolution runs out of states on this 0.5 x 0.4 m desk (the old planner
    # returned APPROXIMATE after a few expansions); the finer restart finds a plan.
    sc = hard_task(1, "small-witness").scenario
    res = SearchPlanner().plan(sc, **work(30.0))  # takes about 1 s on an idle core
    assert res.status is PlanningStatus.EXACT, res.reason
    assert res.stats["resolution_level"] >= 1
    sim = simulate(sc, res.plan)
    assert sim.ok
    np.testing.assert_allclose(sim.final.T_desk_robot, res.predicted_final.T_desk_robot, atol=1e-6)
    assert sim.goal_error()[0] <= sc.tolerance[0]


def test_planning_benchmark_runs(tmp_path: Path) -> None:
    out = tmp_path / "r.md"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "planning.py"), "--suite", "hard"]
    cmd += ["--categories", "small-witness", "--per-category", "1", "--workers", "1"]
    cmd += ["--budget", "0.5", "--out", str(out), "--baseline-src", str(ROOT / "src")]
    done = subprocess.run(
        [*cmd, "--reference-budget", "1"], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[:3000]
    text = out.read_text()
    for planner in ("search", "search@base", "seed", "search@ref"):
        assert f"| {planner} | small-witness | 1 |" in text
    assert "Plan duration at the budget over the duration found with 1 s" in text
    assert "| category | n | median ratio | max ratio | reversals | switches | segments |" in text
    assert (
        "| planner | category | plans | carry | regrasp | four-wheel | null-space | side-drag |"
        in text
    )
    bad = subprocess.run([*cmd[:4], "--categories", "nope"], capture_output=True, text=True)
    assert bad.returncode == 2 and "nope" in bad.stderr


def test_backward_search_plan_reversed_is_valid_from_the_start() -> None:
    from mobipulator.planning.search import Backward, SearchOptions, _levels, _Run

    sc = hard_task(17, "corner2").scenario  # goal 1-2 cm from two desk edges
    t0 = time.perf_counter()
    run_ = _Run(SearchOptions(), sc, 60.0, t0)
    assert run_.prepare() is None
    res = Backward(0, 1.0).run(run_, _levels(run_.o, sc.robot.b)[0])
    assert res is not None and res.status is PlanningStatus.EXACT, res and res.reason
    sim = simulate(sc, res.plan)  # the forward task, from its own start
    assert sim.ok
    assert sim.goal_error()[0] <= 1e-6
    np.testing.assert_allclose(sim.final.T_desk_robot, res.predicted_final.T_desk_robot, atol=1e-6)
