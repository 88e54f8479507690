"""A start that breaks a hand constraint by a little (the hands 3 mm off the sheet's edge, as
after the robot slid over a sheet the desk held back): one hand move puts them back, and the run
plans from there instead of giving up (ExecutorOptions.recover_start)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from control_support import scenario, start_of

from mobipulator.constraints import clearance_matrix
from mobipulator.control.executor import ExecutorOptions, run_closed_loop
from mobipulator.control.result import RunStatus
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.sim import KinematicPhysics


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
