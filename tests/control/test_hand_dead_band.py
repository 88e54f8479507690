"""The hands' own dead band (control/identification.py ``fit_hands``), fitted from the robot's
poses on the sheet, and the hold it gives (control/drive.py), on a world written apart from
the estimator's model (benchmarks/unknown_world.py).

The feet mostly turn one way, where a dead band reads as an offset, so their fit often reads
none (unknown world a4-carry 111 harsh: 0.00 for a drawn 0.16-0.18 rad/s); the hands then
held the sheet with commands inside the dead band, and the sheet turned under the standing
robot by about a degree a second (1.33 deg off at the end after ten corrective moves).
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from control_support import scenario, start_of

from mobipulator.control.drive import Drive
from mobipulator.control.identification import IdentificationOptions, ServoDynamics, ServoIdentifier
from mobipulator.control.options import ExecutorOptions
from mobipulator.robot import Robot
from mobipulator.se2 import wrap_angle
from mobipulator.state import State

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import unknown_world

DEAD = 0.18  # [rad/s] every wheel's dead band
HAND_OFFSETS = np.array([-0.15, 0.16, 0.0, 0.0])  # [rad/s] the feet's are 0: they stand


def _world(robot: Robot, start: State, hold: float = 0.0) -> unknown_world.UnknownWorld:
    d = unknown_world.draw_world(4)
    servo = replace(d.servo, law="lag", lag_s=0.1, dead_band=np.full(4, DEAD), offset=HAND_OFFSETS)
    sheet = replace(d.sheet, law="viscous", hold=hold, spread=0.0)
    camera = replace(d.camera, outlier_rate=0.0)
    return unknown_world.UnknownWorld(
        robot, start, replace(d, servo=servo, sheet=sheet, camera=camera)
    )


def _hand_commands(rng: np.random.Generator, steps: int) -> list[np.ndarray]:
    """Piecewise-constant hand commands (0.5 s each) in +-3 rad/s, three in ten slow
    (about the dead band); the feet commanded 0."""
    out, w = [], np.zeros(4)
    for k in range(steps):
        if k % 25 == 0:
            w = np.array([*rng.uniform(-3.0, 3.0, 2), 0.0, 0.0])
            if rng.random() < 0.3:
                w[:2] = rng.uniform(-0.35, 0.35, 2)
        out.append(w)
    return out


def test_the_hands_dead_band_is_fitted_from_the_robot_on_the_sheet() -> None:
    robot = Robot()
    start = State(np.array([0.3, 0.3, 0.0]), np.array([0.0, 0.0, 0.0]))
    world = _world(robot, start)
    rng = np.random.default_rng(3)
    ident = ServoIdentifier(robot)
    dt = 0.02
    for k, w in enumerate(_hand_commands(rng, 600)):
        ident.command(world.time, w, dt)
        world.step(w, dt)
        if k % 5 == 4:
            st = world.state
            T = np.asarray(st.T_desk_robot, float) + rng.normal(0, 2e-4, 3) * [1, 1, 5]
            P = np.asarray(st.T_desk_sheet, float) + rng.normal(0, 2e-4, 3) * [1, 1, 5]
            ident.frame(world.time, T, P)
    assert ident.fit(world.time) is None  # the feet stood still: nothing to fit
    hands = ident.fit_hands(world.time)
    assert hands is not None
    assert abs(hands.dead_band - DEAD) <= 0.04
    assert hands.residual < 0.7 * hands.plain_residual


def test_the_hands_dead_band_goes_to_the_hands_alone() -> None:
    s = ServoDynamics(dead_band=0.1, hand_dead_band=0.2)
    assert np.allclose(s.target([0.15, -0.3, 0.15, -0.3]), [0.0, -0.1, 0.05, -0.2])
    assert np.allclose(s.compensate([0.5, -0.5, 0.5, -0.5]), [0.7, -0.7, 0.6, -0.6])
    plain = ServoDynamics(dead_band=0.1)
    assert plain.bands() == 0.1  # one number for all four, as before


def _held(fit_hands: bool) -> tuple[float, float, Drive]:
    """[rad], [m] how far the sheet turned and moved while the robot stood 2 s after 10 s of
    hand moves, and the drive."""
    sc = scenario("a5-open")
    world = _world(sc.robot, start_of(sc))
    camera = unknown_world.UnknownCamera(world, world.draw.camera, 5)
    ident = IdentificationOptions(fit_hands=fit_hands)
    drive = Drive(sc, world, camera, ExecutorOptions(identification=ident))
    rng = np.random.default_rng(4)
    for w in _hand_commands(rng, 500):
        drive.tick(drive.command(w))
    drive.stand_still(0.5)  # the estimate catches up with the last move
    before = np.asarray(world.state.T_desk_sheet, float)
    drive.stand_still(2.0)
    after = np.asarray(world.state.T_desk_sheet, float)
    turned = abs(float(wrap_angle(after[2] - before[2])))
    return turned, math.hypot(*(after[:2] - before[:2])), drive


def test_with_the_hands_fit_the_standing_robot_holds_the_sheet() -> None:
    # Without the hands' fit (``fit_hands=False``, the code before) the sheet turned
    # 1.23 deg and moved 1.4 mm in those 2 s; with it 0.42 deg and 0.36 mm.
    turned, moved, drive = _held(True)
    assert drive.servo.hand_dead_band is not None and drive.servo.hand_dead_band >= 0.12
    assert turned < math.radians(0.6)
    assert moved < 1e-3
