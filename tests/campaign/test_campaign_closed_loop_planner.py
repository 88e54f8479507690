"""A campaign's closed-loop mode plans with the spec's planner, looked up in the registry."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mobipulator.campaign.run import make_task, run_task
from mobipulator.campaign.spec import load_spec
from mobipulator.planning.base import PLANNERS, PlanningResult, register_planner
from mobipulator.planning.search import SearchPlanner
from mobipulator.scenario import Scenario
from support import ROOT

SPEC = f"""
name = "closed-planner"
scenarios = ["{ROOT}/scenarios/a5-open.toml"]
runs = 1
seed = 3
planner = "campaign-recording"
mode = ["closed-loop"]
"""

CALLS: list[tuple[dict[str, Any], int | None, PlanningResult]] = []


class RecordingPlanner:
    """The search planner, recording its options, budgets and results."""

    def __init__(self, **options: Any) -> None:
        self.options = options
        self.inner = SearchPlanner(**options)

    def plan(
        self, scenario: Scenario, time_budget: float = 5.0, work_budget: int | None = None
    ) -> PlanningResult:
        result = self.inner.plan(scenario, time_budget, work_budget)
        CALLS.append((self.options, work_budget, result))
        return result


@pytest.fixture
def recording() -> Iterator[None]:
    register_planner("campaign-recording", RecordingPlanner, "the search planner, recorded")
    CALLS.clear()
    yield
    PLANNERS.unregister("campaign-recording")


def test_the_closed_loop_plans_with_the_specs_planner(recording: None, tmp_path: Path) -> None:
    (tmp_path / "spec.toml").write_text(SPEC)
    spec = load_spec(tmp_path / "spec.toml")
    assert spec.planner == "campaign-recording"
    (row,) = run_task(make_task(spec, 0, 0))
    assert row["mode"] == "closed-loop" and row["status"] == "reached", row["error"]
    # Every plan of the run is the registered planner's, each with a work budget; the row's
    # plan cells are those of its first plan.
    assert len(CALLS) == 1 + row["replans"]
    assert all(work is not None and work >= 1 for _, work, _ in CALLS)
    first = CALLS[0][2].plan
    assert row["segments"] == len(first.segments)
    assert row["plan_duration_s"] == pytest.approx(first.duration)
    # Another planner than the search planner gets the executor's planner options as they are.
    assert CALLS[0][0] == {"turning_radius": 0.25}
