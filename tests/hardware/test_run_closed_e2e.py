"""The closed loop on the simulated Uno: the firmware's pulses move a simulated desk in wall time.

The virtual world (mobipulator.hardware.virtual_world) turns its model servos by the pulse widths
the firmware outputs and moves an ideal-model world with their speeds; a simulated camera watches
that world. The host calibration is exact for the nominal servos; the world's servos are 10 %
off it, so an open-loop run misses the goal. Assertions are on the world's TRUE state.

Wall-time tests on a loaded machine: every timing bound is generous, and waits are on the
board's clock (the simulated Uno's time; a starved simulator runs slow, it never races).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from mobipulator.control.executor import ExecutorOptions
from mobipulator.control.result import RunStatus, sheet_goal_error
from mobipulator.errors import HardwareError
from mobipulator.hardware import board_clock, firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import wheel_speeds_to_pulses
from mobipulator.hardware.driver import RunSettings, run_plan
from mobipulator.hardware.link import Link, LinkSettings, open_serial_port
from mobipulator.hardware.port_filter import LoseReply
from mobipulator.hardware.robot_link import (
    RobotLinkPhysics,
    RunLog,
    WindowOptions,
    run_robot_closed_loop,
)
from mobipulator.hardware.simavr import F_CPU_HZ
from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration
from mobipulator.hardware.virtual_world import VirtualWorld
from mobipulator.planning.search import SearchPlanner
from mobipulator.scenario import Scenario, load_scenario
from mobipulator.state import State
from support import SHORT_CARRY, work

#: A short carry with a small turn: a plan of about 3.5 s.
SCENARIO = SHORT_CARRY.read_text(encoding="utf-8")

NOMINAL = ServoModelSettings()
#: The world's servos: 10 % faster or slower than the calibration says.
MISMATCH = ServoModelSettings(
    gains=tuple(g * f for g, f in zip(NOMINAL.gains, (1.1, 0.9, 1.1, 0.9), strict=True))  # type: ignore[arg-type]
)
CALIBRATION = model_servo_calibration(NOMINAL)
STOPS = tuple(int(x) for x in CALIBRATION.stop_pulses_us)


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    path = tmp_path_factory.mktemp("scenario") / "short-carry.toml"
    path.write_text(SCENARIO)
    return load_scenario(path)


@pytest.fixture
def world(
    firmware_build: firmware.BuildResult, simulator_library: Path, scenario: Scenario
) -> Iterator[Callable[..., tuple[VirtualWorld, Link]]]:
    made: list[tuple[VirtualWorld, Link]] = []

    def make(**kw: object) -> tuple[VirtualWorld, Link]:
        kw.setdefault("servos", MISMATCH)
        vw = VirtualWorld(firmware_build.elf_path, simulator_library, scenario, **kw)  # type: ignore[arg-type]
        vw.start()
        link = Link(open_serial_port(vw.port), settings=LinkSettings(ready_timeout_s=2.0))
        made.append((vw, link))
        link.connect()
        return vw, link

    yield make
    for vw, link in made:
        link.close()
        vw.close()
        assert vw.error is None and vw.bridge.error is None


def board_sleep(vw: VirtualWorld, seconds: float) -> None:
    """Wait until ``seconds`` of the simulated board's time have passed (a loaded machine slows
    the board: its time, not the wall's, is what its windows and servos run on)."""
    board_clock.board_sleep(vw.uno, seconds)


def settled(vw: VirtualWorld) -> np.ndarray:
    """The model wheels' speeds once the last pulses have had time to arrive."""
    board_sleep(vw, 0.1)
    return vw.speeds()


def test_closed_loop_corrects_a_servo_mismatch_that_open_loop_leaves(
    world, scenario: Scenario, tmp_path: Path
) -> None:
    vw, link = world()
    log = RunLog.open(tmp_path / "run.jsonl")
    out = run_robot_closed_loop(scenario, link, CALIBRATION, vw.feed, truth=vw.truth, log=log)
    log.close()
    r = out.result
    true_err = sheet_goal_error(vw.truth(), scenario.sheet_goal)
    assert r.status is RunStatus.EXACT, r.reason
    assert true_err[0] < 0.002 and np.degrees(true_err[1]) < 1.0, true_err
    # What the result reports is the world's truth, not the estimate.
    assert r.goal_error == pytest.approx(true_err, abs=1e-4)
    assert out.windows > 20 and out.saturated == 0
    # The windows followed each other: the queue ran empty only while the host planned.
    assert out.restarts <= r.replans + r.corrections + 2
    assert out.stop_status.state == p.State.IDLE and tuple(out.stop_status.pulse_us) == STOPS
    assert not settled(vw).any()
    kinds = [line.split('"kind": "')[1].split('"')[0] for line in (tmp_path / "run.jsonl").open()]
    assert {"command", "measurement", "estimate", "event", "result"} <= set(kinds)

    # Open loop (robot run), the same world and servos, the plan from the start: centimetres off.
    vw2, link2 = world()
    plan = SearchPlanner(speed_fraction=0.8, **ExecutorOptions().planner).plan(
        scenario, **work(10.0)
    )
    # (under load the simulated Uno runs slower than the wall clock: a generous end margin)
    run_plan(link2, plan.plan, CALIBRATION, settings=RunSettings(end_margin_s=60.0))
    open_err = sheet_goal_error(vw2.truth(), scenario.sheet_goal)
    assert open_err[0] > 0.005 or np.degrees(open_err[1]) > 3.0, open_err
    assert open_err[0] > 3 * true_err[0]


