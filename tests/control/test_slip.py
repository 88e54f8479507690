"""SlipPredictor: the nominal friction model run ahead tells reliable moves from skidding ones."""

from __future__ import annotations

import numpy as np
from control_support import scenario

from mobipulator.control.slip import SlipPredictor
from mobipulator.state import State

#: Where the plan left robot and shape in two seeded friction runs (tests of the executor's
#: corrective phase): a grasp near the sheet's end, and one at its side edge (letter-shift).
END = State(np.array([0.570094, 0.343655, 0.145961]), np.array([-0.150123, -0.000432, 0.007003]))
SIDE = State(np.array([0.225917, 0.240684, -0.276333]), np.array([0.001823, 0.137996, -1.6013]))

PIVOT = np.array([-1.0, 1.0, 0.0, 0.0])  # hands opposite, feet still [rad/s]
SLIDE = np.array([-1.0, -1.0, 0.0, 0.0])
CARRY_TURN = np.array([0.0, 0.0, -1.0, 1.0])  # feet opposite, hands still


def predictor(name: str) -> SlipPredictor:
    sc = scenario(name)
    return SlipPredictor(sc.robot, sc.world.sheet_size, sc.physics)


def test_hand_moves_are_reliable_and_a_held_turn_skids() -> None:
    p = predictor("a4-obstacle-course")
    for moves in ([(PIVOT, 0.6)], [(SLIDE, 0.8)], [(PIVOT, 0.6), (SLIDE, 0.8), (-PIVOT, 0.6)]):
        mp, ma = p.miss(END, moves)
        assert mp < 1e-5 and ma < 1e-5
    mp, ma = p.miss(END, [(CARRY_TURN, 0.5)])
    assert mp > 0.005 and ma > 0.02  # the feet skid: the sheet turns a fraction of the way


def test_a_hand_turn_after_a_slide_to_the_sheet_edge_slips() -> None:
    p = predictor("letter-shift")
    slide, pivot = (SLIDE, 0.03 / 0.0127), (PIVOT, 0.1 / (0.0127 / 0.09))
    late, _ = p.miss(SIDE, [slide, pivot])
    early, _ = p.miss(SIDE, [pivot, slide])
    assert late > 0.01 and early < 0.3 * late


def test_the_friction_worlds_differ_only_in_their_coefficients() -> None:
    sc = scenario("a5-open")
    p = SlipPredictor(sc.robot, sc.world.sheet_size, sc.physics)
    assert len(p.params) == 3
    mu = sc.physics
    assert p.params[1].mu_wheel_desk == 0.75 * mu.mu_wheel_desk
    assert p.params[1].mu_sheet_desk == 1.25 * mu.mu_sheet_desk
    assert all(q.wheel_speed_gain == (1.0,) * 4 and q.slip_noise == 0.0 for q in p.params)
