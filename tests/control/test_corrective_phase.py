"""The corrective phase under friction: hand moves checked against the friction model and
followed with feedback; skidded four-wheel moves are seen, and asked for more."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from control_support import benchmark_friction_config, scenario

from mobipulator import se2
from mobipulator.control.estimator import EstimatorOptions
from mobipulator.control.executor import ExecutorOptions, _ClosedLoop
from mobipulator.control.result import sheet_goal_error
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.errors import InvalidValueError
from mobipulator.sim.factory import physics_for

#: Where the plan left robot and shape (the robot in the sheet's frame) in seeded friction runs
#: of benchmarks/closed_loop.py, with that seed's servo errors and friction.
CASES = {
    ("a4-long-desk", 2): ([1.15373, 0.19, 0.813129], [-0.137739, 0.034016, -0.003466]),
    ("a4-rotate", 15): ([0.586493, 0.304919, 1.073179], [-0.069091, 0.095984, -1.685864]),
    ("letter-shift", 10): ([0.225917, 0.240684, -0.276333], [0.001823, 0.137996, -1.601337]),
    ("fig7-sweep", 8): ([0.420212, 0.260555, 0.142475], [-0.136239, 0.033185, -0.010154]),
    ("letter-obstacles", 9): ([0.556747, 0.343854, 0.400393], [-0.141159, -0.000471, 0.00773]),
}


def corrected(name: str, seed: int, options: ExecutorOptions) -> tuple[float, float]:
    """The TRUE sheet error after the corrective phase alone from the case's state."""
    robot, shape = (np.array(v) for v in CASES[(name, seed)])
    sc = scenario(name)
    p = benchmark_friction_config(sc, seed)  # the benchmark's draw
    sc = replace(
        sc, robot_start=robot, sheet_start=se2.compose(robot, se2.inverse(shape)), physics=p
    )
    world = physics_for(sc, rng=np.random.default_rng(seed))
    loop = _ClosedLoop(sc, world, SimulatedCamera(world, sc.sensing), options)
    loop.drive.stand_still(0.4)
    loop.corrector.correct()
    err = sheet_goal_error(world.state, sc.sheet_goal)
    return float(err[0]), float(err[1])


#: The four-wheel corrective phase before: the estimate trusted after a skid, no move asked
#: for more.
OLD = ExecutorOptions(
    skid_std_fraction=0.0,
    correction_gain_max=1.0,
    correction_moves="four-wheel",
    predict_slip="none",
)
#: The four-wheel corrective phase with the skid measures (the default before the hand moves),
#: without the later measures (servo identification, the sheet's follow factor, the frame gate,
#: the honest finish: with them the four-wheel moves also reach fig7-sweep 8's goal; the fading
#: of refused poses: with it a4-long-desk 2 ends 5.5 mm off, the skid's frames faded in while
#: the moves still ask for more; the settle until the sheet stands still).
FOUR_WHEEL = ExecutorOptions(
    still_waits=0,
    correction_moves="four-wheel",
    predict_slip="none",
    identify_servos=False,
    estimator=EstimatorOptions(estimate_sheet_follow=False, adapt_after=0),
    gate_frames=False,
    honest_finish=False,
)


def test_a_skidding_correction_now_reaches_the_goal() -> None:
    ep, ea = corrected("a4-long-desk", 2, FOUR_WHEEL)
    assert ep < 0.002 and math.degrees(ea) < 1.0
    ep_old, _ = corrected("a4-long-desk", 2, OLD)
    assert ep_old > 0.005  # what the corrective phase left before


@pytest.mark.parametrize("case", [("a4-rotate", 15), ("letter-shift", 10)])
def test_the_corrective_phase_ends_closer_than_before(case: tuple[str, int]) -> None:
    ep, _ = corrected(*case, FOUR_WHEEL)
    ep_old, _ = corrected(*case, OLD)
    assert ep < 0.7 * ep_old


@pytest.mark.parametrize("case", [("fig7-sweep", 8), ("letter-obstacles", 9)])
def test_hand_moves_reach_the_goal_where_four_wheel_moves_skid(case: tuple[str, int]) -> None:
    ep, ea = corrected(*case, ExecutorOptions())
    assert ep < 0.002 and math.degrees(ea) < 1.0
    ep4, ea4 = corrected(*case, FOUR_WHEEL)
    assert ep4 > 0.002 or math.degrees(ea4) > 1.0  # the skidding four-wheel moves miss


def test_bad_corrective_options_are_refused() -> None:
    with pytest.raises(InvalidValueError, match="correction_moves"):
        ExecutorOptions(correction_moves="feet")
    with pytest.raises(InvalidValueError, match="correction_gain_max"):
        ExecutorOptions(correction_gain_max=0.0)
    with pytest.raises(InvalidValueError, match="predict_slip"):
        ExecutorOptions(predict_slip="always")
    with pytest.raises(InvalidValueError, match="skid_std_fraction"):
        ExecutorOptions(skid_std_fraction=-1.0)


