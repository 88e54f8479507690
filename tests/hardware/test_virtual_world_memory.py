"""A closed virtual world is freed at once (reference counting), not left to the garbage
collector's next full pass with everything its simulated Uno recorded: the fault soak's memory
grew by that (benchmarks/results-fault-soak.md)."""

from __future__ import annotations

import gc
import time
import weakref
from collections.abc import Iterator
from pathlib import Path

import pytest

from mobipulator.hardware import firmware
from mobipulator.hardware.simavr import F_CPU_HZ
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
