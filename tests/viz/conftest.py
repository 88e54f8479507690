"""Shared results for the viewer tests (session-scoped: each is simulated once)."""

from __future__ import annotations

import pytest
from viz_support import PLANS, obstacle_scenario

from mobipulator.scenario import default_scenario
from mobipulator.schedule import Segment, load_plan
from mobipulator.sim import SimResult, simulate


@pytest.fixture(scope="session")
def carry_result() -> SimResult:
    return simulate(default_scenario(), load_plan(PLANS / "carry-and-turn.json"))


@pytest.fixture(scope="session")
def park_result() -> SimResult:
    return simulate(default_scenario(), load_plan(PLANS / "parallel-park.json"))


@pytest.fixture(scope="session")
def long_result() -> SimResult:
    """About 22 s of the example plans in a row, run past its violations (four events)."""
    segs: list[Segment] = []
    names = ["parallel-park", "sweep", "sheet-parallel-park"]
    for name in [*names, "carry-and-turn", *names]:
        segs += load_plan(PLANS / f"{name}.json").segments
    plan = load_plan(PLANS / "sweep.json").with_segments(segs)
    return simulate(default_scenario(), plan, stop_on_violation=False)


@pytest.fixture(scope="session")
def obstacle_result() -> SimResult:
    """Stops at the sheet touching the obstacle, before the plan's end."""
    return simulate(obstacle_scenario(), load_plan(PLANS / "carry-and-turn.json"))


@pytest.fixture(scope="session")
def unchecked_result() -> SimResult:
    return simulate(default_scenario(), load_plan(PLANS / "sweep.json"), check_constraints=False)


@pytest.fixture(scope="session")
def friction_result() -> SimResult:
    """The carry-and-turn plan on the friction model: the turns slip, the ideal ghost differs."""
    from mobipulator.sim import physics_for

    sc = default_scenario()
    plan = load_plan(PLANS / "carry-and-turn.json")
    return simulate(sc, plan, physics=physics_for(sc, "friction", robot=plan.robot))
