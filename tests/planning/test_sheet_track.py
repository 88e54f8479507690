"""Issue 13: the sheet-first stage (four wheels move the sheet holonomically) on cramped desks."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.kinematics import (
    desk_sheet,
    r_RP_of,
    step,
    wheel_speeds_for_sheet_velocity,
)
from mobipulator.planning.base import PlanningStatus
from mobipulator.planning.hard_tasks import SMALL_DESK, hard_task
from mobipulator.planning.motion_check import MotionChecker
from mobipulator.planning.primitives import run, turn_in_place
from mobipulator.planning.search import SearchPlanner
from mobipulator.planning.sheet_track import LABEL, track, turn_at_centre, turning_points
from mobipulator.schedule import Plan
from mobipulator.sim import simulate
from support import work


def _start(seed: int) -> tuple[object, np.ndarray, np.ndarray]:
    sc = hard_task(seed, "small").scenario
    T = np.asarray(sc.robot_start, float)
    return sc, T, se2.relative(np.asarray(sc.sheet_start, float), T)


def test_four_wheels_turn_the_sheet_about_its_own_centre_where_a_carry_cannot() -> None:
    sc, T, S = _start(8)
    robot = sc.robot  # type: ignore[attr-defined]
    ang = math.radians(1.5)
    P0 = desk_sheet(T, S)
    for lam in (-4.0, 0.0, 3.0):  # any null-space speed: the sheet does the same
        moved = []
        for a in (ang, 0.5 * ang):
            V = np.array([0.0, 0.0, a])
            w = wheel_speeds_for_sheet_velocity(robot, T, r_RP_of(S), V, lam * a / ang)
            T1, S1 = step(robot, T, S, w, 1.0)
            P1 = desk_sheet(T1, S1)
            assert abs(float(se2.wrap_angle(P1[2] - P0[2])) - a) < 1e-9
            moved.append(float(np.hypot(*(P1[:2] - P0[:2]))))
        # Second order: half the turn moves the centre a quarter as far (under 1 mm here).
        assert moved[0] < 1e-3
        assert abs(moved[1] / moved[0] - 0.25) < 0.02
    # The same turn as a carry (about the rear-axle midpoint, outside the sheet) moves the
    # sheet's centre by first order: millimetres.
    T2, S2 = run(robot, T, S, (turn_in_place(robot, ang, robot.max_wheel_speed),))
    assert float(np.hypot(*(desk_sheet(T2, S2)[:2] - P0[:2]))) > 3e-3


def test_track_turns_an_a4_sheet_at_the_centre_of_a_small_desk_validly() -> None:
    # small-8: an A4 sheet turned by 49 degrees on a 0.5 x 0.4 m desk (1.8 cm taller than the
    # sheet's diagonal); no carry and regrasp plan of the search was found for it in 60 s.
    sc, T, S = _start(8)
    robot, world = sc.robot, sc.world  # type: ignore[attr-defined]
    assert tuple(world.desk_size) == SMALL_DESK
    ways = turn_at_centre(world, sc.sheet_start, sc.sheet_goal)  # type: ignore[attr-defined]
    assert np.allclose(ways[1][:2], [0.25, 0.2]) and np.allclose(ways[-1], sc.sheet_goal)  # type: ignore[attr-defined]
    wheel = robot.max_wheel_speed
    checker = MotionChecker(world, robot)
    deadline = time.perf_counter() + 60.0
    res = track(robot, world, T, S, ways, wheel, deadline, checker, seed=1, candidates=120)
    assert res.reached == len(ways), res.why
    assert all(
        sg.label == LABEL and np.abs(sg.wheel_speeds).max() <= wheel + 1e-9 for sg in res.segments
    )
    # Every wheel drives in most steps (the sheet moves with the robot and under it at once).
    assert np.mean([np.all(np.abs(sg.wheel_speeds) > 1e-9) for sg in res.segments]) > 0.5
    sim = simulate(sc, Plan(robot, res.segments))  # type: ignore[arg-type]
    assert sim.ok
    np.testing.assert_allclose(sim.final.T_desk_robot, res.T_desk_robot, atol=1e-6)
    np.testing.assert_allclose(sim.final.T_sheet_robot, res.T_sheet_robot, atol=1e-6)
    dpos, dth = sim.goal_error()
    assert dpos <= sc.tolerance[0] and dth <= sc.tolerance[1]  # type: ignore[attr-defined]
    # The sheet stays on the desk and the robot's standing valid at every segment's end.
    Ts, Ss = [T], [S]
    for sg in res.segments:
        T1, S1 = run(robot, Ts[-1], Ss[-1], (sg,))
        Ts.append(T1)
        Ss.append(S1)
    assert clearance_matrix(world, robot, np.array(Ts), np.array(Ss)).min() >= 0.0
    # Seeded: the same call gives the same motion.
    again = track(robot, world, T, S, ways, wheel, deadline, checker, seed=1, candidates=120)
    assert len(again.segments) == len(res.segments)
    np.testing.assert_array_equal(again.T_desk_robot, res.T_desk_robot)


def test_track_stops_where_the_standing_runs_out_and_says_so() -> None:
    sc, T, S = _start(3)  # a 147 degree turn: the robot's standing runs out on the way
    robot, world = sc.robot, sc.world  # type: ignore[attr-defined]
    ways = turn_at_centre(world, sc.sheet_start, sc.sheet_goal)  # type: ignore[attr-defined]
    checker = MotionChecker(world, robot)
    res = track(robot, world, T, S, ways, robot.max_wheel_speed, time.perf_counter() + 60, checker)
    assert 0 < res.reached < len(ways)
    assert res.why == "no step keeps the robot's standing valid"
    assert simulate(sc, Plan(robot, res.segments)).ok  # type: ignore[arg-type]
    # At the deadline: no step, and the reason.
    late = track(robot, world, T, S, ways, robot.max_wheel_speed, time.perf_counter(), checker)
    assert late.segments == () and late.why == "the time ran out"


def test_search_solves_cramped_desk_tasks_with_the_sheet_first_stage(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import mobipulator.planning.search as search_module

    # The sheet-space search runs first on cramped desks and solves this one too: the tracker
    # first here (as it ran before), so that this is its test.
    monkeypatch.setattr(search_module, "_CRAMPED", {"sheet-first": 0.25, "sheet-search": 0.95})
    sc = hard_task(8, "small").scenario
    res = SearchPlanner().plan(sc, **work(30.0))  # about 1 s on an idle core
    assert res.status is PlanningStatus.EXACT, res.reason
    assert res.stats["direction"] == "sheet-first"
    assert any(sg.label.startswith(LABEL) for sg in res.plan.segments)  # or its shortcut
    sim = simulate(sc, res.plan)
    assert sim.ok
    np.testing.assert_allclose(sim.final.T_desk_robot, res.predicted_final.T_desk_robot, atol=1e-6)
    assert sim.goal_error()[0] <= sc.tolerance[0]


def test_turning_points_keep_the_whole_turn_on_the_desk() -> None:
    sc, _, _ = _start(13)
    world = sc.world  # type: ignore[attr-defined]
    pts = turning_points(world, sc.sheet_start, sc.sheet_goal)  # type: ignore[attr-defined]
    np.testing.assert_allclose(pts[0], [0.25, 0.2])
    radius = 0.5 * float(np.hypot(*world.sheet_size))
    for p in pts:  # the sheet's circumcircle inside the desk: it turns whole there
        assert radius <= min(p[0], p[1], 0.5 - p[0], 0.4 - p[1]) + 1e-12
    assert len(pts) == len({(round(p[0], 6), round(p[1], 6)) for p in pts}) >= 5
    # The point nearest the goal's position: the goal itself where the sheet turns whole there.
    goal = np.asarray(sc.sheet_goal[:2])  # type: ignore[attr-defined]
    near = pts[1]
    assert np.hypot(*(near - goal)) <= min(np.hypot(*(p - goal)) for p in pts) + 1e-12
    # A desk too narrow for a whole turn anywhere: only its centre.
    from mobipulator.world import World

    tight = World(np.array([0.36, 0.5]), np.array(world.sheet_size))
    assert [tuple(p) for p in turning_points(tight, sc.sheet_start, sc.sheet_goal)] == [
        (0.18, 0.25)
    ]  # type: ignore[attr-defined]


def test_track_gives_up_when_no_waypoint_is_passed_for_a_while() -> None:
    sc, T, S = _start(8)
    robot, world = sc.robot, sc.world  # type: ignore[attr-defined]
    P = desk_sheet(T, S)
    far = [P + np.array([0.0, 0.0, math.pi])]  # half a turn away: many steps to the first
    checker = MotionChecker(world, robot)
    res = track(
        robot, world, T, S, far, robot.max_wheel_speed, time.perf_counter() + 60, checker, stall=5
    )
    assert res.why in ("no waypoint passed in 5 steps", "no step keeps the robot's standing valid")
    assert res.reached == 0 and 0 < len(res.segments) <= 6
