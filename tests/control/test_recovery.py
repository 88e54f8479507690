"""A start that breaks a hand constraint by a little (the hands 3 mm off the sheet's edge, as
after the robot slid over a sheet the desk held back): one hand move puts them back, and the run
plans from there instead of giving up (ExecutorOptions.recover_start)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from control_support import scenario, start_of

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.control.executor import ExecutorOptions, _ClosedLoop, run_closed_loop
from mobipulator.control.recovery import MIN_ROOM_M
from mobipulator.control.result import RunStatus, sheet_goal_error
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.control.tracker import BLOCKED
from mobipulator.control.tracking import PlanReference
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.sim import KinematicPhysics
from mobipulator.sim.exact import simulate
from mobipulator.sim.result import SimStatus
from mobipulator.state import State


def _run(recover: bool):  # type: ignore[no-untyped-def]
    sc = scenario("a5-open")
    sc = replace(sc, sheet_start=np.asarray(sc.sheet_start) + np.array([0.025, 0.0, 0.0]))
    st = start_of(sc)
    c = clearance_matrix(sc.world, sc.robot, st.T_desk_robot[None], st.T_sheet_robot[None])[0]
    assert -0.004 < float(c[:2].min()) < -0.002  # both hands 3 mm behind the sheet's edge
    world = KinematicPhysics(sc.robot, st)
    opts = ExecutorOptions(recover_start=recover)
    return run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), opts)


def test_a_start_with_the_hands_off_the_edge_is_recovered() -> None:
    r = _run(True)
    kinds = [e.kind for e in r.events]
    assert kinds.index("recovery") < kinds.index("plan")
    assert r.status is RunStatus.EXACT and r.arrival == "confirmed"
    plain = _run(False)
    assert plain.status is RunStatus.FAILED and "no plan" in plain.reason


def test_a_start_with_the_feet_off_the_desk_edge_is_recovered() -> None:
    """Robot and sheet 6.85 cm to the left: both feet 2.5 mm off the desk's edge; a straight
    move of the feet (carrying the sheet) puts them back, then the run reaches its goal."""
    sc = scenario("a5-open")
    left = np.array([0.0685, 0.0, 0.0])
    sc = replace(
        sc,
        robot_start=np.asarray(sc.robot_start) - left,
        sheet_start=np.asarray(sc.sheet_start) - left,
    )
    st = start_of(sc)
    c = clearance_matrix(sc.world, sc.robot, st.T_desk_robot[None], st.T_sheet_robot[None])[0]
    assert -0.003 < float(c[6:8].min()) < -0.002 and float(c[:4].min()) > 0
    world = KinematicPhysics(sc.robot, st)
    r = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    recovery = [e for e in r.events if e.kind == "recovery"]
    assert recovery and "feet move" in recovery[0].detail
    assert r.status is RunStatus.EXACT


def test_a_hand_past_the_side_edge_is_recovered_by_a_turn() -> None:
    """The sheet 2.2 cm to the right: hand 1 is 1 mm past the sheet's side edge, where no
    straight move of hands or feet helps (they move along that edge). A hand turn of the sheet
    about H (the smallest move that passes, certified by the planner's motion validator) puts it
    back, and the run plans from there (before: the straight moves only, "no plan")."""
    sc = scenario("a5-open")
    sc = replace(sc, sheet_start=np.asarray(sc.sheet_start) + np.array([0.0, -0.022, 0.0]))
    st = start_of(sc)
    c = clearance_matrix(sc.world, sc.robot, st.T_desk_robot[None], st.T_sheet_robot[None])[0]
    assert -0.0015 < float(c[0]) < -0.0005 and float(c[1:9].min()) > 0.02
    world = KinematicPhysics(sc.robot, st)
    r = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    recovery = [e for e in r.events if e.kind == "recovery"]
    assert recovery and "hand turn move" in recovery[0].detail
    assert r.status is RunStatus.EXACT and r.arrival == "confirmed"


def test_the_relaxed_world_admits_the_start_and_nothing_deeper() -> None:
    """relaxed_world lowers only the broken constraints' margins, by their deficit plus the
    slack: the start is just valid in it, and 1 mm deeper is not."""
    from mobipulator.control.recovery import relaxed_world

    sc = scenario("a5-open")
    now = np.array([-0.002, 0.02, 0.08, 0.08, 0.1, 0.1, 0.1, 0.1, 0.1, np.inf, np.inf])
    w = relaxed_world(sc.world, now, slack=5e-4)
    m, m0 = w.margins, sc.world.margins
    assert m.hands == pytest.approx(m0.hands - 0.0025)
    assert (m.feet, m.desk, m.sheet) == (m0.feet, m0.desk, m0.sheet)
    assert relaxed_world(sc.world, np.abs(now)) is sc.world


def _first_plan(
    name: str, shape: list[float]
) -> tuple[Scenario, _ClosedLoop, PlanReference | None]:
    """The closed loop of scenario ``name`` with the robot at its start and the sheet placed
    so that the robot stands at ``shape`` on it (ideal world, the scenario's camera): after
    the first sight, its first plan."""
    sc = scenario(name)
    T = np.asarray(sc.robot_start, dtype=float)
    sc = replace(sc, sheet_start=se2.compose(T, se2.inverse(np.array(shape))))
    world = KinematicPhysics(sc.robot, start_of(sc))
    loop = _ClosedLoop(sc, world, SimulatedCamera(world, sc.sensing), ExecutorOptions())
    loop.first_sight()
    loop.replanner.started()
    return sc, loop, loop.first_plan()


def _clearances(sc: Scenario, state: State) -> FloatArray:
    return clearance_matrix(
        sc.world, sc.robot, state.T_desk_robot[None], state.T_sheet_robot[None]
    )[0]


def _assert_valid_to_the_goal(sc: Scenario, ref: PlanReference | None) -> None:
    """The plan, run from the estimate it starts at in the exact simulator, breaks nothing and
    ends the sheet within the tolerance."""
    assert ref is not None
    sim = simulate(sc, ref.plan, start=State(ref.T[0], ref.S[0]))
    assert sim.status is SimStatus.OK
    err = sheet_goal_error(sim.final, sc.sheet_goal)
    assert err[0] <= sc.tolerance[0] and err[1] <= sc.tolerance[1]


def test_a_hand_pinned_at_a_sheet_corner_is_freed_by_a_hand_walk() -> None:
    """Hand 1 4.9 mm past the sheet's y+ edge and near its x- edge (fig5-parallel-park's
    corner, moved to the A5 sheet): every straight move, turn, turn and slide and park goes
    deeper past one of the two edges first. A hand walk (a pivot about hand 1, which stays
    put, then one about hand 2 that swings hand 1 off both edges) frees it, and the planner
    plans from there (before: "no plan")."""
    sc, loop, ref = _first_plan("a5-open", [-0.143, 0.0214, 0.0765])
    c = _clearances(sc, start_of(sc))
    assert -0.0055 < c[0] < -0.0045 and float(c[1:9].min()) > 0.015
    events = loop.drive.rec.events
    assert events[0].kind == "recovery" and "hand walk move" in events[0].detail
    assert events[1].kind == "plan"
    _assert_valid_to_the_goal(sc, ref)
    assert float(_clearances(sc, loop.drive.physics.state)[:9].min()) > MIN_ROOM_M


def test_a_foot_swept_far_onto_the_sheet_is_recovered() -> None:
    """Foot 4 27.5 mm onto the sheet (fig7-sweep seed 119 of the unknown-world benchmark:
    the lagging sheet turned under the robot; more than the 2 cm tried before, so the run
    stopped with no plan and its retreat found none either): a turn and slide of the hands
    takes it off, and the planner plans from there."""
    sc, loop, ref = _first_plan("fig7-sweep", [-0.1162, -0.0116, 0.8721])
    c = _clearances(sc, start_of(sc))
    assert -0.028 < c[3] < -0.027 and float(np.delete(c[:9], 3).min()) > 0.025
    assert loop.drive.rec.events[0].kind == "recovery"
    _assert_valid_to_the_goal(sc, ref)


def test_a_second_refused_step_at_a_corner_makes_room_before_the_replan() -> None:
    """Hand 1 1.7 mm from the margin at a sheet corner, a second refused step on it: before
    the replan a recovery move gives every wheel the room the replan's margins are widened
    to (9 mm), so the plan starts clear of the corner (before: it started where the refused
    one had, 1.7 mm, and in a world whose sheet lags the hands was refused again within a
    second: fig5-parallel-park, harsh seed 218)."""
    sc = scenario("a5-open")
    T = np.asarray(sc.robot_start, dtype=float)
    sc = replace(sc, sheet_start=se2.compose(T, se2.inverse(np.array([-0.1445, 0.0165, 0.0483]))))
    c = _clearances(sc, start_of(sc))
    assert 0.001 < c[0] < 0.002 and float(c[1:9].min()) > 0.014
    world = KinematicPhysics(sc.robot, start_of(sc))
    loop = _ClosedLoop(sc, world, SimulatedCamera(world, sc.sensing), ExecutorOptions())
    loop.first_sight()
    loop.replanner.started()
    loop.replanner.blocked_in_a_row = 1
    ref = loop.replanner.replan(f"{BLOCKED} hand_on_sheet_1 at the estimate")
    recovery = [e for e in loop.drive.rec.events if e.kind == "recovery"]
    assert len(recovery) == 1 and recovery[0].data["need_m"] == pytest.approx(0.009)
    _assert_valid_to_the_goal(sc, ref)
    assert ref is not None
    assert float(_clearances(sc, State(ref.T[0], ref.S[0]))[:9].min()) >= 0.009
    assert float(_clearances(sc, world.state)[:4].min()) >= 0.008


def test_a_recovery_move_is_made_as_certified() -> None:
    """Hand 1 3.45 mm past the sheet's y+ edge, the robot turned 0.0765 rad on the sheet: a
    pivot about hand 2 that swings hand 1 off the edge takes it 0.26 mm deeper first, as
    certified (0.5 mm allowed). ``follow`` makes it in full (hand 1 ends 4.4 mm inside), where
    the tracker (its feedback, any step deeper refused) cuts it at the first step and leaves
    hand 1 past the edge. Turned 0.15 rad the same pivot would take hand 1 1 mm deeper first:
    ``follow`` stops it within the 0.5 mm."""
    from mobipulator.control.correction import paced
    from mobipulator.control.recovery import RecoveryMove, follow, pivot_turns

    def setup(y: float, phi: float) -> tuple[Scenario, _ClosedLoop, RecoveryMove]:
        sc = scenario("a5-open")
        T = np.asarray(sc.robot_start, dtype=float)
        sc = replace(sc, sheet_start=se2.compose(T, se2.inverse(np.array([-0.09, y, phi]))))
        world = KinematicPhysics(sc.robot, start_of(sc))
        loop = _ClosedLoop(sc, world, SimulatedCamera(world, sc.sensing), ExecutorOptions())
        loop.first_sight()
        o, dt = loop.o.corrector, loop.drive.dt
        turns = pivot_turns(sc.robot, 2, -0.5)
        move = paced(turns, o.correction_speed, o.min_move_s, dt)
        return sc, loop, RecoveryMove("hand walk", 0.0, (move,), -0.0035)

    sc, loop, move = setup(0.02, 0.0765)
    assert -0.0035 < _clearances(sc, loop.drive.physics.state)[0] < -0.0034
    assert follow(loop.drive, move) is None
    assert _clearances(sc, loop.drive.physics.state)[0] > 0.004
    sc, loop, move = setup(0.02, 0.0765)
    loop.tracker.follow_moves(list(move.moves))
    assert [e.kind for e in loop.drive.rec.events] == ["correction-cut"]
    assert _clearances(sc, loop.drive.physics.state)[0] < 0
    sc, loop, move = setup(0.016, 0.15)
    start = _clearances(sc, loop.drive.physics.state)[0]
    cut = follow(loop.drive, move)
    assert cut is not None and "hand_on_sheet_1" in cut
    assert start - 0.0005 - 1e-4 < _clearances(sc, loop.drive.physics.state)[0] < start
