"""Online identification of the servos' lag, dead band and slew rate
(control/identification.py), on worlds written apart from the estimator's model
(benchmarks/unknown_world.py, and small servo worlds written here)."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mobipulator.control.identification import (
    IdentificationOptions,
    ServoDynamics,
    ServoIdentifier,
)
from mobipulator.errors import InvalidValueError
from mobipulator.robot import Robot
from mobipulator.state import State

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import unknown_world


def _world(lag: float, dead: float, law: str = "lag") -> unknown_world.UnknownWorld:
    d = unknown_world.draw_world(4)
    servo = replace(d.servo, law=law, lag_s=lag, dead_band=np.full(4, dead))
    d = replace(d, servo=servo, sheet=replace(d.sheet, hold=0.0))
    robot = Robot()
    return unknown_world.UnknownWorld(robot, State(np.array([0.3, 0.3, 0.0]), np.zeros(3)), d)


def _feet_commands(rng: np.random.Generator) -> Iterator[tuple[int, np.ndarray]]:
    """(step, command (4,) [rad/s]) for 600 steps of 0.02 s: the feet's commands held 0.5 s
    each, random in +-3 rad/s or (three times in ten) slow, about the dead band. Drawn lazily
    from ``rng`` (the caller draws its camera noise from it between steps)."""
    w = np.zeros(4)
    for k in range(600):
        if k % 25 == 0:
            w = np.array([0.0, 0.0, *rng.uniform(-3, 3, 2)])
            if rng.random() < 0.3:
                w[2:] = rng.uniform(-0.3, 0.3, 2)  # slow: inside and about the dead band
        yield k, w


def _drive(world: unknown_world.UnknownWorld, seed: int, noise: float = 5e-4) -> ServoIdentifier:
    """Piecewise-constant feet commands for 12 s, a 10 Hz camera with ``noise`` [m]."""
    rng = np.random.default_rng(seed)
    ident = ServoIdentifier(world.robot)
    dt = 0.02
    for k, w in _feet_commands(rng):
        ident.command(world.time, w, dt)
        world.step(w, dt)
        if k % 5 == 4:
            p = np.asarray(world.state.T_desk_robot, dtype=float).copy()
            p[:2] += rng.normal(0, noise, 2)
            p[2] += rng.normal(0, noise * 5, 1)[0]
            ident.frame(world.time, p)
    return ident


@pytest.mark.parametrize(
    ("lag", "dead", "law", "dead_tol"),
    # Without ``fit_slew`` a slew-rate limit shows partly as dead band (and as lag: the "slew"
    # law's own lag is 0.3 lag_s).
    [(0.1, 0.15, "lag", 0.03), (0.06, 0.1, "slew", 0.07)],
)
def test_fit_finds_the_lag_and_the_dead_band(
    lag: float, dead: float, law: str, dead_tol: float
) -> None:
    world = _world(lag, dead, law)
    fit = _drive(world, 1).fit(world.time)
    assert fit is not None
    assert abs(fit.lag_s - lag) <= 0.021
    assert abs(fit.dead_band - dead) <= dead_tol
    assert fit.residual < 0.7 * fit.plain_residual


def test_with_fit_slew_the_slew_law_reads_as_a_slew_limit() -> None:
    world = _world(0.06, 0.1, "slew")
    ident = _drive(world, 1)
    ident.o = IdentificationOptions(fit_slew=True)
    fit = ident.fit(world.time)
    assert fit is not None
    assert abs(fit.lag_s - 0.3 * 0.06) <= 0.021  # the law's own lag, not 60 ms
    slew = world.draw.servo.slew_rad_s2
    assert slew / 1.3 <= fit.slew_rad_s2 <= slew * 1.3
    assert fit.residual < 0.7 * fit.plain_residual


def test_plain_servos_give_no_fit() -> None:
    world = _world(1e-4, 0.0)
    assert _drive(world, 2).fit(world.time) is None


def test_dynamics_lag_and_dead_band() -> None:
    s = ServoDynamics(lag_s=0.1, dead_band=0.2)
    assert np.allclose(s.target([0.1, -0.1, 1.0, -1.0]), [0, 0, 0.8, -0.8])
    # The mean over a step of a first-order lag from 0 towards 0.8.
    mean = s.advance([0, 0, 1.0, 0], 0.02)
    k = np.exp(-0.2)
    assert mean[2] == pytest.approx(0.8 - 0.8 * 0.1 * (1 - k) / 0.02)
    assert s.speeds[2] == pytest.approx(0.8 * (1 - k))
    assert np.allclose(s.target(s.compensate([0.5, -0.5, 0.0, 1e-3])), [0.5, -0.5, 0.0, 0.0])


def test_options_are_checked() -> None:
    with pytest.raises(InvalidValueError, match=r"identification\.window_s"):
        IdentificationOptions(window_s=0.0)
    with pytest.raises(InvalidValueError, match="interval_s"):
        IdentificationOptions(interval_s=(0.5, 0.1))
    with pytest.raises(InvalidValueError, match="fit_slew"):
        IdentificationOptions(fit_slew=1)  # type: ignore[arg-type]


def test_a_fit_in_use_is_kept_unless_another_is_clearly_better() -> None:
    world = _world(0.1, 0.15)
    ident = _drive(world, 1)
    best = ident.fit(world.time)
    assert best is not None
    # A neighbour of the grid in use is kept (the data cannot tell them apart by 10 %) ...
    kept = ident.fit(world.time, (0.1, 0.12, math.inf))
    assert kept is not None and (kept.lag_s, kept.dead_band) == (0.1, 0.12)
    # ... a pair far off is not.
    moved = ident.fit(world.time, (0.0, 0.0, math.inf))
    assert moved is not None and (moved.lag_s, moved.dead_band) == (best.lag_s, best.dead_band)


class _Servos:
    """Two feet servos written apart from ServoDynamics (1 ms substeps): the command through a
    dead band [rad/s], a gain and an offset, then a first-order lag [s] (0: none), then a
    slew-rate limit [rad/s^2] (None: none)."""

    def __init__(self, lag: float, slew: float | None, dead: float) -> None:
        self.lag, self.slew, self.dead = lag, slew, dead
        self.gain, self.offset = np.array([1.08, 0.93]), np.array([0.05, -0.04])
        self.speed = np.zeros(2)

    def step(self, w: np.ndarray, h: float) -> None:
        tgt = self.gain * np.sign(w) * np.maximum(np.abs(w) - self.dead, 0) + self.offset
        want = tgt
        if self.lag > 0:
            want = self.speed + (tgt - self.speed) * (1 - math.exp(-h / self.lag))
        if self.slew is not None:
            want = self.speed + np.clip(want - self.speed, -self.slew * h, self.slew * h)
        self.speed = want


def _drive_servos(servos: _Servos, seed: int) -> tuple[ServoIdentifier, float]:
    """The feet's unicycle driven by ``servos`` for 12 s of piecewise-constant commands, seen
    by a 10 Hz camera with 0.2 mm / 1 mrad of noise; the identifier and the end time [s]."""
    robot = Robot()
    a, b, c = robot.a, robot.b, robot.c
    rng = np.random.default_rng(seed)
    q = np.array([0.3, 0.3, 0.0])  # the rear-axle midpoint on the desk
    ident = ServoIdentifier(robot, IdentificationOptions(fit_slew=True))
    dt, h, t = 0.02, 0.001, 0.0
    for k, w in _feet_commands(rng):
        ident.command(t, w, dt)
        for _ in range(20):
            servos.step(w[2:], h)
            v = c * (servos.speed[0] + servos.speed[1]) / 2
            om = c * (servos.speed[1] - servos.speed[0]) / (2 * b)
            q = q + h * np.array([v * math.cos(q[2]), v * math.sin(q[2]), om])
        t += dt
        if k % 5 == 4:
            noise = rng.normal(0, 2e-4, 3) * (1, 1, 5)
            pose = np.array([q[0] + a * math.cos(q[2]), q[1] + a * math.sin(q[2]), q[2]])
            ident.frame(t, pose + noise)
    return ident, t


@pytest.mark.parametrize(
    ("lag", "slew", "dead", "lag_tol"),
    [
        (0.10, None, 0.15, 0.021),  # lag only: no slew limit is read
        (0.0, 20.0, 0.15, 0.041),  # slew only (without the term: 60-80 ms of lag)
        (0.08, 15.0, 0.15, 0.021),  # both (without the term: 100-120 ms of lag)
    ],
)
def test_the_fit_tells_a_slew_limit_from_a_lag(
    lag: float, slew: float | None, dead: float, lag_tol: float
) -> None:
    ident, t = _drive_servos(_Servos(lag, slew, dead), 1)
    fit = ident.fit(t)
    assert fit is not None
    assert abs(fit.lag_s - lag) <= lag_tol
    assert abs(fit.dead_band - dead) <= 0.041
    if slew is None:
        assert fit.slew_rad_s2 == math.inf
    else:
        # Within the grid's neighbours (11, 16, 22, 30, 40 rad/s^2).
        assert slew / 1.3 <= fit.slew_rad_s2 <= slew * 1.3
    assert fit.residual < 0.3 * fit.plain_residual


def test_dynamics_slew_limit() -> None:
    s = ServoDynamics(lag_s=0.0, slew_rad_s2=10.0)
    # A step of 1 rad/s with 0.2 rad/s of change allowed per 0.02 s step: a ramp.
    mean = s.advance([0, 0, 1.0, -0.1], 0.02)
    assert np.allclose(s.speeds, [0, 0, 0.2, -0.1])
    assert np.allclose(mean, [0, 0, 0.1, -0.1])
    for _ in range(4):
        s.advance([0, 0, 1.0, -0.1], 0.02)
    assert np.allclose(s.speeds, [0, 0, 1.0, -0.1])
    # No limit: the lag alone, exactly as before.
    a, b = ServoDynamics(lag_s=0.1), ServoDynamics(lag_s=0.1, slew_rad_s2=math.inf)
    assert np.array_equal(a.advance([0, 0, 1, 2], 0.02), b.advance([0, 0, 1, 2], 0.02))
