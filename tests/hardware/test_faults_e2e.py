"""Bench faults against the real firmware in libsimavr behind a pty: resets, a narrow stop-pulse
band, a second program on the port.

The board is reset 1 s into plans/carry-and-turn.json by the bridge's fault injection (counted
from the START the host sends); the host must notice within 100 ms of the board's time, name the
reset and its cause,
say how many segments had started, re-send the stop pulses and confirm STOP.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from board_timing import ack_start_cycle
from synthetic_servos import synthetic_measurements

from mobipulator.errors import HardwareError, InvalidValueError
from mobipulator.hardware import firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import Calibration
from mobipulator.hardware.calibration_fit import fit_calibration
from mobipulator.hardware.driver import (
    RunSettings,
    check_stop_pulses,
    plan_to_wire_segments,
    run_plan,
    store_stop_pulses,
)
from mobipulator.hardware.link import (
    BoardResetError,
    Link,
    LinkSettings,
    open_serial_port,
)
from mobipulator.hardware.port_filter import dropping
from mobipulator.hardware.simavr import F_CPU_HZ, PtyBridge, SimulatedUno
from mobipulator.schedule import load_plan

REPO = Path(__file__).resolve().parents[2]
PLAN = REPO / "plans" / "carry-and-turn.json"
DETECT_S = 0.100


@pytest.fixture(scope="module")
def calibration() -> Calibration:
    return fit_calibration(synthetic_measurements(np.random.default_rng(0))).calibration


@pytest.fixture
def bench(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> Iterator[tuple[SimulatedUno, PtyBridge]]:
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    bridge = PtyBridge(uno)
    bridge.start()
    try:
        yield uno, bridge
    finally:
        bridge.stop()
        uno.close()
    assert bridge.error is None


@pytest.mark.parametrize(
    ("fault", "lose_ready", "cause", "evidence"),
    [
        ("reset", False, "external reset (DTR or button)", "a READY banner"),
        ("brownout", True, "brown-out", "board time going back"),
    ],
)
def test_a_reset_during_a_run_is_noticed_and_the_robot_stopped(
    bench, calibration, fault: str, lose_ready: bool, cause: str, evidence: str
) -> None:
    uno, bridge = bench
    plan = load_plan(PLAN)
    wire = plan_to_wire_segments(plan, calibration)
    bridge.schedule_fault(fault, 1.0)
    port = open_serial_port(bridge.port)
    link = Link(
        dropping(port, p.MsgType.READY) if lose_ready else port,
        settings=LinkSettings(ready_timeout_s=0.5 if lose_ready else 2.0, reply_timeout_s=0.15),
    )
    link.connect()
    # The simulated board's clock when the host notices: the latency the robot experiences (on a
    # loaded machine the host and the simulation, threads of one process, are held up together).
    noticed_sim_s: list[float] = []
    note_reset = link._note_reset

    def note(evidence: str, cause: int | None) -> None:
        noticed_sim_s.append(uno.time_s)
        note_reset(evidence, cause)

    link._note_reset = note  # type: ignore[method-assign]
    with pytest.raises(HardwareError) as info:
        run_plan(link, plan, calibration)
    message = str(info.value)
    link.close()
    assert len(bridge.faults_fired) == 1
    fired = bridge.faults_fired[0]
    assert f"the board reset ({cause}; seen as {evidence}" in message
    assert f"of {len(wire)} segments had started" in message
    assert message.endswith("stop pulses re-sent, STOP confirmed")
    # Segment 0 (2 s) was running 1 s in: one segment had started.
    assert f": 1 of {len(wire)} segments" in message
    # READY: read at once (during a request, or at the next 30 ms status poll). Without it the
    # board time shows the reset in the next reply; a request in flight at the reset is lost
    # with the reset and re-sent after the reply timeout (0.15 s here), so that path is bounded by
    # the reply timeout, not by 100 ms.
    bound = DETECT_S if not lose_ready else 0.15 + RunSettings().status_interval_s + 0.05
    assert len(link.resets) == 1
    assert noticed_sim_s[0] - fired.sim_time_s <= bound, (noticed_sim_s, fired)
    # After the reset: no pulse (blank EEPROM) until the host re-sent the stop pulses, then only
    # the calibration's stop pulses.
    reset_cycle = round(fired.sim_time_s * F_CPU_HZ)
    after = uno.pulses(since_cycle=reset_cycle)
    assert after, "no pulse after the stop pulses were re-sent"
    stops = calibration.stop_pulses_us
    assert all(abs(q.width_us - stops[q.channel]) <= 1.0 for q in after)
    set_stop = ack_start_cycle(uno, p.MsgType.SET_STOP_PULSES, reset_cycle)
    assert min(q.rise_cycle for q in after) > set_stop
    # The host saw the reset cause when READY arrived; a lost READY leaves it unknown.
    readies = [
        m.message for c, m in uno.messages if c > reset_cycle and isinstance(m.message, p.Ready)
    ]
    assert [r.reset_cause for r in readies] == [0x02 if fault == "reset" else 0x04]


def test_stop_pulses_stored_in_the_eeprom_hold_the_wheels_after_a_reset(bench, calibration) -> None:
    uno, bridge = bench
    port = open_serial_port(bridge.port)
    link = Link(port, settings=LinkSettings(ready_timeout_s=2.0, reply_timeout_s=0.15))
    link.connect()
    stops = [int(x) for x in calibration.stop_pulses_us]
    st = store_stop_pulses(link, stops)
    assert st.stops_from_eeprom and tuple(st.pulse_us) == tuple(stops)
    # Out of the band: refused before anything is sent, host side, naming the wheel.
    with pytest.raises(InvalidValueError, match=r"wheel\.3\.stop_pulse_us = 1750"):
        store_stop_pulses(link, [1500, 1500, 1750, 1500])
    link.close()
    time.sleep(0.05)  # the bridge notices a close within a step or two
    port = open_serial_port(bridge.port)  # opening resets the simulated Uno (DTR)
    link = Link(port, settings=LinkSettings(ready_timeout_s=2.0, reply_timeout_s=0.15))
    link.connect()
    ready_cycle = max(c for c, m in uno.messages if isinstance(m.message, p.Ready))
    st = link.status()
    link.close()
    assert st.stops_from_eeprom and tuple(st.pulse_us) == tuple(stops)
    after = uno.pulses(since_cycle=ready_cycle)
    assert after and all(abs(q.width_us - stops[q.channel]) <= 1.0 for q in after)


def test_stop_pulses_outside_the_band_are_refused_on_the_host(calibration) -> None:
    assert check_stop_pulses([1300, 1700, 1500, 1500]) == (1300, 1700, 1500, 1500)
    with pytest.raises(InvalidValueError) as info:
        check_stop_pulses([1500, 1299, 1500, 1500])
    assert info.value.field == "wheel.2.stop_pulse_us" and "1300..1700 us" in str(info.value)
    # A wider host band is narrowed by the board's.
    hello = p.HelloReply(2, 2, 0, 0, 4, 16, 32, 1, 0, 1400, 1600)
    with pytest.raises(InvalidValueError, match=r"narrowed by the board.s 1400\.\.1600"):
        check_stop_pulses([1500, 1500, 1500, 1650], (1200, 1800), hello)
    assert check_stop_pulses([1250, 1500, 1500, 1500], (1200, 1800)) == (1250, 1500, 1500, 1500)
    for band in [(1700, 1300), (400, 1500), (1300.5, 1700)]:
        with pytest.raises(InvalidValueError, match="stop_band_us"):
            RunSettings(stop_band_us=band)  # type: ignore[arg-type]


def test_a_second_program_on_the_port_is_refused_and_named(bench) -> None:
    _uno, bridge = bench
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import serial, sys, time\n"
            f"s = serial.Serial({bridge.port!r}, 115200, exclusive=True)\n"
            "print('open', flush=True)\ntime.sleep(30)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "open"
        t = time.monotonic()
        with pytest.raises(HardwareError) as info:
            open_serial_port(bridge.port)
        assert time.monotonic() - t < 5.0  # refused, not waited for (the holder sleeps 30 s)
        assert f"serial port {bridge.port!r} is in use by pid {holder.pid}" in str(info.value)
        assert "import serial" in str(info.value)
    finally:
        holder.kill()
        holder.wait()
    open_serial_port(bridge.port).close()  # free again


def test_the_reset_detection_benchmark_runs(build_dir, firmware_build, simulator_library, capsys):
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import reset_detection
    finally:
        sys.path.pop(0)
    assert reset_detection.main(["--resets", "1", "--build-dir", str(build_dir)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"\| READY \| reset \| 1 \| [\d.]+ ms \| [\d.]+ ms \| 1/1 \|", out), out
    assert re.search(r"\| board time \| brownout \| 1 \| [\d.]+ ms \| [\d.]+ ms \| 1/1 \|", out)


class ScriptedBoard:
    """A fake port that answers each request with the next scripted reply (tag echoed)."""

    def __init__(self, replies: list[p.Message]) -> None:
        self.replies = list(replies)
        self.out = bytearray()
        self.requests = 0

    def write(self, data: bytes) -> int:
        frames, _ = p.FrameDecoder().feed_bytes(data)
        for frame in frames:
            self.requests += 1
            if self.replies:
                self.out += p.encode_message(self.replies.pop(0), frame.tag)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        data, self.out = bytes(self.out[:size]), self.out[size:]
        if not data:
            time.sleep(0.001)
        return data

    def close(self) -> None:
        pass


def _status(time_ms: int) -> p.Status:
    return p.Status(0, 0, 0, 16, p.NO_SEQ, time_ms, (1500,) * 4, 1, 0, 0, 250)


@pytest.mark.parametrize(
    ("late", "evidence"),
    [
        (p.HelloReply(2, 2, 0, 0, 4, 16, 32, 0x04, 12), "board time going back from 5000 to 12 ms"),
        (_status(40), "board time going back from 5000 to 40 ms"),
    ],
)
def test_a_hello_reply_or_status_of_a_new_boot_ends_the_request(late, evidence) -> None:
    hello = p.HelloReply(2, 2, 0, 0, 4, 16, 32, 0x02, 4000)
    board = ScriptedBoard([hello, _status(5000), late])
    link = Link(board, settings=LinkSettings(ready_timeout_s=0.01, reply_timeout_s=0.05))
    link.connect()
    assert link.status().time_ms == 5000 and link.resets == []
    sent = board.requests
    with pytest.raises(BoardResetError) as info:
        link.request(p.Hello() if isinstance(late, p.HelloReply) else p.StatusRequest())
    assert board.requests == sent + 1  # at once, no retry
    assert info.value.reset.evidence == evidence
    cause = "brown-out" if isinstance(late, p.HelloReply) else "cause not reported yet"
    assert str(info.value).startswith(f"the board reset ({cause}; seen as {evidence})")
