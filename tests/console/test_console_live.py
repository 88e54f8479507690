"""LivePhysics: the inner world's motion unchanged, paced to --speed, stopped at the next step."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from mobipulator.console.live import STOP_REASON, LivePhysics, wheel_surfaces
from mobipulator.control.executor import RunStopped
from mobipulator.scenario import default_scenario
from mobipulator.sim import physics_for
from mobipulator.state import State

W = np.array([0.0, 0.0, 2.0, 2.0])


def worlds(speed: float):
    sc = default_scenario()
    seen: list[tuple[float, State]] = []
    stop = threading.Event()
    live = LivePhysics(
        physics_for(sc, "ideal"),
        speed=speed,
        stop=stop,
        publish=lambda t, st, w, slip: seen.append((t, st)),
    )
    return sc, live, physics_for(sc, "ideal"), stop, seen


def test_the_motion_is_the_inner_worlds_and_every_state_is_shown() -> None:
    _, live, ref, _, seen = worlds(float("inf"))
    for _ in range(25):
        a = live.step(W, 0.02)
        b = ref.step(W, 0.02)
        assert np.array_equal(a.T_desk_robot, b.T_desk_robot)
        assert np.array_equal(a.T_sheet_robot, b.T_sheet_robot)
    assert len(seen) == 25 and seen[-1][0] == pytest.approx(0.5)
    assert live.model == "ideal" and live.time == pytest.approx(ref.time)


def test_world_time_runs_at_most_speed_times_the_wall_clock() -> None:
    _, live, _, _, _ = worlds(10.0)
    t0 = time.monotonic()
    for _ in range(11):  # 0.2 s of world time after the first step
        live.step(W, 0.02)
    assert time.monotonic() - t0 >= 0.2 / 10.0 * 0.95


def test_after_stop_the_next_step_raises_and_the_wheels_may_still_be_stilled() -> None:
    _, live, _, stop, seen = worlds(float("inf"))
    live.step(W, 0.02)
    stop.set()
    before = live.state
    with pytest.raises(RunStopped, match=STOP_REASON):
        live.step(W, 0.02)
    assert live.stopped_at == pytest.approx(0.02)
    live.step(np.zeros(4), 0.0)  # the executor's "leave the wheels still"
    assert np.array_equal(live.state.T_desk_robot, before.T_desk_robot)
    assert len(seen) == 1


def test_wheel_surfaces_at_the_start_and_off_the_desk() -> None:
    sc = default_scenario()
    start = State(np.asarray(sc.robot_start, float), sc.shape_start)
    args = (sc.world.sheet_size, sc.world.desk_size)
    assert wheel_surfaces(sc.robot, start, *args) == ["sheet", "sheet", "desk", "desk"]
    # The robot centred on the desk's left edge: its feet (6 cm behind it) are off the desk.
    off = State(np.array([0.0, 0.30, 0.0]), sc.shape_start)
    assert wheel_surfaces(sc.robot, off, *args)[2:] == ["off", "off"]
