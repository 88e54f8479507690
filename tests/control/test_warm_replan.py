"""Warm-started replans: a rejoin of the plan being followed, valid in the exact simulator."""

from __future__ import annotations

import numpy as np
import pytest
from control_support import OFFSET, mismatched_world, scenario

from mobipulator import se2
from mobipulator.control.executor import (
    ExecutorOptions,
    planner_options,
    planning_scenario,
    run_closed_loop,
)
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.control.tracking import PlanReference
from mobipulator.planning.base import PlanningStatus
from mobipulator.planning.search import SearchPlanner
from mobipulator.planning.warm import PreviousPlan, WarmStats, rejoin_candidates, warm_replan
from mobipulator.sim import simulate
from mobipulator.state import State
from support import work

OPTS = planner_options(ExecutorOptions())


@pytest.fixture(scope="module")
def first():  # type: ignore[no-untyped-def]
    sc = scenario("a4-corner")  # carries and regrasps
    start = State(np.asarray(sc.robot_start, float), sc.shape_start)
    psc = planning_scenario(sc, start, 0.003)
    res = SearchPlanner(**OPTS).plan(psc, **work(5.0))
    assert res.status is PlanningStatus.EXACT
    return sc, start, res.plan


def _exactly_valid(psc, plan) -> None:  # type: ignore[no-untyped-def]
    r = simulate(psc, plan)
    assert len(r.events) == 0
    dp, da = r.goal_error()
    assert dp <= psc.tolerance[0] and da <= psc.tolerance[1]


def test_a_rigid_skid_is_rejoined(first) -> None:  # type: ignore[no-untyped-def]
    sc, start, plan = first
    ref = PlanReference(plan, start)
    tau = 0.4 * ref.duration
    here, _ = ref.at(tau)
    # robot and sheet skidded together: the robot's pose on the sheet is the plan's
    slip = np.array([0.008, -0.006, np.radians(2.0)])
    T = se2.compose(slip, here.T_desk_robot)
    est = State(T, here.T_sheet_robot)
    psc = planning_scenario(sc, est, 0.003)
    stats = WarmStats()
    res = warm_replan(
        psc, PreviousPlan(plan, start, tau), 60.0, OPTS, stats=stats, work_budget=6000
    )
    assert res.stats["warm_start"] == "rejoin" and stats.rejoined == 1 and stats.cold == 0
    assert res.stats["rejoin_at_s"] >= tau
    # the previous plan's own segments from tau on (the first one cut there), with a bridge
    # of carries (hands still) inserted where it rejoins
    segs = res.plan.segments
    bridge = [i for i, x in enumerate(segs) if x.label == "rejoin"]
    assert 1 <= len(bridge) <= 5 and bridge == list(range(bridge[0], bridge[-1] + 1))
    assert all(abs(segs[i].wheel_speeds[:2]).max() == 0 for i in bridge)
    own = [x for x in segs if x.label != "rejoin"]
    t_end = np.cumsum([x.duration for x in plan.segments])
    tail = [x for x, t1 in zip(plan.segments, t_end, strict=True) if t1 > tau + 1e-12]
    assert len(own) == len(tail) >= 2
    for a, b in zip(own, tail, strict=True):
        assert a.label == b.label and np.array_equal(a.wheel_speeds, b.wheel_speeds)
    assert sum(x.duration for x in own) == pytest.approx(ref.duration - tau, abs=1e-9)
    # the bridge stands at the boundary the result names
    assert sum(x.duration for x in own[: bridge[0]]) == pytest.approx(
        res.stats["rejoin_at_s"] - tau, abs=1e-9
    )
    _exactly_valid(psc, res.plan)


def test_a_wrong_shape_is_planned_cold(first) -> None:  # type: ignore[no-untyped-def]
    sc, start, plan = first
    ref = PlanReference(plan, start)
    tau = 0.4 * ref.duration
    here, _ = ref.at(tau)
    # the hands slipped 15 mm on the sheet: the rest of the plan would end 15 mm off
    S = se2.compose(here.T_sheet_robot, np.array([-0.015, 0.0, 0.0]))
    est = State(here.T_desk_robot, S)
    psc = planning_scenario(sc, est, 0.003)
    prev = PreviousPlan(plan, start, tau)
    assert rejoin_candidates(psc, prev, SearchPlanner(**OPTS).options) == []
    stats = WarmStats()
    # 3 s of work on any machine (a wall-clock budget ran out on a loaded one); 60 s: the cap
    res = warm_replan(psc, prev, 60.0, OPTS, stats=stats, work_budget=6000)
    assert res.stats["warm_start"] == "cold" and stats.cold == 1
    assert res.status is PlanningStatus.EXACT
    _exactly_valid(psc, res.plan)


def test_executor_replans_warm_and_the_plans_are_valid() -> None:
    sc = scenario("a5-open")
    world = mismatched_world(sc, [1.1, 0.9, 0.9, 1.1], OFFSET)
    options = ExecutorOptions(tube_position_m=0.0025, warm_start=True)
    r = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), options)
    assert r.reached
    replans = [e for e in r.events if e.kind == "replan"]
    rejoined = [k for k, e in enumerate(replans, start=1) if e.data["warm_start"] == "rejoin"]
    assert len(rejoined) >= 2
    for k in rejoined:
        margin = replans[k - 1].data["margin_m"]
        psc = planning_scenario(sc, r.plan_starts[k], margin)
        plan = r.plans[k][1]
        assert plan.metadata["warm_start"] == "rejoin"
        _exactly_valid(psc, plan)


def test_cli_flag(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from control_support import SCENARIOS

    from mobipulator.cli import main

    assert main(["run", str(SCENARIOS / "a5-open.toml"), "--warm-replans", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "exact"
