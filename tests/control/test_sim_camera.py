"""The simulated pose camera: rate, latency, noise, dropout, blackout, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from control_support import scenario, start_of

from mobipulator.control.sensor import Sensor, SimulatedCamera
from mobipulator.sensing import SensingConfig
from mobipulator.sim import KinematicPhysics


def _run(config: SensingConfig, seconds: float = 10.0, blackout=None):  # type: ignore[no-untyped-def]
    sc = scenario()
    phys = KinematicPhysics(sc.robot, start_of(sc))
    cam = SimulatedCamera(phys, config, blackout=blackout)
    got = []
    for _ in range(round(seconds / 0.02)):
        phys.step([0.5, 0.5, 1.0, 1.2], 0.02)
        got.extend((phys.time, m) for m in cam.poll())
    return phys, cam, got


def test_rate_latency_and_truth() -> None:
    cfg = SensingConfig(rate_hz=10, latency_s=0.08, position_noise_m=0.0, angle_noise_rad=0.0)
    sc = scenario()
    phys = KinematicPhysics(sc.robot, start_of(sc))
    cam = SimulatedCamera(phys, cfg)
    assert isinstance(cam, Sensor)
    truth = {}
    arrivals = []
    for _ in range(250):
        truth[round(phys.time, 6)] = phys.state
        for m in cam.poll():
            arrivals.append((phys.time, m))
        phys.step([0.5, 0.5, 1.0, 1.2], 0.02)
    times = np.array([m.time for _, m in arrivals])
    np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-9)
    late = np.array([t - m.time for t, m in arrivals])
    assert np.all(late >= 0.08 - 1e-9) and np.all(late < 0.08 + 0.02)
    for _, m in arrivals:
        s = truth[round(m.time, 6)]
        np.testing.assert_allclose(m.robot, s.T_desk_robot, atol=1e-12)
        np.testing.assert_allclose(m.sheet, s.T_desk_sheet, atol=1e-12)


def test_noise_dropout_and_seed() -> None:
    cfg = SensingConfig(position_noise_m=0.001, angle_noise_rad=0.01, dropout=0.3, seed=5)
    _phys, cam, got = _run(cfg, seconds=30.0)
    assert cam.frames_taken == pytest.approx(300, abs=2)
    assert cam.frames_lost / cam.frames_taken == pytest.approx(0.3, abs=0.08)
    # The last frame may still be on its way (latency).
    assert cam.frames_taken - cam.frames_lost - len(got) in (0, 1)
    _, _, again = _run(cfg, seconds=30.0)
    assert [m.robot.tolist() for _, m in got] == [m.robot.tolist() for _, m in again]


def test_blackout_loses_every_frame_in_it() -> None:
    _, _, got = _run(SensingConfig(), seconds=6.0, blackout=(2.0, 4.0))
    times = np.array([m.time for _, m in got])
    assert not np.any((times >= 2.0) & (times < 4.0))
    assert np.any(times >= 4.0)
