"""A starved simulated Uno runs slow, it never races to catch up; the simulated camera's silence is
measured on the board's clock.

Under load (2 cores, load 10-25) the bridge thread lost the CPU for a while and then ran flat out
to catch the wall clock up: a 0.1 s window passed in about 30 ms of wall time, and the closed
loop's next window, sent on time by the wall clock, found the queue empty (11-17 "restarts"
against at most 5). A real board's clock never outpaces the wall clock.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from mobipulator.control.executor import RunStopped
from mobipulator.errors import InvalidValueError
from mobipulator.hardware import firmware
from mobipulator.hardware.robot_link import ClockedSensor
from mobipulator.hardware.simavr import PtyBridge, SimulatedUno

STARVE_S = 0.15


def board_seconds_after_a_stall(
    elf: Path, library: Path, max_lag_s: float | None
) -> tuple[float, float]:
    """(simulated s, wall s) from the end of a 0.15 s stall of the bridge's thread until 0.3 s of
    simulated time later."""
    uno = SimulatedUno(elf, library)
    bridge = PtyBridge(uno, reset_on_open=False, max_lag_s=max_lag_s)
    done: list[float] = []

    def starve() -> None:  # the bridge's thread loses the CPU once, at 0.2 s simulated
        if not done and uno.time_s >= 0.2:
            time.sleep(STARVE_S)
            done.append(time.monotonic())

    bridge.on_step = starve
    try:
        bridge.start()
        deadline = time.monotonic() + 20.0
        while not done:
            assert time.monotonic() < deadline, "the simulation did not get to 0.2 s"
            time.sleep(0.002)
        sim0, wall0 = uno.time_s, done[0]
        while uno.time_s < sim0 + 0.3:
            assert time.monotonic() < deadline, "the simulation stopped"
            time.sleep(0.002)
        return uno.time_s - sim0, time.monotonic() - wall0
    finally:
        bridge.stop()
        uno.close()
        assert bridge.error is None


def test_a_starved_bridge_resumes_at_its_pace_instead_of_racing(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> None:
    elf = firmware_build.elf_path
    # (Without a limit, max_lag_s=None, the old pacing, it catches the 0.15 s up: 0.3 s of its
    # time in about 0.2 s of wall here, when the machine can run it that fast.)
    # With a limit, never faster than the wall clock by more than the lag kept (20 ms) and a step.
    sim_s, wall_s = board_seconds_after_a_stall(elf, simulator_library, 0.02)
    assert sim_s <= wall_s + 0.02 + 0.004, (sim_s, wall_s)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_a_bad_lag_limit_is_refused(bad: float) -> None:
    with pytest.raises(InvalidValueError, match="max_lag_s"):
        PtyBridge(None, max_lag_s=bad)  # type: ignore[arg-type]


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_the_cameras_silence_is_measured_on_its_own_clock() -> None:
    board = FakeClock()
    feed = ClockedSensor(0.001, 0.01, stall_s=1.5)
    feed.stall_clock = board
    feed.push(time.monotonic(), time.monotonic(), None, None)
    # A board at a quarter of real time: its 10 Hz camera's frames 0.4 s of wall apart; a
    # stalled machine: 1.6 s of wall without a frame, but only 0.4 s of the board's time.
    board.t += 0.4
    assert feed.poll() == []
    # 1.6 s of the board's time without a frame: the camera stopped.
    board.t += 1.2
    with pytest.raises(RunStopped, match=r"none for 1\.6 s"):
        feed.poll()
    # A real camera: the monotonic clock, unchanged.
    real = ClockedSensor(0.001, 0.01, stall_s=0.05)
    assert real.stall_clock is time.monotonic
    real.push(time.monotonic(), time.monotonic(), None, None)
    time.sleep(0.06)
    with pytest.raises(RunStopped, match="camera stopped delivering frames"):
        real.poll()
