"""Stop while planning: the plan ends at its next budget check (the planning clock's
cancellation hook, :func:`mobipulator.planning.budget.cancellable`), the console says
"stopped", keeps no plan and starts no run."""

from __future__ import annotations

import threading
import time
import tomllib

import pytest

from mobipulator.planning.base import make_planner
from mobipulator.planning.budget import EndedBy, PlanningCancelled, cancellable
from mobipulator.scenario import scenario_from_dict

#: tests/test_signals.py's hard task: the search planner spends its whole budget on it.
HARD = (
    "[robot]\nstart = [0.198689, 0.199625, 0.214097]\n[desk]\nsize = [0.5, 0.4]\n"
    '[sheet]\npreset = "A4"\nstart = [0.335116, 0.213794, 2.96493]\n'
    "goal = [0.26949, 0.16504, 0.302441]\n"
)


class CancelAfter(threading.Event):
    """An event that reads as set from its ``k``-th look on (the ``k``-th budget check)."""

    def __init__(self, k: int) -> None:
        super().__init__()
        self.k = k
        self.looks = 0

    def is_set(self) -> bool:
        self.looks += 1
        return self.looks >= self.k


@pytest.mark.parametrize("k", [1, 37, 400])
def test_a_cancelled_plan_ends_at_its_next_budget_check(k: int) -> None:
    sc = scenario_from_dict(tomllib.loads(HARD), "hard")
    event = CancelAfter(k)
    with cancellable(event), pytest.raises(PlanningCancelled) as info:
        make_planner("search").plan(sc, time_budget=60.0, work_budget=200_000)
    report = info.value.report
    assert report.ended_by is EndedBy.CANCELLED
    # The check that saw the event set was the last one: k reads of the clock, no more.
    assert event.looks == k
    assert info.value.checks == k
    assert report.work_used < k  # the cancelled read is no work; uncounted() reads neither
    assert f"budget check {k} " in str(info.value)
    assert report.to_dict()["ended_by"] == "cancelled"


def test_a_plan_outside_the_scope_is_not_cancelled() -> None:
    sc = scenario_from_dict(tomllib.loads(HARD), "hard")
    event = threading.Event()
    event.set()
    with cancellable(event):
        pass  # the scope ended: later plans do not see its event
    res = make_planner("search").plan(sc, time_budget=60.0, work_budget=500)
    assert res.budget is not None and res.budget.ended_by is EndedBy.WORK


def test_stop_while_planning_ends_the_plan_and_starts_no_run() -> None:
    from mobipulator.console.session import Console, ConsoleConfig, ConsoleStatus

    # A wall budget of 120 s on the hard task: only the cancellation can end it soon.
    config = ConsoleConfig(time_budget=120.0, open_loop=True)  # (closed loop: margins too wide)
    console = Console(tomllib.loads(HARD), "hard.toml", config)
    console.start_plan("tester")
    end = time.monotonic() + 30
    while console.status is ConsoleStatus.PLANNING and time.monotonic() < end:
        if console.plan_started is not None and time.monotonic() - console.plan_started > 0.5:
            break
        time.sleep(0.01)
    assert console.status is ConsoleStatus.PLANNING
    t0 = time.monotonic()
    console.stop("tester")
    assert console.status is ConsoleStatus.STOPPING
    assert console.worker is not None
    console.worker.join(10.0)
    took = time.monotonic() - t0
    assert not console.worker.is_alive()
    # Generous wall bound (a loaded 2-core machine); the budget-check bound is the test above.
    assert took < 5.0, took
    status = console.status_dict("tester")
    assert status["status"] == "stopped"
    assert "planning stopped: planning cancelled at its budget check" in status["message"]
    assert status["plan_cancelled"]["ended_by"] == "cancelled"
    assert status["plan_cancelled"]["work_used"] > 0
    assert status["has_plan"] is False and console.planning is None
    assert status["run_version"] == 0 and console.result is None


def test_stop_while_the_executor_plans_inside_a_run_keeps_the_run() -> None:
    import math

    from mobipulator.console.session import Console, ConsoleConfig, ConsoleStatus

    # Go without a plan: the executor plans the hard task itself, with a wall budget of 60 s
    # (the scenario's margins: the widened ones make the start infeasible at once).
    executor = {"plan_budget_s": 60.0, "budget_kind": "time", "plan_margin_m": 0.0}
    config = ConsoleConfig(speed=math.inf, executor=executor)
    console = Console(tomllib.loads(HARD), "hard.toml", config)
    console.start_run("tester")
    # The world stands while the executor plans: wait until its time has stood for 0.3 s.
    end = time.monotonic() + 30
    seen, since = -1.0, time.monotonic()
    while console.status is ConsoleStatus.RUNNING and time.monotonic() < end:
        t = console.live.time_s
        if t != seen:
            seen, since = t, time.monotonic()
        elif t > 0 and time.monotonic() - since > 0.3:
            break
        time.sleep(0.01)
    assert console.status is ConsoleStatus.RUNNING
    t0 = time.monotonic()
    console.stop("tester")
    assert console.worker is not None
    console.worker.join(10.0)
    took = time.monotonic() - t0
    assert not console.worker.is_alive()
    assert took < 5.0, took  # generous wall bound; the budget-check bound: tests/control
    status = console.status_dict("tester")
    assert status["status"] == "stopped"
    # The world stood from the request on (it does not step while the executor plans).
    assert status["stop"]["stopped_at_s"] == status["stop"]["requested_at_s"] == seen
    # The run's result, events and log are kept, and they say the plan was cancelled.
    result = console.result
    assert result is not None and status["run_version"] == 1
    stop = result.events[-1]
    assert stop.kind == "stop"
    assert stop.detail.startswith("planning stopped: planning cancelled at its budget check ")
    assert result.reason.startswith(stop.detail) and result.plans == ()
    assert 0.3 < result.planning_time_s < 60.0
    assert result.time_s == pytest.approx(seen)  # nothing moved after the planning began
    assert stop.detail in console.run_log
    assert any(e["kind"] == "stop" and e["text"] == stop.detail for e in console.log)
