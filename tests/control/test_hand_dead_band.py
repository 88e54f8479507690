"""The servos' dead band fitted from the hands' motion too (control/identification.py
``fit_hands``: the robot's poses on the sheet, one dead band for all four servos), on a world
written apart from the estimator's model (benchmarks/unknown_world.py).

The feet mostly turn one way, where a dead band reads as an offset, so their fit alone often
read none (unknown world a4-carry 111 harsh: 0.00 for a drawn 0.16-0.18 rad/s); the hands then
held the sheet with commands inside their dead band, and the sheet turned under the standing
robot by about a degree a second (1.33 deg off at the end after ten corrective moves).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from control_support import scenario, start_of

from mobipulator.control.drive import HANDS_SHARE, Drive
from mobipulator.control.estimator import OFFSETS
from mobipulator.control.executor import ExecutorOptions
from mobipulator.control.identification import (
    IdentificationOptions,
    Identified,
    ServoIdentifier,
)
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.robot import Robot
from mobipulator.sim import KinematicPhysics
from mobipulator.state import State

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import unknown_world

DEAD = 0.18  # [rad/s] every wheel's dead band
#: [rad/s] offsets after the dead band: a foot stands still only when commanded about +0.33.
WORLD_OFFSETS = np.array([-0.15, 0.16, -0.15, -0.15])


def _world(robot: Robot, start: State) -> unknown_world.UnknownWorld:
    d = unknown_world.draw_world(4)
    servo = replace(d.servo, law="lag", lag_s=0.1, dead_band=np.full(4, DEAD), offset=WORLD_OFFSETS)
    sheet = replace(d.sheet, law="viscous", hold=0.0, spread=0.0)
    camera = replace(d.camera, outlier_rate=0.0)
    draw = replace(d, servo=servo, sheet=sheet, camera=camera)
    return unknown_world.UnknownWorld(robot, start, draw)


def _commands(
    rng: np.random.Generator, steps: int, world: unknown_world.UnknownWorld
) -> list[np.ndarray]:
    """Piecewise-constant commands (0.5 s each), 2 s of each in turn: the feet forward at
    1-3 rad/s, then the hands in +-3 rad/s, three in ten slow (about the dead band), with the
    feet commanded what holds them still (about +0.33 rad/s). The feet are never commanded
    inside their dead band or backwards, as in a carry: their dead band reads as an offset."""
    gain = world.draw.servo.gain
    hold = DEAD - WORLD_OFFSETS[2:] / gain[2:]
    out, w = [], np.zeros(4)
    for k in range(steps):
        if k % 25 == 0:
            if (k // 100) % 2 == 0:
                w = np.array([0.0, 0.0, *rng.uniform(1.0, 3.0, 2)])
            else:
                w = np.array([*rng.uniform(-3.0, 3.0, 2), *hold])
                if rng.random() < 0.3:
                    w[:2] = rng.uniform(-0.35, 0.35, 2)
        out.append(w)
    return out


def _identify(fit_hands: bool, seed: int = 3) -> tuple[Identified | None, ServoIdentifier]:
    """12 s of :func:`_commands` in the world seen by a 10 Hz camera (0.2 mm, 1 mrad): the
    fit, and the identifier."""
    robot = Robot()
    world = _world(robot, State(np.array([0.3, 0.3, 0.0]), np.zeros(3)))
    rng = np.random.default_rng(seed)
    ident = ServoIdentifier(robot, IdentificationOptions(fit_hands=fit_hands))
    dt = 0.02
    for k, w in enumerate(_commands(rng, 600, world)):
        ident.command(world.time, w, dt)
        world.step(w, dt)
        if k % 5 == 4:
            st = world.state
            T = np.asarray(st.T_desk_robot, float) + rng.normal(0, 2e-4, 3) * [1, 1, 5]
            P = np.asarray(st.T_desk_sheet, float) + rng.normal(0, 2e-4, 3) * [1, 1, 5]
            ident.frame(world.time, T, P)
    return ident.fit(world.time), ident


def test_the_hands_motion_on_the_sheet_gives_the_dead_band() -> None:
    feet, _ = _identify(False)
    both, _ = _identify(True)
    assert feet is not None and both is not None
    # The feet alone read none (seeds 1-6: 0.00-0.04, once 0.25); with the hands, seeds 1-6
    # read 0.08-0.20 (the grid's steps are 0.04).
    assert feet.dead_band <= 0.04
    assert abs(both.dead_band - DEAD) <= 0.04
    assert feet.hand_intervals == 0
    # The hands' intervals: those in which the feet turned less than feet_still_rad each.
    assert 12 <= both.hand_intervals < both.intervals


def test_the_loop_uses_half_a_dead_band_fitted_with_the_hands_and_learns_the_offsets_again() -> (
    None
):
    """Drive.identify: a dead band fitted with the hands' data is used at ``HANDS_SHARE``
    (an over-read one makes every small command overshoot), one from the feet alone in full;
    each change widens the wheels' offsets by the gain times the change, now and in the
    filter's buffered steps (they took in part of the old dead band)."""
    sc = scenario("a5-open")
    world = KinematicPhysics(sc.robot, start_of(sc))
    options = ExecutorOptions(identification=IdentificationOptions(fit_hands=True))
    drive = Drive(sc, world, SimulatedCamera(world, sc.sensing), options)
    for _ in range(10):
        drive.tick(np.zeros(4))
    idx = (np.arange(OFFSETS.start, OFFSETS.stop),) * 2
    fits = iter(
        [
            Identified(0.1, 0.16, 0.02, 0.05, 20, 1.0, hand_intervals=15),
            Identified(0.1, 0.12, 0.02, 0.05, 20, 2.0),
        ]
    )
    drive.ident.maybe_fit = lambda now: next(fits)  # type: ignore[method-assign]
    for band, moved in ((HANDS_SHARE * 0.16, HANDS_SHARE * 0.16), (0.12, 0.12 - 0.08)):
        before = drive.est.P[idx].copy()
        history = drive.est.history[0].P0[idx].copy()
        drive.identify()
        assert drive.servo.dead_band == pytest.approx(band)
        want = (drive.est.gains * moved) ** 2
        np.testing.assert_allclose(drive.est.P[idx] - before, want, rtol=1e-9)
        np.testing.assert_allclose(drive.est.history[0].P0[idx] - history, want, rtol=1e-9)
    events = [e.detail for e in drive.rec.events if e.kind == "identified"]
    assert events == [
        "servo lag 100 ms, dead band 0.08 rad/s",
        "servo lag 100 ms, dead band 0.12 rad/s",
    ]
