"""The closed loop takes its planner from the registry and plans with work budgets."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from control_support import GAIN, OFFSET, mismatched_world, scenario

from mobipulator.control.executor import (
    DEFAULT_PLANNER_OPTIONS,
    ExecutorOptions,
    plan_budget,
    run_closed_loop,
)
from mobipulator.control.result import RunResult, RunStatus
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.errors import InvalidValueError
from mobipulator.planning.base import PLANNERS, PlanningResult, register_planner
from mobipulator.planning.search import SearchPlanner
from mobipulator.scenario import Scenario

CALLS: list[tuple[float, int | None]] = []


class RecordingPlanner:
    """The search planner, recording the budgets it is given."""

    name = "recording"

    def __init__(self, **options: Any) -> None:
        self.inner = SearchPlanner(**options)

    def plan(
        self, scenario: Scenario, time_budget: float = 5.0, work_budget: int | None = None
    ) -> PlanningResult:
        CALLS.append((time_budget, work_budget))
        return self.inner.plan(scenario, time_budget, work_budget)


@pytest.fixture
def recording() -> Iterator[None]:
    register_planner("recording", RecordingPlanner, "the search planner, recorded")
    CALLS.clear()
    yield
    PLANNERS.unregister("recording")


def _run(**options: Any) -> RunResult:
    sc = scenario("a5-open")
    world = mismatched_world(sc, GAIN, OFFSET)
    return run_closed_loop(
        sc, world, SimulatedCamera(world, sc.sensing), ExecutorOptions(**options)
    )


def _outcome(r: RunResult) -> tuple[object, ...]:
    return (r.status, r.reason, r.replans, r.goal_error, r.final.T_desk_robot.tobytes())


def test_the_loop_plans_with_the_registered_planner_and_work_budgets(recording: None) -> None:
    # Another planner gets ExecutorOptions.planner as it is: the search planner's speed here.
    opts = {"speed_fraction": ExecutorOptions().speed_fraction, **DEFAULT_PLANNER_OPTIONS}
    mine = _run(planner_name="recording", planner=opts)
    assert mine.status is RunStatus.EXACT, mine.reason
    # The first plan: 10 s worth of work units (5e-4 s each) under a 120 s wall-clock cap.
    assert CALLS[0] == (120.0, 20000)
    assert all(work is not None for _, work in CALLS)
    # Work budgets: the registered wrapper and the search planner itself give the same run.
    assert _outcome(mine) == _outcome(_run())


def test_plan_budget_in_work_units_or_seconds() -> None:
    assert plan_budget(ExecutorOptions(), 3.0) == (120.0, 6000)
    assert plan_budget(ExecutorOptions(wall_cap_s=1.0), 3.0) == (3.0, 6000)  # cap >= budget
    assert plan_budget(ExecutorOptions(budget_kind="time"), 3.0) == (3.0, None)


def test_unknown_planner_and_budget_kind_are_refused() -> None:
    with pytest.raises(InvalidValueError, match=r"planner.*'nope'.*one of \["):
        ExecutorOptions(planner_name="nope")
    with pytest.raises(InvalidValueError, match="budget_kind"):
        ExecutorOptions(budget_kind="cpu")
    with pytest.raises(InvalidValueError, match="wall_cap_s"):
        ExecutorOptions(wall_cap_s=float("nan"))
    assert np.isfinite(ExecutorOptions().wall_cap_s)
