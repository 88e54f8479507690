"""Contact modes (side drag, null space) and the new moves: values, validator, simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.errors import PlanFormatError
from mobipulator.hardware.calibration import nominal_calibration, wheel_speeds_to_pulses
from mobipulator.hardware.driver import plan_to_wire_segments
from mobipulator.kinematics import desk_sheet, mode_twists, side_drag_a
from mobipulator.planning.grasps import TILTS, deep_grasp_graph, edge_coordinates
from mobipulator.planning.metrics import CostWeights
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.primitives import null_slide, run, side_drag
from mobipulator.robot import DEFAULT_ROBOT
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import simulate
from mobipulator.sim.kinematic_physics import KinematicPhysics
from mobipulator.state import State
from mobipulator.world import World

R = DEFAULT_ROBOT
A4 = np.array([0.297, 0.210])
WORLD = World(np.array([1.0, 1.0]), A4)
SHEET = np.array([0.45, 0.4, 0.3])
HEADING = math.radians(120.0)  # in the sheet frame: up and to the left
#: The robot straddling the sheet's lower-left corner, hands in, feet out (dual mode); a 6 cm
#: null-space slide forward takes wheel 1 off the sheet over its left edge and wheel 4 onto it
#: over its bottom edge: the side-drag contacts (2, 4 on the sheet, 1, 3 off).
SHAPE0 = np.array([-0.1485 + 0.08, -0.105, HEADING])


def _start() -> tuple[np.ndarray, np.ndarray]:
    return se2.compose(SHEET, SHAPE0), SHAPE0.copy()


def _scenario() -> Scenario:
    T, S = _start()
    return Scenario(
        name="side-drag",
        robot=R,
        world=WORLD,
        robot_start=T,
        sheet_start=desk_sheet(T, S),
        sheet_goal=desk_sheet(T, S),
        tolerance=(0.005, 0.05),
    )


def test_side_drag_primitive_is_the_exact_motion_of_section_7() -> None:
    seg = side_drag(R, 0.02, -0.03, 4.0)
    w = seg.wheel_speeds
    assert seg.mode == "side-drag" and w[0] == w[2] and w[1] == w[3]
    assert np.abs(w).max() == pytest.approx(4.0)
    # Section 7: robot (c w1, 0, 0) over the desk, sheet (c (w1 - w2), 0, 0), robot axes.
    robot_xi, sheet_xi = side_drag_a(R, w)
    np.testing.assert_allclose(robot_xi * seg.duration, [0.02, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(sheet_xi * seg.duration, [-0.03, 0.0, 0.0], atol=1e-15)
    # The run (SE(2) exponentials of mode_twists) against that independent motion: the robot
    # moves 2 cm along its heading, the sheet 3 cm backwards along it, neither turns.
    T0, S0 = _start()
    T1, S1 = run(R, T0, S0, (seg,))
    th = T0[2]
    u = np.array([math.cos(th), math.sin(th)])
    np.testing.assert_allclose(T1, [*(T0[:2] + 0.02 * u), th], atol=1e-14)
    np.testing.assert_allclose(desk_sheet(T1, S1), [*(SHEET[:2] - 0.03 * u), SHEET[2]], atol=1e-14)
    # The dual formulas would say something else for the same wheel speeds.
    xi_dual, _ = mode_twists(R, w, 0)
    assert abs(xi_dual[2]) > 0.1


def test_modes_refuse_wheel_speeds_that_would_slip_and_survive_the_plan_file(tmp_path) -> None:
    with pytest.raises(PlanFormatError, match="w1 = w3 and w2 = w4"):
        Segment(np.array([1.0, 2.0, 1.5, 2.0]), 1.0, "", "side-drag")
    with pytest.raises(PlanFormatError, match="four equal"):
        Segment(np.array([1.0, 1.0, 1.0, 0.9]), 1.0, "", "null-space")
    with pytest.raises(PlanFormatError, match="one of"):
        Segment(np.zeros(4), 1.0, "", "crab")
    plan = Plan(R, (null_slide(R, 0.06, 4.0, "in", "null-space"), side_drag(R, 0.0, 0.01, 4.0)))
    d = plan.to_dict()
    assert [s.get("mode") for s in d["segments"]] == ["null-space", "side-drag"]
    back = Plan.from_dict(d)
    assert [s.mode for s in back.segments] == ["null-space", "side-drag"]
    d["segments"][1]["wheel_speeds"][0] += 1.0
    with pytest.raises(PlanFormatError, match=r"segments\[1\].wheel_speeds"):
        Plan.from_dict(d)
    d["segments"][1]["mode"] = "sideways"
    with pytest.raises(PlanFormatError, match=r"segments\[1\].mode"):
        Plan.from_dict(d)
    # Dual segments are written as before (no mode key).
    assert "mode" not in Plan(R, (Segment(np.ones(4), 1.0),)).to_dict()["segments"][0]


def test_side_drag_plan_runs_in_the_exact_simulator_and_the_validator_agrees() -> None:
    sc = _scenario()
    T0, S0 = _start()
    into = null_slide(R, 0.06, 4.0, "into side drag", "null-space")
    C = clearance_matrix(WORLD, R, *run(R, T0, S0, (into,)), 1)
    assert C[:4].min() > 0.005  # side-drag contacts hold with room after the transition
    checker = MotionChecker(WORLD, R)
    short = (into, side_drag(R, 0.0, 0.01, 4.0))  # the sheet dragged 1 cm, robot still
    long = (into, side_drag(R, 0.0, 0.03, 4.0))  # 3 cm: wheel 4 leaves the sheet
    as_dual = (Segment(into.wheel_speeds, into.duration),)  # the transition without its mode
    ok = checker.check([Candidate(T0, S0, m) for m in (short, long, as_dual)])
    assert ok.tolist() == [True, False, False]
    good = simulate(sc, Plan(R, short))
    assert good.ok
    T_end, S_end = run(R, T0, S0, short)
    np.testing.assert_allclose(good.final.T_desk_robot, T_end, atol=1e-9)
    np.testing.assert_allclose(good.final.T_sheet_robot, S_end, atol=1e-9)
    bad = simulate(sc, Plan(R, long))
    assert not bad.ok and bad.events[0].constraint == "side_drag_on_sheet_4"
    assert bad.events[0].segment == 1
    # Straight into side drag from the dual start (no transition): broken at once.
    jump = simulate(sc, Plan(R, (side_drag(R, 0.0, 0.01, 4.0),)))
    assert not jump.ok and jump.events[0].time == 0.0
    assert jump.events[0].constraint.startswith("side_drag_")
    dual = simulate(sc, Plan(R, as_dual))
    assert not dual.ok and dual.events[0].constraint == "hand_on_sheet_1"
    # The stepped simulator with the ideal physics runs the same motion.
    stepped = simulate(sc, Plan(R, short), physics=KinematicPhysics(R, State(T0, S0)), step=0.01)
    assert stepped.ok
    np.testing.assert_allclose(stepped.final.T_desk_robot, T_end, atol=1e-9)
    np.testing.assert_allclose(stepped.final.T_sheet_robot, S_end, atol=1e-9)


def test_firmware_driver_sends_the_side_drag_wheel_pattern() -> None:
    cal = nominal_calibration()
    seg = side_drag(R, 0.01, 0.03, 3.0)
    wire = plan_to_wire_segments(Plan(R, (seg,)), cal)
    assert wire and all(x.pulse_us == wire[0].pulse_us for x in wire)
    assert sum(x.duration_ms for x in wire) == round(1000 * seg.duration)
    p = wire[0].pulse_us
    assert tuple(int(v) for v in wheel_speeds_to_pulses(cal, seg.wheel_speeds)) == p
    # The pattern (w1, w2, w1, w2): with the nominal calibration (one servo model per side)
    # wheel 3 gets wheel 1's pulse and wheel 4 wheel 2's; the two sides differ.
    assert p[0] == p[2] and p[1] == p[3] and p[0] != p[1]


def test_deep_grasps_and_tilts_are_exact_hand_only_links() -> None:
    world = World(np.array([0.5, 0.4]), A4)
    g = deep_grasp_graph(R, world, 4.5)
    names = [x.name for x in g.grasps]
    deep = [x for x in g.grasps if x.name.endswith(":deep")]
    assert len(deep) >= 6
    d_max = 2 * R.a - 0.5 * R.wheel_width - world.margins.feet
    for x in deep:
        depth, _, tilt = edge_coordinates(R, x.edge, world.sheet_half_extent, x.T_sheet_robot)
        assert depth == pytest.approx(d_max - 0.004) and tilt == pytest.approx(0.0, abs=1e-12)
    tilted = [x for x in g.grasps if ":tilt" in x.name]
    assert {round(abs(t), 6) for t in TILTS} <= {
        round(abs(edge_coordinates(R, x.edge, world.sheet_half_extent, x.T_sheet_robot)[2]), 6)
        for x in tilted
    }
    for (i, j), segs in g.links.items():
        _, S = run(R, np.zeros(3), g.grasps[i].T_sheet_robot, segs)
        d = se2.wrap_pose(se2.relative(S, g.grasps[j].T_sheet_robot))
        np.testing.assert_allclose(d, 0.0, atol=1e-9, err_msg=f"{names[i]} -> {names[j]}")
        assert all(s.wheel_speeds[2:].max() == 0 == s.wheel_speeds[2:].min() for s in segs)


def test_sheet_still_regrasps_end_in_the_same_shape_and_leave_the_sheet_where_it_was() -> None:
    from mobipulator.planning.search import _Roadmap

    world = World(np.array([0.5, 0.4]), A4)
    g = deep_grasp_graph(R, world, 4.5)
    rm = _Roadmap(g, {}, None, g.grasps[0].T_sheet_robot, None, R, CostWeights())
    assert len(rm.null_links) >= 8
    P = np.array([0.25, 0.2, 0.4])
    for (i, j), (segs, advance) in rm.null_links.items():
        S0 = rm.shapes[i]
        T0 = se2.compose(P, S0)
        T1, S1 = run(R, T0, S0, segs)
        np.testing.assert_allclose(se2.wrap_pose(se2.relative(S1, rm.shapes[j])), 0.0, atol=1e-9)
        if (i, j) in rm.links:  # the same shape change as the regrasp it stands for
            _, S_link = run(R, T0, S0, rm.links[(i, j)])
            np.testing.assert_allclose(se2.wrap_pose(se2.relative(S1, S_link)), 0.0, atol=1e-9)
        else:  # a pure null-space slide between shapes one axial offset apart
            assert len(segs) == 1 and segs[0].wheel_speeds.min() == segs[0].wheel_speeds.max()
        # Only the hand pivots move the sheet; with no pivot it does not move at all.
        if not any(s.wheel_speeds[0] == -s.wheel_speeds[1] != 0 for s in segs):
            np.testing.assert_allclose(desk_sheet(T1, S1), P, atol=1e-12)
        # The robot moved straight along its heading by the slides' total.
        np.testing.assert_allclose(T1, se2.compose(T0, np.array([advance, 0.0, 0.0])), atol=1e-12)


def test_finest_level_with_the_new_moves_solves_a_small_desk_task_validly() -> None:
    from mobipulator.planning.hard_tasks import hard_task
    from mobipulator.planning.search import SearchOptions, _levels, _Run

    sc = hard_task(3, "small-witness").scenario
    run_ = _Run(SearchOptions(), sc, 60.0, __import__("time").perf_counter())
    assert run_.prepare() is None
    level = _levels(run_.o, R.b)[2]
    assert level.moves
    run_.set_level(level)
    res = run_.search()
    assert res.status.value == "exact", res.reason
    sim = simulate(sc, res.plan)
    assert sim.ok and sim.goal_error()[0] <= sc.tolerance[0]
    np.testing.assert_allclose(sim.final.T_desk_robot, res.predicted_final.T_desk_robot, atol=1e-9)
    np.testing.assert_allclose(
        sim.final.T_sheet_robot, res.predicted_final.T_sheet_robot, atol=1e-9
    )


def test_search_repositions_the_robot_with_the_sheet_still() -> None:
    from dataclasses import replace

    from mobipulator.planning.grasps import shape_on_edge
    from mobipulator.planning.search import SearchOptions, _levels, _Run

    world = World(np.array([0.6, 0.5]), A4)
    P = np.array([0.3, 0.25, 0.0])
    S0 = shape_on_edge(R, "y-", world.sheet_half_extent, 0.08, 0.0, 0.0)
    T0 = se2.compose(P, S0)
    goal_T = se2.compose(T0, np.array([-0.02, 0.0, 0.0]))  # 2 cm back along its axis
    sc = replace(_scenario(), world=world, robot_start=T0, sheet_start=P, sheet_goal=P)
    sc = replace(sc, robot_goal=goal_T, tolerance=(0.001, 0.01))
    run_ = _Run(SearchOptions(), sc, 30.0, __import__("time").perf_counter())
    assert run_.prepare() is None
    run_.set_level(_levels(run_.o, R.b)[2])
    res = run_.search()
    assert res.status.value == "exact", res.reason
    # One null-space slide of 2 cm: the start and goal shapes are joined by it in the roadmap.
    assert [s.label for s in res.plan.segments] == ["reposition: null slide"]
    seg = res.plan.segments[0]
    assert np.all(seg.wheel_speeds == seg.wheel_speeds[0]) and seg.wheel_speeds[0] < 0
    assert R.c * abs(seg.wheel_speeds[0]) * seg.duration == pytest.approx(0.02, abs=1e-12)
    sim = simulate(sc, Plan(R, res.plan.segments))
    assert sim.ok
    np.testing.assert_allclose(sim.final.T_desk_robot, goal_T, atol=1e-12)
    np.testing.assert_allclose(
        sim.trajectory.T_desk_sheet,
        np.broadcast_to(P, sim.trajectory.T_desk_sheet.shape),
        atol=1e-12,
    )