@pytest.mark.parametrize("ahead", [1, 2])
def test_a_new_command_takes_over_within_the_windows_queued_and_a_silent_host_stops(
    world, scenario: Scenario, ahead: int
) -> None:
    vw, link = world(servos=NOMINAL, keep_edges=True)
    start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    window = WindowOptions(control_step_s=0.1, queue_ahead=ahead)
    phys = RobotLinkPhysics(link, CALIBRATION, start, window)
    phys.begin()
    a, b = np.array([1.0, 1.0, 2.0, 2.0]), np.array([-1.0, 0.5, -2.0, 1.0])
    for _ in range(3):
        phys.step(a, 0.1)
    t_call = vw.uno.time_s
    phys.step(b, 0.1)  # returns when the window queued ahead - 1 before b's started
    t_back = vw.uno.time_s
    board_sleep(vw, 0.35)  # the host says nothing more: the windows run out
    pa = wheel_speeds_to_pulses(CALIBRATION, a)
    pb = wheel_speeds_to_pulses(CALIBRATION, b)
    rises = [(q.rise_cycle / F_CPU_HZ, q.width_us) for q in vw.uno.pulses(channel=0)]
    first_b = min(t for t, w in rises if t >= t_call - 0.5 and abs(w - pb[0]) <= 3)
    last_a = max(t for t, w in rises if t < first_b and abs(w - pa[0]) <= 3)
    first_stop = min(t for t, w in rises if t > first_b and abs(w - STOPS[0]) <= 3)
    # b took over from a at a window's end: within the windows queued ahead (and a frame) of
    # the call.
    assert first_b - t_call <= ahead * 0.1 + 0.02 + 0.02
    assert first_b - last_a <= 0.021
    # The step returned when the window (ahead - 1) before b's started (the host learns it by
    # STATUS polls every 10 ms; measured 12-23 ms at load 8), well within that window.
    assert -0.01 <= t_back - (first_b - (ahead - 1) * 0.1) <= 0.1
    # Without another command, b ran one window, then the board stopped every wheel: at most
    # the windows queued ahead after the host's last step returned.
    assert 0.08 <= first_stop - first_b <= 0.1 + 0.021
    assert first_stop - t_back <= ahead * 0.1 + 0.021
    assert not settled(vw).any()
    assert phys.restarts == 0 and phys.windows == 4
    assert phys.deep_windows == (3 if ahead == 2 else 0)
    phys.confirm_stop()


def late_host(vw: VirtualWorld, link: Link, ahead: int | str) -> RobotLinkPhysics:
    """16 windows of 0.2 s from a host that comes back 0.21 s of the board's clock after every
    fourth step returned: after the window it waited for had ended (late: a cycle over 0.12 s;
    an absence: over 0.4 s, so a loaded machine has 0.19 s to stretch it by)."""
    phys = RobotLinkPhysics(
        link,
        CALIBRATION,
        State(np.zeros(3), np.zeros(3)),
        WindowOptions(control_step_s=0.2, queue_ahead=ahead),
    )
    phys.begin()
    for k in range(16):
        phys.step(np.array([1.0, 1.0, 2.0, 2.0]), 0.2)
        if k % 4 == 3:
            board_sleep(vw, 0.21)  # the host computes (or its machine stalls) for too long
    phys.confirm_stop()
    return phys


