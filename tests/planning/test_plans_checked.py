"""Plans are checked: the exact simulator confirms what the planners predict (issue item 4).

For every example scenario (scenarios/*.toml) and a seeded random sample of generated tasks, each
planner's plan is run from the start by the exact simulator, an independent run of the whole
schedule: it reports no violation, keeps every wheel within its speed limit and ends in the state
the planner predicted, to 1e-6. The search planner reaches the goal on all of them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.planning.base import PlanningResult, PlanningStatus, make_planner
from mobipulator.planning.search_tasks import CATEGORIES, random_task
from mobipulator.scenario import Scenario, load_scenario
from mobipulator.sim import simulate
from support import work

SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml"))


def check(sc: Scenario, res: PlanningResult) -> None:
    res.plan.check_speed_limit()
    sim = simulate(sc, res.plan)
    assert sim.ok, sim.events
    np.testing.assert_allclose(sim.final.T_desk_robot, res.predicted_final.T_desk_robot, atol=1e-6)
    np.testing.assert_allclose(
        sim.final.T_sheet_robot, res.predicted_final.T_sheet_robot, atol=1e-6
    )
    if res.status is PlanningStatus.EXACT:
        dpos, dth = sim.goal_error()
        assert dpos <= sc.tolerance[0] and dth <= sc.tolerance[1]


def test_there_are_example_scenarios() -> None:
    names = {p.stem for p in SCENARIOS}
    assert {"a4-corner", "a5-edge", "letter-obstacles", "a4-rotate"} <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_search_reaches_every_example_scenario(path: Path) -> None:
    sc = load_scenario(path)
    res = make_planner("search").plan(sc, **work(5.0))
    assert res.status is PlanningStatus.EXACT, res.reason
    check(sc, res)
    # The goal is met exactly, not merely within the tolerance: the last carry ends on it.
    assert np.all(
        np.abs(se2.wrap_pose(se2.relative(res.predicted_final.T_desk_sheet, sc.sheet_goal))) < 1e-9
    )


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_seed_plans_are_what_it_predicts(path: Path) -> None:
    sc = load_scenario(path)
    res = make_planner("seed").plan(sc, **work(5.0))
    assert res.status in set(PlanningStatus)
    check(sc, res)


@pytest.mark.parametrize("category", CATEGORIES)
@pytest.mark.parametrize("seed", [101, 202])
def test_random_tasks(category: str, seed: int) -> None:
    task = random_task(seed, category)
    sc = task.scenario
    # Feasible by construction: the witness reaches the goal without a violation.
    wit = simulate(sc, task.witness)
    assert wit.ok and wit.goal_error()[0] < 1e-9 and wit.goal_error()[1] < 1e-9
    if category == "rotate":
        assert abs(float(se2.wrap_angle(sc.sheet_goal[2] - sc.sheet_start[2]))) > np.radians(150)
    if category == "obstacles":
        assert sc.world.obstacles
    res = make_planner("search").plan(sc, **work(5.0))
    assert res.status is PlanningStatus.EXACT, res.reason
    check(sc, res)
    seed_res = make_planner("seed").plan(sc, **work(2.0))
    check(sc, seed_res)
