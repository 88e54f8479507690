"""Replans under skid: progress is not counted against max_replans; a tube exit widens the
planner's carry arcs."""

from __future__ import annotations

import pytest
from control_support import GAIN, OFFSET, benchmark_friction_config, mismatched_world, scenario

from mobipulator.control.executor import ExecutorOptions, RunStopped, _ClosedLoop
from mobipulator.control.replanning import Replanner
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.errors import InvalidValueError

TUBE = "the sheet left the tube around the plan (20.3 mm, 6.0 deg)"
BLOCKED = "the next step would break sheet_on_desk at the estimate"


def loop(**options: object) -> tuple[Replanner, list[float]]:
    """A closed loop's replanner whose planner is replaced by a recorder of the radius it is
    asked for."""
    sc = scenario()
    world = mismatched_world(sc, GAIN, OFFSET)
    opts = ExecutorOptions(**options)
    cl = _ClosedLoop(sc, world, SimulatedCamera(world, sc.sensing), opts).replanner
    asked: list[float] = []

    def plan(budget: float, why: str, *args: object, **kwargs: object) -> object:
        asked.append(cl.radius_scale)
        return object()

    cl.plan = plan  # type: ignore[method-assign]
    cl.drive.stand_still = lambda duration: None  # type: ignore[method-assign]
    return cl, asked


def test_a_tube_exit_widens_the_arcs_and_a_refused_command_does_not() -> None:
    cl, asked = loop()
    cl.replan_distance = 0.0  # no progress: every replan counts
    cl.replan(BLOCKED)
    for _ in range(3):
        cl.replan(TUBE)
    assert asked == pytest.approx([1.0, 1.6, 2.56, 2.6])
    cl, asked = loop(radius_growth=1.0)
    cl.replan_distance = 0.0
    cl.replan(TUBE)
    assert asked == [1.0]


def test_replans_that_bring_the_sheet_closer_are_not_counted() -> None:
    cl, _ = loop(max_replans=2, max_total_replans=5)
    _, ep, ea = cl.drive.estimated_error()
    here = ep + 0.1 * ea
    cl.replan_distance = 0.0  # the sheet was at its goal: no progress
    cl.replan(TUBE)
    cl.replan(TUBE)
    with pytest.raises(RunStopped, match="the 2 replans allowed are spent"):
        cl.replan(TUBE)
    cl, _ = loop(max_replans=2, max_total_replans=5)
    for _ in range(4):
        cl.replan_distance = here + 0.03  # 3 cm further at the last plan: progress
        cl.replan(TUBE)
    assert cl.replans == 4 and cl.counted_replans == 0
    cl.replan_distance = here + 0.03
    cl.replan(TUBE)
    with pytest.raises(RunStopped, match="the 5 replans allowed in all are spent"):
        cl.replan(TUBE)


def test_bad_replan_options_are_refused() -> None:
    with pytest.raises(InvalidValueError, match="radius_growth"):
        ExecutorOptions(radius_growth=0.5)
    with pytest.raises(InvalidValueError, match="max_total_replans"):
        ExecutorOptions(max_total_replans=-1)
    with pytest.raises(InvalidValueError, match="replan_progress_m"):
        ExecutorOptions(replan_progress_m=-0.01)


def benchmark_world(name: str, seed: int) -> tuple[object, object]:
    """The scenario and friction world of benchmarks/closed_loop.py's run ``seed``."""
    from dataclasses import replace

    import numpy as np

    from mobipulator.sim.factory import physics_for

    sc = scenario(name)
    sc = replace(sc, sensing=replace(sc.sensing, seed=seed))
    p = benchmark_friction_config(sc, seed)
    return sc, physics_for(replace(sc, physics=p), rng=np.random.default_rng(seed))


def test_wider_arcs_after_a_skid_reach_the_goal() -> None:
    """fig5-parallel-park, benchmark seed 29 (weak feet, sticky sheet: a 0.25 m carry arc
    turns at a quarter of its rate): the plans that kept skidding out of the tube spent the 8
    replans 113 mm from the goal; widening the arcs after a tube exit reaches it."""
    import math

    from mobipulator.control.executor import run_closed_loop
    from mobipulator.control.result import sheet_goal_error

    def true_error(options: ExecutorOptions) -> tuple[float, float]:
        sc, world = benchmark_world("fig5-parallel-park", 29)
        run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), options)  # type: ignore[arg-type]
        ep, ea = sheet_goal_error(world.state, sc.sheet_goal)  # type: ignore[attr-defined]
        return float(ep), math.degrees(float(ea))

    ep, ea = true_error(ExecutorOptions())
    assert ep < 0.002 and ea < 1.0
    ep_old, _ = true_error(ExecutorOptions(radius_growth=1.0, max_total_replans=8))
    assert ep_old > 0.02


def test_a_partial_plan_is_planned_again_with_the_longer_budget(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A replan whose budget ran out (a partial plan, "timeout") is made again with the first
    plan's budget, and the run keeps the second plan; one replan is recorded."""
    import mobipulator.control.replanning as rp
    from mobipulator.schedule import Plan, Segment

    sc = scenario()
    world = mismatched_world(sc, GAIN, OFFSET)
    cl = _ClosedLoop(sc, world, SimulatedCamera(world, sc.sensing), ExecutorOptions()).replanner
    cl.drive.stand_still = lambda duration: None  # type: ignore[method-assign]
    short = Plan(sc.robot, (Segment([0.0, 0.0, 1.0, 1.0], 0.5),))
    full = Plan(sc.robot, (Segment([0.0, 0.0, 1.0, 1.0], 2.0),))
    budgets: list[float] = []

    def fake(scenario, start, options, budget, margin, previous=None, radius_scale=1.0):  # type: ignore[no-untyped-def]
        budgets.append(budget)
        if budget < 5.0:
            return short, "timeout: the time budget of 3 s ran out", 0.01
        return full, "exact: the goal is reached", 0.01

    monkeypatch.setattr(rp, "plan_once", fake)
    cl.replan_distance = 0.0
    ref = cl.replan(BLOCKED)
    assert ref is not None and ref.duration == 2.0
    assert budgets == [3.0, 10.0]
    replans = [e for e in cl.drive.rec.events if e.kind in ("plan", "replan")]
    assert len(replans) == 1 and "(again, with 10 s)" in replans[0].detail
