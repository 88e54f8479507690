"""Work budgets: the same plan at any machine speed, what ended a plan, the safety cap."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest

from mobipulator.errors import InvalidValueError
from mobipulator.planning import grasps
from mobipulator.planning.base import PlanningResult, PlanningStatus, make_planner
from mobipulator.planning.budget import (
    SECONDS_PER_UNIT,
    BudgetKind,
    Clock,
    EndedBy,
    check_work_budget,
    counts_work,
    now,
    uncounted,
)
from mobipulator.planning.hard_tasks import hard_task
from mobipulator.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[2]


def _slowed(monkeypatch: pytest.MonkeyPatch, factor: float) -> None:
    """Make the wall clock run ``factor`` times faster: a machine that many times slower (or
    that loaded) as every planner sees it."""
    real = time.perf_counter
    base = real()
    monkeypatch.setattr(time, "perf_counter", lambda: base + (real() - base) * factor)


def _fingerprint(res: PlanningResult) -> tuple[object, ...]:
    """Everything but the wall-clock figures, bit for bit."""
    segs = [
        (s.wheel_speeds.tobytes(), s.duration.hex(), s.label, s.mode) for s in res.plan.segments
    ]
    final = res.predicted_final.T_desk_robot.tobytes(), res.predicted_final.T_sheet_robot.tobytes()
    assert res.budget is not None
    return (res.status, res.reason, segs, final, repr(res.stats), res.budget.work_used)


@pytest.mark.parametrize(
    ("planner", "scenario", "work"),
    [
        ("search", lambda: hard_task(0, "small").scenario, 800),  # runs out of work (timeout)
        ("search", lambda: hard_task(0, "long").scenario, 400),  # exact
        ("seed", lambda: load_scenario(ROOT / "scenarios/fig7-sweep.toml"), 300),
    ],
)
def test_a_work_budget_gives_the_same_plan_on_a_machine_eight_times_slower(
    monkeypatch: pytest.MonkeyPatch, planner: str, scenario: Callable[[], Scenario], work: int
) -> None:
    sc = scenario()
    # The regrasp graphs cached per process are not counted: a cold cache counts the same.
    grasps._CACHE.clear()
    grasps._DEEP_CACHE.clear()
    idle = make_planner(planner).plan(sc, time_budget=120.0, work_budget=work)
    with monkeypatch.context() as m:
        _slowed(m, 8.0)
        loaded = make_planner(planner).plan(sc, time_budget=120.0, work_budget=work)
    assert _fingerprint(loaded) == _fingerprint(idle)
    assert idle.budget is not None and loaded.budget is not None
    assert idle.budget.kind is BudgetKind.WORK and idle.budget.limit == work
    assert 0 < idle.budget.work_used <= work
    want = EndedBy.WORK if idle.status is PlanningStatus.TIMEOUT else EndedBy.FINISHED
    assert idle.budget.ended_by is loaded.budget.ended_by is want
    assert idle.planning_time == idle.budget.wall_s > 0  # the wall clock, not the work's
    if idle.status is PlanningStatus.TIMEOUT:
        assert f"the work budget of {work} units" in idle.reason


def test_the_wall_clock_cap_ends_a_plan_and_is_reported() -> None:
    s = load_scenario(ROOT / "scenarios/fig7-sweep.toml")
    # Unbudgeted this takes seconds (points every 0.1 mm); the work budget would allow far more.
    res = make_planner("seed", step_length=0.0001).plan(s, time_budget=0.1, work_budget=10**7)
    assert res.status is PlanningStatus.TIMEOUT
    assert res.budget is not None and res.budget.ended_by is EndedBy.WALL
    assert res.budget.work_used < 10**7
    assert "the wall-clock cap of 0.1 s (work budget 10000000)" in res.reason


def test_a_time_budget_counts_the_work_too() -> None:
    res = make_planner("search").plan(hard_task(0, "long").scenario, time_budget=30.0)
    assert res.status is PlanningStatus.EXACT
    assert res.budget is not None and res.budget.kind is BudgetKind.TIME
    assert res.budget.ended_by is EndedBy.FINISHED and res.budget.limit == 30.0
    assert res.budget.work_used > res.stats["expansions"] > 0  # at least one check each


def test_clock_counts_reads_and_freezes_inside_uncounted() -> None:
    clock = Clock(60.0, 10)
    assert not counts_work()
    with clock.active():
        assert counts_work()
        assert now() == pytest.approx(SECONDS_PER_UNIT)
        with uncounted():
            assert now() == now() == pytest.approx(SECONDS_PER_UNIT)
        assert now() == pytest.approx(2 * SECONDS_PER_UNIT)
    assert clock.count == 2
    assert not counts_work()
    assert clock.seconds == pytest.approx(10 * SECONDS_PER_UNIT)
    assert clock.report(timed_out=False).ended_by is EndedBy.FINISHED
    assert clock.report(timed_out=True).ended_by is EndedBy.WORK
    wall = Clock(0.5)
    with wall.active():
        t = now()
    assert abs(t - time.perf_counter()) < 60 and wall.count == 1 and wall.kind is BudgetKind.TIME


@pytest.mark.parametrize("bad", [0, -3, 1.5, True, float("nan"), float("inf"), "100"])
def test_bad_work_budgets_are_refused(bad: object) -> None:
    with pytest.raises(InvalidValueError, match="work_budget"):
        check_work_budget(bad)
    with pytest.raises(InvalidValueError, match="work_budget"):
        make_planner("search").plan(hard_task(0, "long").scenario, work_budget=bad)  # type: ignore[arg-type]
    assert check_work_budget(None) is None and check_work_budget(7.0) == 7