def test_a_late_host_keeps_two_windows_queued_and_the_board_running(world) -> None:
    # A host late now and then (a loaded machine: it noticed a window begin 20-110 ms late
    # and queued the next 40-90 ms after) found the queue empty each time: the board stood
    # and the run restarted the queue (4-6 times in a closed-loop run beside two CPU hogs,
    # where at most 3-5 are allowed). One window queued ahead: the three late returns that
    # have a step after them each restart the queue. A loaded test machine stretches the
    # injected lateness (0.105 s of 0.1 s windows read 0.13-0.33 s) and adds late steps of its
    # own; a cycle over two windows is an absence, which no queue depth bridges: the counts
    # are judged against what the host's cycles were on the board's clock.
    vw, link = world(servos=NOMINAL)
    one = late_host(vw, link, 1)
    assert one.restarts >= 3 and one.deep_windows == 0
    assert one.late_steps + one.absences >= 3
    # "auto": the first late return restarts it; from then on every window is sent two deep
    # (for DEEP_WINDOWS) and the later late returns are absorbed: the board stood again only
    # after an absence.
    auto = late_host(vw, link, "auto")
    assert auto.restarts <= 1 + auto.absences
    assert auto.late_steps + auto.absences >= 3 and auto.windows == 16
    assert auto.first_late_window is not None
    assert auto.deep_windows >= auto.windows - auto.first_late_window - auto.restarts


def stopped_at_the_stop_pulses(vw: VirtualWorld, link: Link) -> None:
    st = link.status()
    assert st.state == p.State.IDLE and tuple(st.pulse_us) == STOPS
    assert not settled(vw).any()


def test_a_camera_that_stops_delivering_is_a_safe_stop_with_its_reason(
    world, scenario: Scenario
) -> None:
    # Every frame after 2 s of world time is lost (the plan runs from about 0.5 s to 4 s).
    vw, link = world(blackout=(2.0, 1e9))
    out = run_robot_closed_loop(scenario, link, CALIBRATION, vw.feed, truth=vw.truth)
    r = out.result
    assert r.status is RunStatus.FAILED
    assert "camera stopped delivering frames" in r.reason
    kinds = [e.kind for e in r.events]
    assert "camera-lost" in kinds and kinds[-1] == "stop"
    assert tuple(out.stop_status.pulse_us) == STOPS
    stopped_at_the_stop_pulses(vw, link)


def test_a_robot_tag_never_seen_is_a_clear_error_and_nothing_moves(
    world, scenario: Scenario
) -> None:
    vw, link = world(hide_robot=True)
    with pytest.raises(HardwareError) as err:
        run_robot_closed_loop(
            scenario, link, CALIBRATION, vw.feed, truth=vw.truth, camera_timeout_s=1.0
        )
    text = str(err.value)
    assert "did not see the robot" in text and "robot tag not seen" in text
    assert "the wheels were not moved" in text and "STOP confirmed" in text
    assert not vw.peak_speeds.any()
    stopped_at_the_stop_pulses(vw, link)


def test_a_board_reset_mid_run_stops_the_run_naming_it(world, scenario: Scenario) -> None:
    vw, link = world(faults=(("reset", 1.2),))
    out = run_robot_closed_loop(scenario, link, CALIBRATION, vw.feed, truth=vw.truth)
    r = out.result
    assert r.status is RunStatus.FAILED
    assert "the board reset" in r.reason and "external" in r.reason.lower()
    assert [e.kind for e in r.events][-1] == "stop"
    assert vw.peak_speeds.any()  # it had moved
    # The stop pulses were sent again (the board had forgotten them) and STOP confirmed.
    assert tuple(out.stop_status.pulse_us) == STOPS
    stopped_at_the_stop_pulses(vw, link)


def test_a_lost_queue_ack_does_not_run_the_window_twice(world) -> None:
    # The soak's line noise eats replies; the link re-sends a request whose reply is lost. A
    # re-sent QUEUE_SEGMENT that had reached the board queued the window again: the wheels ran
    # a window nobody planned (and the host's clock lost a window against the camera's).
    vw, link = world(servos=NOMINAL, keep_edges=True)
    lossy = LoseReply(link.port, p.MsgType.QUEUE_SEGMENT, nth=2)
    link.port = lossy
    phys = RobotLinkPhysics(link, CALIBRATION, State(np.zeros(3), np.zeros(3)))
    phys.begin()
    speeds = [np.full(4, w) for w in (1.0, 2.0, 3.0)]
    for w in speeds:
        phys.step(w, 0.1)
    board_sleep(vw, 0.35)  # the last window runs out, the board stops
    assert lossy.lost == 1 and lossy.sent == 3  # not re-sent: the board had it
    widths = [q.width_us for q in vw.uno.pulses(channel=0)]
    for w in speeds:
        want = wheel_speeds_to_pulses(CALIBRATION, w)[0]
        frames = sum(abs(x - want) <= 3 for x in widths)
        assert frames == 5, (w[0], want, frames)  # 0.1 s of 20 ms frames, once
    phys.confirm_stop()