def test_a_mostly_sideways_error_gets_no_move_that_leaves_it() -> None:
    """The hand candidates for an error that is mostly sideways at H are parks only: a move of
    forward and turn alone leaves the sideways part as it is (a5-edge, unknown world 216: ten
    such moves, where no park was safe, took the sheet from 5.6 to 6.9 mm; without one, the
    four-wheel move is made). A mostly forward error still gets the plain move last."""
    from mobipulator.control.correction import SIDE_SHARE
    from mobipulator.kinematics import r_RP_of, sheet_twist_request

    sc = scenario("a5-open")
    world = physics_for(sc, rng=np.random.default_rng(0))
    loop = _ClosedLoop(sc, world, SimulatedCamera(world, sc.sensing), ExecutorOptions())
    corrector, robot = loop.corrector, loop.drive.robot
    e = loop.drive.est.state
    heading = float(e.T_desk_robot[2])
    for along, across, plain in ((0.001, 0.004, False), (0.004, 0.001, True)):
        # An error of ``along`` / ``across`` [m] in the robot's axes, as a sheet delta on the desk.
        c, s = math.cos(heading), math.sin(heading)
        delta = np.array([c * along - s * across, s * along + c * across, 0.0])
        xi = sheet_twist_request(e.T_desk_robot, r_RP_of(e.T_sheet_robot), delta)
        side = float(xi[1] + robot.a * xi[2])
        assert (abs(side) <= SIDE_SHARE * math.hypot(float(xi[0]), side)) is plain
        candidates = corrector.hand_candidates(delta)
        assert all(len(cand) == 4 for cand in candidates[:-1])
        assert (len(candidates[-1]) == 1) is plain


@pytest.mark.parametrize(("inside_m", "found"), [(0.007, True), (0.004, False)])
def test_a_hand_near_the_edge_gets_a_hand_move_with_half_the_room(
    inside_m: float, found: bool
) -> None:
    """Hand 1 ``inside_m`` from the sheet's side edge, under the 1 cm of room the hand moves
    keep: the candidates are tried again with half of it before a four-wheel move, which
    skids (a4-long-desk, unknown world 113: a foot 9 mm off the sheet's edge, ten four-wheel
    moves, 3.1 mm off at the end; with the hand moves 0.53 mm). Never deeper than that."""
    from mobipulator.constraints import clearance_matrix
    from mobipulator.sim import KinematicPhysics
    from mobipulator.state import State

    sc = scenario("a5-open")
    shape = np.asarray(sc.shape_start, dtype=float) + np.array([0.0, 0.021 - inside_m, 0.0])
    robot = np.asarray(sc.robot_start, dtype=float)
    sc = replace(sc, sheet_start=se2.compose(robot, se2.inverse(shape)))
    hand = clearance_matrix(sc.world, sc.robot, robot[None], shape[None])[0, 0]
    assert hand == pytest.approx(inside_m, abs=1e-6)
    world = KinematicPhysics(sc.robot, State(robot, shape))
    sensing = replace(sc.sensing, position_noise_m=0.0, angle_noise_rad=0.0)
    loop = _ClosedLoop(sc, world, SimulatedCamera(world, sensing), ExecutorOptions())
    loop.drive.stand_still(0.4)
    # 2 mm forward along the robot's axis and 0.3 deg.
    moves = loop.corrector.hand_moves(np.array([0.002, 0.0, math.radians(0.3)]))
    assert (moves is not None) is found


def test_a_cut_hand_move_with_half_the_room_is_followed_by_another_move() -> None:
    """Half the room is for single hand moves only, not a park (whose first turn, made alone
    when the rest is cut, leaves the sheet turned: a5-edge, unknown world 116 harsh, 0.56 mm
    / 0.95 deg -> 3.4 mm / 4.1 deg); and a move cut midway (here after half of it, as a tube
    exit or the safety filter cuts it) is not counted among the ``max_corrections``: the
    phase looks again and makes another move (fig7-sweep, unknown world 119 nominal: the
    tenth move cut, the run ended there, 8.7 mm / 9.2 deg off)."""
    from mobipulator.control.options import CorrectionOptions
    from mobipulator.sim import KinematicPhysics
    from mobipulator.state import State

    sc = scenario("a5-open")
    # Hand 1 7 mm inside the sheet's side edge (the test above: only half the room is
    # safe), the sheet 2 mm behind its goal along the robot's axis and 0.3 deg off.
    shape = np.asarray(sc.shape_start, dtype=float) + np.array([0.0, 0.014, 0.0])
    goal = np.asarray(sc.sheet_goal, dtype=float)
    robot = se2.compose(goal, shape)
    c, s = math.cos(robot[2]), math.sin(robot[2])
    sheet = goal - np.array([0.002 * c, 0.002 * s, math.radians(0.3)])
    sc = replace(sc, robot_start=se2.compose(sheet, shape), sheet_start=sheet)
    world = KinematicPhysics(sc.robot, State(sc.robot_start, shape))
    sensing = replace(sc.sensing, position_noise_m=0.0, angle_noise_rad=0.0)
    options = ExecutorOptions(corrector=CorrectionOptions(max_corrections=1))
    loop = _ClosedLoop(sc, world, SimulatedCamera(world, sensing), options)
    loop.drive.stand_still(0.4)
    corrector, tracker = loop.corrector, loop.tracker
    full = options.corrector.correction_room_m
    made: list[tuple[int, bool]] = []

    def cut_first(moves: list[tuple[np.ndarray, float]]) -> str | None:
        commands = [(loop.drive.command(u), dur) for u, dur in moves]
        made.append((len(moves), corrector.safe_sequence(commands, full)))
        if len(made) > 1:
            return tracker.follow_moves(moves)
        (u, duration), *_ = moves
        tracker.follow_moves([(u, 0.5 * duration)])
        return "cut midway"

    corrector.tracker = type("Cutting", (), {"follow_moves": staticmethod(cut_first)})()
    corrector.correct()
    events = [(e.kind.value, e.detail) for e in loop.drive.rec.events if e.kind != "outlier"]
    # Two single hand moves (no park) with half the room only: the first cut, the second
    # made though the budget was one move; then the judge's end, within the tolerance.
    assert made == [(1, False), (1, False)]
    assert [k for k, _ in events] == ["correction", "correction", "done"]
    assert corrector.cuts == 1 and corrector.corrections == 2
    err = sheet_goal_error(world.state, sc.sheet_goal)
    assert err[0] <= corrector.tolerance[0] and err[1] <= corrector.tolerance[1]
