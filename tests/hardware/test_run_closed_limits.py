"""The closed loop on the simulated Uno cannot hang: a real-time limit, STOP confirmed after it.

A closed-loop run that does not end (a board slower than the wall, a loop that keeps
correcting, a planner or an observer that never comes back) is called off at its real-time
limit: its next request refuses, no window starts after it, and STOP is confirmed from the
caller's thread whether the loop came back or not. The board's pins and STATUS are the
evidence. Before the limit existed, the stuck observer below held ``run_robot_closed_loop``
for good, the port with it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mobipulator.control.executor import ExecutorOptions
from mobipulator.errors import HardwareError, InvalidValueError
from mobipulator.hardware import firmware, robot_link
from mobipulator.hardware import protocol as p
from mobipulator.hardware.board_clock import board_sleep
from mobipulator.hardware.link import Link, LinkSettings, open_serial_port
from mobipulator.hardware.robot_link import default_time_limit, run_robot_closed_loop
from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration
from mobipulator.hardware.virtual_world import VirtualWorld
from mobipulator.planning.search import SearchPlanner
from mobipulator.scenario import Scenario, load_scenario

SCENARIO = """
name = "short-carry"
[robot]
half_length = 0.06
half_width = 0.045
wheel_radius = 0.0127
wheel_width = 0.008
max_wheel_speed = 4.0
start = [0.14, 0.20, 0.0]
[desk]
size = [0.60, 0.45]
[sheet]
preset = "A5"
start = [0.275, 0.20, 0.0]
goal = [0.315, 0.21, 0.1]
tolerance = [0.003, 0.035]
[margins]
hands = 0.004
feet = 0.004
desk = 0.01
"""

SERVOS = ServoModelSettings()
CALIBRATION = model_servo_calibration(SERVOS)
STOPS = tuple(int(x) for x in CALIBRATION.stop_pulses_us)


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    path = tmp_path_factory.mktemp("scenario") / "short-carry.toml"
    path.write_text(SCENARIO)
    return load_scenario(path)


@pytest.fixture
def world(
    firmware_build: firmware.BuildResult, simulator_library: Path, scenario: Scenario
) -> Iterator[tuple[VirtualWorld, Link]]:
    vw = VirtualWorld(firmware_build.elf_path, simulator_library, scenario, servos=SERVOS)
    vw.start()
    link = Link(open_serial_port(vw.port), settings=LinkSettings(ready_timeout_s=2.0))
    try:
        link.connect()
        yield vw, link
    finally:
        link.close()
        vw.close()
    assert vw.error is None and vw.bridge.error is None


class StuckObserver:
    """An observer whose ``sample`` never returns once the wheels have turned (until freed)."""

    def __init__(self, vw: VirtualWorld) -> None:
        self.vw = vw
        self.stuck = threading.Event()
        self.free = threading.Event()

    def sample(self, t, true, est_x, est_P, w) -> None:  # type: ignore[no-untyped-def]
        if self.vw.peak_speeds.any():
            self.stuck.set()
            self.free.wait(60.0)

    def measurement(self, m, fates) -> None:  # type: ignore[no-untyped-def]
        pass

    def event(self, event) -> None:  # type: ignore[no-untyped-def]
        pass

    def plan(self, t, plan, start) -> None:  # type: ignore[no-untyped-def]
        pass


def stopped(vw: VirtualWorld, link: Link) -> None:
    """Idle at the stop pulses, and every model wheel still once the last pulses arrived."""
    st = link.status()
    assert st.state == p.State.IDLE and tuple(st.pulse_us) == STOPS, st
    board_sleep(vw.uno, 0.1)  # the model servos move on the board's clock, not the host's
    assert not vw.speeds().any()


def test_a_run_past_its_real_time_limit_ends_with_stop_confirmed_even_if_stuck(
    world, scenario: Scenario, monkeypatch: pytest.MonkeyPatch
) -> None:
    vw, link = world
    plan = SearchPlanner(speed_fraction=0.8, **ExecutorOptions().planner).plan(
        scenario, time_budget=10.0
    )
    # 1. A run longer than its limit (the plan alone is 3.5 s): called off between two windows,
    # it ends by its own path and STOP is confirmed.
    t0 = time.monotonic()
    with pytest.raises(HardwareError) as err:
        run_robot_closed_loop(
            scenario, link, CALIBRATION, vw.feed, plan=plan.plan, truth=vw.truth, time_limit_s=1.5
        )
    took = time.monotonic() - t0
    text = str(err.value)
    assert "did not end within its real-time limit of 1.5 s" in text, text
    assert text.endswith("; STOP confirmed") and "did not come back" not in text
    assert 1.5 <= took < 1.5 + robot_link.CANCEL_GRACE_S
    stopped(vw, link)

    # 2. A loop that never comes back (its observer is stuck while the wheels turn): the
    # caller's thread stops the robot without it, and says where it was stuck.
    monkeypatch.setattr(robot_link, "CANCEL_GRACE_S", 0.5)
    observer = StuckObserver(vw)
    box: list[BaseException] = []

    def call() -> None:
        try:
            run_robot_closed_loop(
                scenario,
                link,
                CALIBRATION,
                vw.feed,
                plan=plan.plan,
                truth=vw.truth,
                observer=observer,
                time_limit_s=3.0,
            )
        except BaseException as exc:
            box.append(exc)

    caller = threading.Thread(target=call, daemon=True)
    caller.start()
    try:
        assert observer.stuck.wait(20.0), "the wheels never turned"
        caller.join(3.0 + 0.5 + 10.0)
        assert not caller.is_alive(), "run_robot_closed_loop did not return: hung"
        assert len(box) == 1 and isinstance(box[0], HardwareError), box
        text = str(box[0])
        assert "did not end within its real-time limit of 3 s" in text, text
        assert "the loop did not come back within 0.5 s" in text
        assert "test_run_closed_limits.py" in text and "sample" in text, text
        assert text.endswith("; STOP confirmed")
        stopped(vw, link)
    finally:
        observer.free.set()


def test_a_time_limit_that_is_no_number_of_seconds_is_refused_before_anything_moves() -> None:
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InvalidValueError, match="time_limit_s"):
            run_robot_closed_loop(
                None,  # type: ignore[arg-type]
                None,  # type: ignore[arg-type]
                CALIBRATION,
                None,  # type: ignore[arg-type]
                time_limit_s=bad,
            )
    assert default_time_limit() == robot_link.DEFAULT_TIME_LIMIT_S
    long = ExecutorOptions(max_time_s=1000.0)
    assert default_time_limit(long) == robot_link.TIME_LIMIT_FACTOR * 1000.0 + 60.0


class _CancelAfter(threading.Event):
    """Reads as set from its ``k``-th look on (the ``k``-th budget check of the run's plans)."""

    def __init__(self, k: int) -> None:
        super().__init__()
        self.k, self.looks = k, 0

    def is_set(self) -> bool:
        self.looks += 1
        return self.looks >= self.k


def test_a_cancelled_plan_on_the_robot_is_a_safe_stop_with_its_result(
    world, scenario: Scenario
) -> None:
    from mobipulator.control.result import RunStatus
    from mobipulator.planning.budget import cancellable

    vw, link = world
    # The loop runs on a thread of its own: the caller's cancellation reaches its plans.
    event = _CancelAfter(5)
    with cancellable(event):
        out = run_robot_closed_loop(scenario, link, CALIBRATION, vw.feed, truth=vw.truth)
    assert event.looks == 5
    r = out.result
    assert r.status is RunStatus.FAILED and not r.plans
    assert r.events[-1].kind == "stop" and r.events[-1].data["checks"] == 5
    assert r.reason.startswith("planning stopped: planning cancelled at its budget check 5 ")
    assert tuple(out.stop_status.pulse_us) == STOPS
    stopped(vw, link)
