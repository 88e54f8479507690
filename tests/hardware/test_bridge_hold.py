"""PtyBridge.hold_s: simulated time stops at the held instant and goes on after the release."""

from __future__ import annotations

import time
from pathlib import Path

from mobipulator.hardware import firmware
from mobipulator.hardware.simavr import F_CPU_HZ, PtyBridge, SimulatedUno


def _wait(cond, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "the simulation did not get there"
        time.sleep(0.002)


def test_hold_stops_simulated_time_at_the_instant_and_release_resumes_pacing(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> None:
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    bridge = PtyBridge(uno, speed=8.0, step_s=0.004)
    try:
        bridge.hold_s = 0.3
        bridge.start()
        _wait(lambda: uno.time_s >= 0.3 - 1e-6)
        time.sleep(0.2)  # 1.6 s of simulated time at 8x, were it not held
        assert abs(uno.time_s - 0.3) < 100 / F_CPU_HZ
        bridge.hold_s = 0.5  # a later hold while held: runs on to it and stops again
        _wait(lambda: uno.time_s >= 0.5 - 1e-6)
        time.sleep(0.1)
        assert abs(uno.time_s - 0.5) < 100 / F_CPU_HZ
        bridge.hold_s = None
        wall0, sim0 = time.monotonic(), uno.time_s
        _wait(lambda: uno.time_s > sim0 + 0.4)
        # Paced again from the held instant (no burst to catch up the 0.3 s held): at most 8x.
        assert uno.time_s - sim0 <= 8.0 * (time.monotonic() - wall0) + 0.05
    finally:
        bridge.stop()
        uno.close()
    assert bridge.error is None
