"""A closed virtual world is freed at once (reference counting), not left to the garbage
collector's next full pass with everything its simulated Uno recorded: the fault soak's memory
grew by that (benchmarks/results-fault-soak.md). A closed simulated Uno gives back all the native
memory libsimavr took for it."""

from __future__ import annotations

import ctypes
import gc
import time
import weakref
from collections.abc import Iterator
from pathlib import Path

import pytest

from mobipulator.hardware import firmware
from mobipulator.hardware.simavr import F_CPU_HZ, SimulatedUno
from mobipulator.hardware.virtual_world import VirtualWorld
from mobipulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def no_collector() -> Iterator[None]:
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def _run_briefly(world: VirtualWorld, seconds: float = 0.05) -> None:
    """Let the bridge step the board (and the world's hook) for ``seconds`` of board time."""
    deadline = time.monotonic() + 30.0
    while world.uno.cycle < seconds * F_CPU_HZ and time.monotonic() < deadline:
        time.sleep(0.01)
    assert world.uno.cycle >= seconds * F_CPU_HZ, "the bridge never stepped the board"


def test_closed_worlds_and_their_unos_are_freed_without_the_collector(
    firmware_build: firmware.BuildResult, simulator_library: Path, no_collector: None
) -> None:
    scenario = load_scenario(ROOT / "tests" / "data" / "short-carry.toml")
    feeds = []  # what a caller keeps (a run's tracker hooks hold the feed)
    worlds, unos = [], []
    for _ in range(3):
        world = VirtualWorld(firmware_build.elf_path, simulator_library, scenario)
        with world:
            _run_briefly(world)
        assert world.uno.output, "the board said nothing (READY expected)"
        stopped_s = world.uno.time_s
        feeds.append(world.feed)
        worlds.append(weakref.ref(world))
        unos.append(weakref.ref(world.uno))
        del world
    assert [w() for w in worlds] == [None, None, None]
    assert [u() for u in unos] == [None, None, None]
    # The kept feed still reads the board's clock, stopped where the board was switched off.
    assert feeds[-1].stall_clock() == stopped_s


class _MallInfo2(ctypes.Structure):
    """glibc's ``struct mallinfo2`` (malloc.h), sizes in bytes."""

    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()
        )
    ]


def _malloc_in_use_bytes() -> int:
    """Bytes the C heap has handed out and not had back (``mallinfo2().uordblks``; main arena)."""
    mallinfo2 = ctypes.CDLL(None).mallinfo2
    mallinfo2.restype = _MallInfo2
    return int(mallinfo2().uordblks)


def test_a_closed_simulated_uno_gives_back_its_native_memory(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> None:
    # simavr's avr_terminate leaves the I/O-register IRQs, the IRQ pool, the interrupt
    # vectors' IRQ names and hooks and the ELF's symbol table behind: 11.4 kB a power-on before
    # mpsim_destroy freed them (a 200-round soak grew by that every round). Python's own
    # allocations of a power-on are freed as well once collected, so the C heap is flat.
    def power_on_and_off() -> None:
        uno = SimulatedUno(firmware_build.elf_path, simulator_library)
        uno.run_for(0.002)
        assert uno.cycle >= 0.002 * F_CPU_HZ
        uno.close()

    for _ in range(10):  # the first power-ons fill caches (ctypes prototypes, the decoder's)
        power_on_and_off()
    gc.collect()
    before = _malloc_in_use_bytes()
    n = 60
    for _ in range(n):
        power_on_and_off()
    gc.collect()
    per_power_on = (_malloc_in_use_bytes() - before) / n
    assert per_power_on < 1000, f"{per_power_on:.0f} bytes of C heap kept per power-on"
