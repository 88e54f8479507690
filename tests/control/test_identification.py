"""Online identification of the servos' lag and dead band (control/identification.py), on a
world written apart from the estimator's model (benchmarks/unknown_world.py)."""

from __future__ import annotations

import sys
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


def _drive(world: unknown_world.UnknownWorld, seed: int, noise: float = 5e-4) -> ServoIdentifier:
    """Piecewise-constant feet commands for 12 s, a 10 Hz camera with ``noise`` [m]."""
    rng = np.random.default_rng(seed)
    ident = ServoIdentifier(world.robot)
    dt = 0.02
    w = np.zeros(4)
    for k in range(600):
        if k % 25 == 0:
            w = np.array([0.0, 0.0, *rng.uniform(-3, 3, 2)])
            if rng.random() < 0.3:
                w[2:] = rng.uniform(-0.3, 0.3, 2)  # slow: inside and about the dead band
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
    # A slew-rate limit is not in the fit's structure: it shows partly as dead band.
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


def test_a_fit_in_use_is_kept_unless_another_is_clearly_better() -> None:
    world = _world(0.1, 0.15)
    ident = _drive(world, 1)
    best = ident.fit(world.time)
    assert best is not None
    # A neighbour of the grid in use is kept (the data cannot tell them apart by 10 %) ...
    kept = ident.fit(world.time, (0.1, 0.12))
    assert kept is not None and (kept.lag_s, kept.dead_band) == (0.1, 0.12)
    # ... a pair far off is not.
    moved = ident.fit(world.time, (0.0, 0.0))
    assert moved is not None and (moved.lag_s, moved.dead_band) == (best.lag_s, best.dead_band)
