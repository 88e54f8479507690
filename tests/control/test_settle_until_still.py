"""The corrective phase's settle waits while the estimated sheet still moves: a sheet that
lagged the hands catches up after they stop, and the camera shows it late."""

from __future__ import annotations

import math

import numpy as np
from control_support import scenario, start_of

from mobipulator import se2
from mobipulator.control.executor import ExecutorOptions, _ClosedLoop
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.sensing import SensingConfig
from mobipulator.sim import KinematicPhysics
from mobipulator.state import State


class CatchingUp(KinematicPhysics):
    """The ideal world, but from ``start_s`` on the sheet slides ``lag_m`` along x on its own,
    as ``lag_m (1 - exp(-t / tau))``, while the robot stands still (it catches up with hands
    that stopped before it did)."""

    def __init__(self, robot, state, lag_m=0.008, tau_s=0.3, start_s=1.0) -> None:  # type: ignore[no-untyped-def]
        super().__init__(robot, state)
        self.lag_m, self.tau_s, self.start_s = lag_m, tau_s, start_s

    def step(self, wheel_speeds, dt, mode="dual"):  # type: ignore[no-untyped-def, override]
        st = super().step(wheel_speeds, dt, mode)
        t0, t1 = (max(t - self.start_s, 0.0) for t in (self.time - dt, self.time))
        d = self.lag_m * (math.exp(-t0 / self.tau_s) - math.exp(-t1 / self.tau_s))
        P = st.T_desk_sheet + np.array([d, 0.0, 0.0])
        self._state = State(st.T_desk_robot, se2.compose(se2.inverse(P), st.T_desk_robot))
        return self._state


def _settled(still_waits: int) -> tuple[float, list[float]]:
    """World time after one corrective-phase settle, and the estimate's sheet x [m] at each
    control step of it."""
    sc = scenario("a5-open")
    world = CatchingUp(sc.robot, start_of(sc))
    cam = SimulatedCamera(world, SensingConfig(latency_s=0.12, seed=3))
    loop = _ClosedLoop(sc, world, cam, ExecutorOptions(still_waits=still_waits))
    xs: list[float] = []
    tick = loop.drive.tick

    def recorded(w):  # type: ignore[no-untyped-def]
        tick(w)
        xs.append(float(loop.drive.est.x[3]))

    loop.drive.stand_still(1.0)  # the first frames: the estimate has converged
    loop.drive.tick = recorded  # type: ignore[method-assign]
    loop.corrector.settle()
    return world.time - 1.0, xs


def test_the_settle_waits_for_a_sheet_that_is_still_catching_up() -> None:
    t_fixed, _ = _settled(0)
    t_wait, xs = _settled(4)
    assert math.isclose(t_fixed, 0.4, abs_tol=1e-9)
    # It waited, in steps of 0.2 s and at most 4, while the estimate moved (more than one
    # frame's noise, 0.5 mm here); the sheet slowed down meanwhile.
    assert 0.6 - 1e-9 <= t_wait <= 1.2 + 1e-9
    steps = round(0.2 / 0.02)
    waits = [
        abs(xs[-1 - k * steps] - xs[-1 - (k + 1) * steps]) for k in range((len(xs) - 20) // steps)
    ]
    assert len(waits) >= 2 and waits[0] < 0.5 * waits[-1]


def test_a_still_sheet_takes_one_settle() -> None:
    sc = scenario("a5-open")
    world = KinematicPhysics(sc.robot, start_of(sc))
    cam = SimulatedCamera(world, SensingConfig(latency_s=0.12, seed=3))
    loop = _ClosedLoop(sc, world, cam, ExecutorOptions())
    loop.drive.stand_still(0.6)  # the first frames: the estimate has converged
    t0 = world.time
    loop.corrector.settle()
    assert world.time - t0 <= 0.4 + 0.2 + 1e-9  # at most one wait to see it stands still
