"""The search planner: statuses and reasons, the budget, the weights, the robot goal, its parts.

Plans are checked against the exact simulator (an independent run of the whole schedule) in
tests/planning/test_plans_checked.py; here every plan that is used is checked the same way.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.cli import main
from mobipulator.constraints import clearance_matrix
from mobipulator.errors import InvalidValueError
from mobipulator.planning.base import PlanningResult, PlanningStatus, make_planner
from mobipulator.planning.grasps import edge_coordinates, grasp_graph
from mobipulator.planning.metrics import CostWeights, plan_metrics, segment_counts
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.primitives import carry, hand_pivot, hand_slide, null_slide, run
from mobipulator.planning.search import SearchPlanner
from mobipulator.robot import DEFAULT_ROBOT
from mobipulator.scenario import Scenario, default_scenario, load_scenario
from mobipulator.schedule import Plan, Segment, load_plan
from mobipulator.sim import simulate
from mobipulator.world import World
from support import work

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def corner() -> Scenario:
    return load_scenario(ROOT / "scenarios" / "a4-corner.toml")


@pytest.fixture(scope="module")
def corner_result(corner: Scenario) -> PlanningResult:
    return SearchPlanner().plan(corner, **work(10.0))


def assert_valid(sc: Scenario, res: PlanningResult) -> None:
    res.plan.check_speed_limit()
    sim = simulate(sc, res.plan)
    assert sim.ok, sim.events
    np.testing.assert_allclose(sim.final.T_desk_robot, res.predicted_final.T_desk_robot, atol=1e-6)
    np.testing.assert_allclose(
        sim.final.T_sheet_robot, res.predicted_final.T_sheet_robot, atol=1e-6
    )


# ---------------------------------------------------------------------------------------------
# Primitives: each does what its docstring says, checked with the exact model.


def test_carry_segment_is_a_reeds_shepp_arc_of_the_rear_axle() -> None:
    r, L = 0.1, 0.05
    seg = carry(DEFAULT_ROBOT, "L", L, r, 6.0)
    assert abs(seg.wheel_speeds).max() == pytest.approx(6.0)
    T, S = run(DEFAULT_ROBOT, np.zeros(3), np.array([-0.2, 0.0, 0.0]), [seg])
    Q = se2.compose(T, np.array([-DEFAULT_ROBOT.a, 0.0, 0.0]))
    Q0 = np.array([-DEFAULT_ROBOT.a, 0.0, 0.0])
    phi = L / r  # left arc about the centre (Q0x, r)
    expect = np.array([Q0[0] + r * math.sin(phi), r - r * math.cos(phi), phi])
    np.testing.assert_allclose(Q, expect, atol=1e-12)
    np.testing.assert_allclose(S, [-0.2, 0.0, 0.0], atol=1e-15)  # hands still: shape unchanged


def test_hand_pivot_turns_about_the_front_axle_and_leaves_the_robot_still() -> None:
    S0 = np.array([-0.15, 0.01, 0.2])
    T, S = run(DEFAULT_ROBOT, np.array([0.3, 0.3, 0.1]), S0, [hand_pivot(DEFAULT_ROBOT, 0.4, 6.0)])
    np.testing.assert_allclose(T, [0.3, 0.3, 0.1], atol=1e-15)
    H0 = se2.apply(S0, [DEFAULT_ROBOT.a, 0.0])
    np.testing.assert_allclose(se2.apply(S, [DEFAULT_ROBOT.a, 0.0]), H0, atol=1e-12)
    assert S[2] - S0[2] == pytest.approx(0.4)


def test_slides_hand_moves_the_sheet_null_space_moves_the_robot() -> None:
    T0, S0 = np.array([0.3, 0.3, 0.5]), np.array([-0.15, 0.0, 0.0])
    P0 = se2.compose(T0, se2.inverse(S0))
    T, S = run(DEFAULT_ROBOT, T0, S0, [null_slide(DEFAULT_ROBOT, 0.02, 6.0)])
    np.testing.assert_allclose(se2.compose(T, se2.inverse(S)), P0, atol=1e-12)  # sheet still
    np.testing.assert_allclose(S, [-0.13, 0.0, 0.0], atol=1e-12)
    T, S = run(DEFAULT_ROBOT, T0, S0, [hand_slide(DEFAULT_ROBOT, 0.02, 6.0)])
    np.testing.assert_allclose(T, T0, atol=1e-15)  # robot still
    np.testing.assert_allclose(S, [-0.13, 0.0, 0.0], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# The motion validator against the exact simulator.


def test_validator_never_accepts_what_the_simulator_refuses() -> None:
    sc = default_scenario()
    checker = MotionChecker(sc.world, sc.robot)
    rng = np.random.default_rng(7)
    T0 = np.asarray(sc.robot_start, float)
    cands = []
    for _ in range(60):
        segs = tuple(
            carry(sc.robot, str(rng.choice(["L", "S", "R"])), rng.uniform(-0.05, 0.2), 0.1, 6.0)
            for _ in range(3)
        )
        cands.append(Candidate(T0, sc.shape_start, segs))
    ok = checker.check(cands)
    sims = [simulate(sc, Plan(sc.robot, c.segments)).ok for c in cands]
    assert not np.any(ok & ~np.array(sims))  # accepted => the simulator agrees
    sim_ok = np.array(sims)
    assert ok.sum() >= 10 and (~sim_ok).sum() >= 10  # both outcomes occur
    assert ok.sum() >= 0.8 * sim_ok.sum()  # and the validator is not much stricter


# ---------------------------------------------------------------------------------------------
# The regrasp graph.


@pytest.mark.parametrize("size", [(0.297, 0.210), (0.210, 0.148), (0.2794, 0.2159)])
def test_grasp_graph_walks_round_every_corner(size: tuple[float, float]) -> None:
    world = World(np.array([1.0, 1.0]), np.array(size))
    g = grasp_graph(DEFAULT_ROBOT, world, 6.0)
    assert len(g.grasps) >= 8
    names = [x.name for x in g.grasps]
    pivots = [(i, j) for (i, j) in g.links if g.grasps[i].edge != g.grasps[j].edge]
    assert len(pivots) == 8  # four corners, both directions
    for (i, j), segs in g.links.items():
        _, S = run(DEFAULT_ROBOT, np.zeros(3), g.grasps[i].T_sheet_robot, segs)
        d = se2.relative(S, g.grasps[j].T_sheet_robot)
        np.testing.assert_allclose(se2.wrap_pose(d), 0.0, atol=1e-9, err_msg=f"{names[i]}")
        assert all(s.wheel_speeds[2:].max() == 0 == s.wheel_speeds[2:].min() for s in segs)
    for x in g.grasps:
        depth, _, tilt = edge_coordinates(
            DEFAULT_ROBOT, x.edge, world.sheet_half_extent, x.T_sheet_robot
        )
        assert depth == pytest.approx(g.depth) and tilt == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# Statuses and reasons.


def test_corner_needs_a_regrasp_to_the_inner_side(
    corner: Scenario, corner_result: PlanningResult
) -> None:
    res = corner_result
    assert res.status is PlanningStatus.EXACT, res.reason
    assert_valid(corner, res)
    # The start grasp (x- edge) would put the feet off the desk at the goal.
    T_bad = se2.compose(corner.sheet_goal, corner.shape_start)
    assert clearance_matrix(corner.world, corner.robot, T_bad, corner.shape_start).min() < 0
    assert res.stats["goal_grasp"] != "start"
    assert any("regrasp" in s.label for s in res.plan.segments)


def test_infeasible_inputs_are_reported_without_search() -> None:
    sc = default_scenario()
    planner = SearchPlanner()
    off = planner.plan(sc.with_goal([0.9, 0.3, 0.0]))
    assert off.status is PlanningStatus.INFEASIBLE and "off the desk" in off.reason
    assert off.stats["expansions"] == 0 and not off.plan.segments
    tiny = dataclasses.replace(
        sc, world=dataclasses.replace(sc.world, sheet_size=np.array([0.06, 0.06]))
    )
    res = planner.plan(tiny)
    assert res.status is PlanningStatus.INFEASIBLE and "too small for the hands" in res.reason
    box = np.array([[0.45, 0.30], [0.55, 0.30], [0.55, 0.38], [0.45, 0.38]])
    blocked = dataclasses.replace(sc, world=dataclasses.replace(sc.world, obstacles=(box,)))
    res = planner.plan(blocked)
    assert res.status is PlanningStatus.INFEASIBLE and "obstacle" in res.reason
    assert res.stats["expansions"] == 0


FENCED = """
name = "fenced"
[robot]
start = [0.10, 0.30, 0.0]
[desk]
size = [1.0, 0.6]
[sheet]
preset = "A4"
start = [0.25, 0.30, 0.0]
goal = [0.65, 0.30, 0.0]
# Bars 2 cm from every edge of the sheet at its goal: the sheet fits, the robot does not.
[[obstacles]]
polygon = [[0.4715, 0.15], [0.4815, 0.15], [0.4815, 0.45], [0.4715, 0.45]]
[[obstacles]]
polygon = [[0.8185, 0.15], [0.8285, 0.15], [0.8285, 0.45], [0.8185, 0.45]]
[[obstacles]]
polygon = [[0.50, 0.415], [0.80, 0.415], [0.80, 0.425], [0.50, 0.425]]
[[obstacles]]
polygon = [[0.50, 0.175], [0.80, 0.175], [0.80, 0.185], [0.50, 0.185]]
"""


def test_goal_where_no_grasp_fits_is_infeasible(tmp_path: Path) -> None:
    path = tmp_path / "fenced.toml"
    path.write_text(FENCED)
    res = SearchPlanner().plan(load_scenario(path))
    assert res.status is PlanningStatus.INFEASIBLE
    # The fence also keeps the sheet out of the pen: the reachability proof comes first.
    assert "another free region" in res.reason and res.stats["expansions"] == 0
    assert main(["plan", str(path)]) == 1  # a planning result, not bad input


def test_budget_is_respected_and_timeout_reported(corner: Scenario) -> None:
    # Work budgets (the same outcome at any load): 20 units run out before the first
    # expansion; 600 are plenty.
    for units, want in ((20, PlanningStatus.TIMEOUT), (600, PlanningStatus.EXACT)):
        planner = SearchPlanner(extra_expansions=10**6)
        res = planner.plan(corner, time_budget=60.0, work_budget=units)
        assert res.budget is not None and res.budget.work_used <= 1.1 * units
        assert res.status is want
        if res.status is PlanningStatus.TIMEOUT:
            assert f"the work budget of {units} units" in res.reason
            if res.plan.segments:
                assert_valid(corner, res)


def test_bad_options_and_budget_are_refused() -> None:
    with pytest.raises(InvalidValueError, match="turning_radius"):
        SearchPlanner(turning_radius=-1.0)
    with pytest.raises(InvalidValueError, match="speed_fraction"):
        SearchPlanner(speed_fraction=1.5)
    with pytest.raises(InvalidValueError, match="planner option"):
        SearchPlanner(colour="red")
    with pytest.raises(InvalidValueError, match="time_budget"):
        SearchPlanner().plan(default_scenario(), time_budget=0.0)
    with pytest.raises(InvalidValueError, match=r"weights\.switch"):
        CostWeights.parse("switch=-2")
    assert CostWeights.parse("time=2, switch=0.5") == CostWeights(time=2.0, switch=0.5)


# ---------------------------------------------------------------------------------------------
# Weights, speed limit, final robot pose.


@pytest.mark.parametrize("name", ["a4-corner", "a5-edge", "fig7-sweep"])
def test_high_reversal_weight_gives_no_more_reversals(name: str) -> None:
    # The search's weights steer the search (the shortcut pass off: it shortens each plan by
    # its own weights, from wherever the search left it).
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    base = SearchPlanner(shortcut_checks=0).plan(sc, **work(5.0))
    res = SearchPlanner(weights={"reversal": 50.0}, shortcut_checks=0).plan(sc, **work(5.0))
    assert base.succeeded and res.succeeded
    assert_valid(sc, res)
    m0 = plan_metrics(base.plan, sc.robot_start, sc.shape_start)
    m = plan_metrics(res.plan, sc.robot_start, sc.shape_start)
    assert m.reversals <= m0.reversals
    # With the pass on, the high weight keeps it from adding any reversal.
    short = SearchPlanner(weights={"reversal": 50.0}).plan(sc, **work(5.0))
    assert_valid(sc, short)
    assert plan_metrics(short.plan, sc.robot_start, sc.shape_start).reversals <= m.reversals


def test_high_rotation_weight_turns_the_robot_less() -> None:
    sc = load_scenario(ROOT / "scenarios" / "a4-carry.toml")
    base = SearchPlanner().plan(sc, **work(5.0))
    res = SearchPlanner(weights="time=0.2,rotation=10").plan(sc, **work(5.0))
    assert base.succeeded and res.succeeded
    assert_valid(sc, res)
    m0 = plan_metrics(base.plan, sc.robot_start, sc.shape_start)
    m = plan_metrics(res.plan, sc.robot_start, sc.shape_start)
    assert m.rotation < 0.8 * m0.rotation


def test_high_time_weight_gives_no_longer_plan(corner: Scenario) -> None:
    slow = SearchPlanner(weights="time=0.1,reversal=5,switch=5").plan(corner, **work(10.0))
    fast = SearchPlanner(weights="time=20,reversal=0,switch=0,rotation=0").plan(corner, 10.0)
    assert slow.succeeded and fast.succeeded
    assert fast.plan.duration <= slow.plan.duration + 1e-9


def test_wheel_speeds_stay_within_the_limit(corner: Scenario) -> None:
    res = SearchPlanner(speed_fraction=0.5).plan(corner, **work(10.0))
    assert res.status is PlanningStatus.EXACT
    peak = max(float(np.abs(s.wheel_speeds).max()) for s in res.plan.segments)
    assert peak == pytest.approx(0.5 * corner.robot.max_wheel_speed)
    assert_valid(corner, res)


def test_final_robot_pose_is_reached(corner: Scenario, corner_result: PlanningResult) -> None:
    # Ask for the robot on the y+ edge of the sheet (the grasp the free search picked) but 2 cm
    # further along it: the planner must regrasp to exactly that shape.
    T_goal = se2.compose(corner_result.predicted_final.T_desk_robot, np.array([0.0, 0.02, 0.0]))
    S_goal = se2.relative(corner.sheet_goal, T_goal)
    assert clearance_matrix(corner.world, corner.robot, T_goal, S_goal).min() > 0
    sc = dataclasses.replace(corner, robot_goal=T_goal)
    res = SearchPlanner().plan(sc, **work(10.0))
    assert res.status is PlanningStatus.EXACT, res.reason
    assert_valid(sc, res)
    dpos, dth = se2.distance(res.predicted_final.T_desk_robot, T_goal)
    assert dpos < 1e-6 and dth < 1e-6


def test_deterministic(corner: Scenario, corner_result: PlanningResult) -> None:
    again = SearchPlanner().plan(corner, **work(10.0))
    assert again.plan.to_dict() == corner_result.plan.to_dict()


# ---------------------------------------------------------------------------------------------
# Metrics.


def test_metrics_count_switches_and_reversals_from_wheel_speeds() -> None:
    r = DEFAULT_ROBOT
    segs = [
        carry(r, "S", 0.05, 0.1, 6.0),
        carry(r, "L", -0.05, 0.1, 6.0),  # reversal (u changes sign), same mode
        hand_pivot(r, 0.2, 6.0),  # switch: sheet only
        hand_slide(r, 0.01, 6.0),
        hand_slide(r, -0.01, 6.0),  # reversal over the sheet
        null_slide(r, 0.01, 6.0),  # switch (robot only); forward over desk and sheet: 2 reversals
    ]
    c = segment_counts(r, segs)
    assert c["switches"] == 2
    assert c["reversals"] == 4
    assert c["rotation"] == pytest.approx(0.05 / 0.1)
    assert c["together"] == pytest.approx(segs[0].duration + segs[1].duration)
    m = plan_metrics(Plan(r, tuple(segs)), np.array([0.3, 0.3, 0.0]), np.array([-0.15, 0.0, 0.0]))
    # The robot's centre is a = 6 cm ahead of the rear axle: on the arc it runs on a wider circle.
    arc = 0.05 * math.hypot(0.1, r.a) / 0.1
    assert m.robot_path_length == pytest.approx(0.05 + arc + 0.01, rel=1e-3)


# ---------------------------------------------------------------------------------------------
# Command line.


def test_plan_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "plan.json"
    assert main(["plan", str(ROOT / "scenarios" / "a5-edge.toml"), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "status             exact" in text and "control switches" in text
    plan = load_plan(out)
    sim = simulate(load_scenario(ROOT / "scenarios" / "a5-edge.toml"), plan)
    assert sim.ok and sim.goal_error()[0] < 1e-6
    assert main(["plan", "default", "--json", "--weights", "time=2"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["status"] == "exact" and data["metrics"]["reversals"] == 0
    assert main(["plan", "default", "--weights", "speed=1"]) == 2
    assert "weights" in capsys.readouterr().err
    assert main(["plan", "default", "--planner", "seed", "--weights", "time=1"]) == 2
    assert main(["plan", str(tmp_path / "missing.toml")]) == 2


def test_demo_plans_and_writes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "-o", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    for row in ("status", "final sheet error", "plan duration", "control switches", "reversals"):
        assert row in text
    assert "planning time" in text
    plan = load_plan(tmp_path / "plan.json")
    assert plan.segments and (tmp_path / "trajectory.png").stat().st_size > 1000
    sim = simulate(default_scenario(), plan)
    assert sim.ok and sim.goal_error()[0] < 1e-6


def test_registered_as_search() -> None:
    p = make_planner("search", weights="switch=3")
    assert isinstance(p, SearchPlanner) and p.options.weights.switch == 3.0
    assert p.name == "search"
    assert Segment  # the plan's segment type is what the planner emits


def test_validator_obstacle_bounds_are_lower_bounds_and_exact_when_close() -> None:
    box = np.array([[0.45, 0.05], [0.55, 0.05], [0.55, 0.12], [0.45, 0.12]])
    tri = np.array([[0.1, 0.5], [0.2, 0.55], [0.12, 0.58]])
    sc = default_scenario()
    world = dataclasses.replace(sc.world, obstacles=(box, tri))
    checker = MotionChecker(world, sc.robot)
    rng = np.random.default_rng(3)
    T = np.c_[rng.uniform(0, 0.8, (3000, 2)), rng.uniform(-3, 3, 3000)]
    S = np.tile(sc.shape_start, (3000, 1))
    bound = checker._clear(T, S)
    exact = clearance_matrix(world, sc.robot, T, S)
    assert np.all(bound <= exact + 1e-12)
    close = exact < 0.02
    assert close.sum() > 100
    np.testing.assert_allclose(bound[close], exact[close], atol=1e-12)


def test_stages_run_in_turn_behind_one_interface(monkeypatch: pytest.MonkeyPatch) -> None:
    from mobipulator.planning import search as search_module
    from mobipulator.planning.hard_tasks import hard_task

    calls: list[tuple[int, float, float]] = []

    class Probe(search_module.Stage):
        name = "probe"

        def run(self, run_: Any, level: Any) -> None:
            calls.append((self.level, run_.deadline, level.step))
            return None

    stages = (search_module.Forward(0, 0.2), Probe(1, 0.5), Probe(2, 1.0))
    monkeypatch.setattr(search_module, "_STAGES", stages)
    sc = hard_task(1, "small-witness").scenario  # the first level runs out of states here
    res = SearchPlanner().plan(sc, **work(2.0))
    assert res.status is PlanningStatus.APPROXIMATE
    assert "search stages tried: forward 0, probe 1, probe 2" in res.reason
    assert [c[0] for c in calls] == [1, 2]
    assert calls[0][1] < calls[1][1]  # each until its share of the search time
    o = SearchPlanner().options
    assert [c[2] for c in calls] == [0.5 * o.step_length, 0.25 * o.step_length]


def test_a_coarse_backward_stage_out_of_states_brings_the_finer_one_forward(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from mobipulator.planning import search as search_module
    from mobipulator.planning.hard_tasks import hard_task

    calls: list[tuple[str, float]] = []

    class Back(search_module.Backward):
        def run(self, run_: Any, level: Any) -> None:
            calls.append((self.label(), run_.deadline))
            return None  # out of states, as a coarse search from a tight goal is

    class Probe(search_module.Stage):
        name = "probe"

        def run(self, run_: Any, level: Any) -> None:
            calls.append((self.label(), run_.deadline))
            return None

    stages = (search_module.Forward(0, 0.2), Back(0, 0.3), Probe(1, 0.5), Back(1, 0.7))
    monkeypatch.setattr(search_module, "_STAGES", stages)
    sc = hard_task(1, "small-witness").scenario
    res = SearchPlanner().plan(sc, **work(2.0))
    assert "search stages tried: forward 0, backward 0, backward 1, probe 1" in res.reason
    assert [c[0] for c in calls] == ["backward 0", "backward 1", "probe 1"]
    # The finer backward stage runs until _TIGHT_SHARE, past the probe's own end.
    assert calls[1][1] > calls[2][1] > calls[0][1]


_PLAN_JSON = """
import json, sys
from mobipulator.planning.hard_tasks import hard_task
from mobipulator.planning.search import SearchPlanner
sc = hard_task(103, "cramped-halfturn").scenario
res = SearchPlanner().plan(sc, time_budget=600.0, work_budget=int(sys.argv[1]))
segs = [
    [s.wheel_speeds.tobytes().hex(), s.duration.hex(), s.label, s.mode] for s in res.plan.segments
]
print(json.dumps([res.status.value, res.stats.get("direction"), segs]))
"""


def test_a_seeded_plan_through_the_sheet_stages_equals_an_independent_run() -> None:
    """A cramped half-turn (the coarse forward stage runs out of states, the sheet-first stage
    turns the sheet, a sub-run searches on from there) planned here and in a fresh process
    under the same work budget: the same plan, bit for bit (nothing of the stage objects or of
    this process's state leaks into it)."""
    import subprocess
    import sys

    from mobipulator.planning.hard_tasks import hard_task

    budget = work(5.0)
    src = str(Path(__file__).resolve().parents[2] / "src")
    out = subprocess.run(
        [sys.executable, "-c", _PLAN_JSON, str(budget["work_budget"])],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": src, "PATH": "/usr/bin:/bin"},
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    res = SearchPlanner().plan(hard_task(103, "cramped-halfturn").scenario, **budget)
    segs = [
        [s.wheel_speeds.tobytes().hex(), s.duration.hex(), s.label, s.mode]
        for s in res.plan.segments
    ]
    assert json.loads(out.stdout) == [res.status.value, res.stats.get("direction"), segs]
    assert res.status is PlanningStatus.EXACT and res.stats["direction"] == "sheet-first"
