"""Pieces of the robot link's Physics that need no board: the pulse table, the world clock,
the options, the clocked sensor."""

from __future__ import annotations

import time

import numpy as np
import pytest

from mobipulator.control.executor import RunStopped
from mobipulator.errors import InvalidValueError
from mobipulator.hardware.calibration import (
    nominal_calibration,
    pulses_to_wheel_speeds,
    wheel_speeds_to_pulses,
)
from mobipulator.hardware.robot_link import ClockedSensor, PulseTable, WindowOptions, WorldClock
from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration


@pytest.mark.parametrize(
    "calibration", [nominal_calibration(), model_servo_calibration(ServoModelSettings())]
)
def test_the_pulse_table_gives_the_calibrations_nearest_speed(calibration) -> None:
    rng = np.random.default_rng(3)
    table = PulseTable(calibration)
    speeds = rng.uniform(-4.5, 4.5, (30, 4))
    speeds[:3] = 0.0
    speeds[3:12] *= 0.01  # in and around the dead bands
    # (the calibration's own inverse, the reference, takes some 30 ms a call: few samples)
    for w in speeds:
        mine = np.array(table.pulses(w))
        theirs = wheel_speeds_to_pulses(calibration, w, clamp=True)
        err_mine = np.abs(pulses_to_wheel_speeds(calibration, mine) - w)
        err_theirs = np.abs(pulses_to_wheel_speeds(calibration, theirs) - w)
        np.testing.assert_allclose(err_mine, err_theirs, atol=1e-12)
        if not np.any(w):
            np.testing.assert_array_equal(mine, calibration.stop_pulses_us)


def test_the_world_clock_maps_windows_and_the_gaps_between() -> None:
    clock = WorldClock(origin=100.0)
    assert clock.world_of(99.0) == 0.0
    clock.add(100.0, 0.0, 0.1)
    clock.add(100.1, 0.1, 0.1)
    clock.add(103.0, 0.2, 0.1)  # the host planned for 2.8 s: the world clock stood
    assert clock.world_of(99.0) == 0.0
    assert clock.world_of(100.05) == pytest.approx(0.05)
    assert clock.world_of(100.15) == pytest.approx(0.15)
    assert clock.world_of(101.5) == pytest.approx(0.2)  # between windows: the wheels stood
    assert clock.world_of(103.02) == pytest.approx(0.22)
    assert clock.world_of(200.0) == pytest.approx(0.3)


def test_the_world_clock_counts_time_inside_a_window_on_the_boards_clock() -> None:
    # A simulated board on a loaded machine at a quarter of real time: a 0.1 s window lasts
    # 0.4 s of the wall. A frame taken half-way through it is half-way into it (without the
    # board's clock it was mapped to the window's end: the estimator fused it 0.05 s late).
    clock = WorldClock(origin=0.0)
    for i in range(4):
        clock.sync(0.4 * i, 5.0 + 0.1 * i)  # STATUS: (monotonic, board time) at each start
        clock.add(0.4 * i, 0.1 * i, 0.1)
    clock.sync(1.55, 5.3875)  # a poll near the last window's end
    assert clock.world_of(0.2) == pytest.approx(0.05)
    assert clock.world_of(0.5) == pytest.approx(0.125)
    assert clock.world_of(1.5) == pytest.approx(0.3 + 0.075)
    assert clock.world_of(1.7) == pytest.approx(0.4)  # past the last pair: at most its end
    # A board keeping the wall's pace maps as without the pairs.
    real = WorldClock(origin=0.0)
    for i in range(3):
        real.sync(0.1 * i + 0.001, 7.0 + 0.1 * i)
        real.add(0.1 * i, 0.1 * i, 0.1)
    assert real.world_of(0.05) == pytest.approx(0.05)
    assert real.world_of(0.17) == pytest.approx(0.17)
    # The board's clock going back (a reset) starts the pairs again.
    real.sync(0.5, 0.002)
    assert real.world_of(0.25) == pytest.approx(0.25)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"control_step_s": 0.01}, "control_step_s"),
        ({"control_step_s": float("nan")}, "control_step_s"),
        ({"poll_s": 0.05}, "poll_s"),
        ({"watchdog_ms": 100}, "watchdog_ms"),
        ({"watchdog_ms": 5}, "watchdog_ms"),
        ({"heartbeat_s": 0.5}, "heartbeat_s"),
        ({"queue_ahead": 3}, "queue_ahead"),
        ({"queue_ahead": 0}, "queue_ahead"),
        ({"queue_ahead": True}, "queue_ahead"),
        ({"queue_ahead": "two"}, "queue_ahead"),
    ],
)
def test_window_options_out_of_range_name_the_field(kw, field) -> None:
    with pytest.raises(InvalidValueError) as err:
        WindowOptions(**kw)
    assert err.value.field == field


def test_the_world_clock_maps_board_time_back_to_the_monotonic_clock() -> None:
    clock = WorldClock(origin=0.0)
    assert clock.wall_time(3.0) == 3.0  # no pairs: a second a second
    for t, b in ((1.0, 5.0), (1.4, 5.1), (2.0, 5.4)):  # a board at a quarter, then half pace
        clock.sync(t, b)
    for wall in (0.5, 1.0, 1.2, 1.7, 2.0, 2.5):
        assert clock.wall_time(clock.board_time(wall)) == pytest.approx(wall)
    assert clock.wall_time(5.05) == pytest.approx(1.2)
    assert clock.wall_time(5.6) == pytest.approx(2.2)  # past the last pair: its pace is 1


def test_the_clocked_sensor_delivers_what_arrived_on_the_world_clock() -> None:
    sensor = ClockedSensor(0.0005, 0.005)
    now = time.monotonic()
    clock = WorldClock(now - 1.0)
    clock.add(now - 1.0, 5.0, 2.0)
    sensor.clock = clock
    pose = np.array([0.1, 0.2, 0.3])
    sensor.push(now - 0.5, now - 0.4, pose, None)
    sensor.push(now - 0.3, now + 60.0, pose, pose)  # not yet arrived
    sensor.push(now - 0.2, now - 0.1, None, None)  # nothing seen: not a measurement
    out = sensor.poll()
    assert len(out) == 1
    assert out[0].time == pytest.approx(5.5, abs=1e-6)
    assert out[0].sheet is None and out[0].position_std_m == 0.0005
    sensor.fail("the camera is gone")
    with pytest.raises(RunStopped, match="the camera is gone"):
        sensor.poll()
