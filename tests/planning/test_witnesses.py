"""Witness plans of hard tasks (benchmarks/witnesses): certified plans that prove them feasible."""

from __future__ import annotations

from pathlib import Path

import pytest

from mobipulator.planning.hard_tasks import hard_task
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.schedule import load_plan
from mobipulator.sim import simulate

WITNESSES = sorted(
    (Path(__file__).resolve().parents[2] / "benchmarks" / "witnesses").glob("*.json")
)


def test_the_small_desk_tasks_the_planner_misses_have_witnesses() -> None:
    names = {p.name for p in WITNESSES}
    assert {"small-3.plan.json", "small-12.plan.json"} <= names


@pytest.mark.parametrize("path", WITNESSES, ids=lambda p: p.name)
def test_witness_plan_reaches_its_task_goal_validly(path: Path) -> None:
    category, seed = path.name.removesuffix(".plan.json").rsplit("-", 1)
    sc = hard_task(int(seed), category).scenario
    plan = load_plan(path)
    sim = simulate(sc, plan)
    assert sim.ok, sim.events[:1]
    dpos, dth = sim.goal_error()
    assert dpos <= sc.tolerance[0] and dth <= sc.tolerance[1]
    plan.check_speed_limit()
    # The certified validator agrees with the simulator.
    checker = MotionChecker(sc.world, sc.robot)
    assert checker.check([Candidate(sc.robot_start, sc.shape_start, plan.segments)])[0]


def test_benchmark_marks_failures_that_have_a_witness() -> None:
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "planning.py"
    spec = importlib.util.spec_from_file_location("planning_benchmark", path)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.witness_note("small", 3) == (
        ", feasible (witness plan: benchmarks/witnesses/small-3.plan.json)"
    )
    assert bench.witness_note("small", 14) == ""
