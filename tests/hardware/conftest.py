"""Fixtures for the firmware tests: one firmware build and one simulator library per session.

The toolchain (gcc-avr, avr-libc, arduino-core-avr, libsimavr-dev) is installed by the project's
own set-up (`make system-deps`): without it these tests skip, or fail when CI is set.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from mobipulator.hardware import firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.simavr import SimulatedUno
from support import skip_or_fail

AVR_TOOLS = ("avr-gcc", "avr-g++", "avr-size", "make")
SIM_HEADER = Path("/usr/include/simavr/sim_avr.h")
CORE_DIR = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino")


def require_tool(*names: str, paths: tuple[Path, ...] = ()) -> None:
    """Skip the test if a program (or file) is missing; fail instead when CI is set."""
    missing = [n for n in names if shutil.which(n) is None]
    missing += [str(p) for p in paths if not p.exists()]
    if missing:
        skip_or_fail(f"missing {', '.join(missing)} (install with `make system-deps`)")


@pytest.fixture(scope="session")
def build_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("firmware-build")


@pytest.fixture(scope="session")
def firmware_build(build_dir: Path) -> firmware.BuildResult:
    require_tool(*AVR_TOOLS, paths=(CORE_DIR,))
    return firmware.build(build_dir)


@pytest.fixture(scope="session")
def simulator_library(build_dir: Path) -> Path:
    require_tool("gcc", "make", paths=(SIM_HEADER,))
    return firmware.build_simulator_library(build_dir)


@pytest.fixture(scope="session")
def native_parser(build_dir: Path) -> Path:
    require_tool("gcc", "make")
    return firmware.build_native_parser(build_dir)


@pytest.fixture
def fresh_uno(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> Iterator[SimulatedUno]:
    """A freshly powered simulated Uno (blank EEPROM), run until its READY banner arrived: its
    outputs are off until stop pulses are set."""
    sim = SimulatedUno(firmware_build.elf_path, simulator_library)
    sim.run_until_message(lambda r: r.tag == 0, timeout_s=0.05)
    yield sim
    sim.close()


@pytest.fixture
def uno(fresh_uno: SimulatedUno) -> SimulatedUno:
    """A simulated Uno after READY with stop pulses of 1500 us set (outputs on, all stopped)."""
    reply = fresh_uno.request(p.SetStopPulses((1500, 1500, 1500, 1500)), 250)
    assert isinstance(reply, p.Ack)
    return fresh_uno
