"""End to end: the host driver runs plans against the real firmware in libsimavr through a pty.

The pulse trains the simulated Uno outputs are compared with the plan: each segment's four widths
must be the calibration's pulses for its wheel speeds (within the firmware's 3 us under traffic)
and each segment must begin within one 20 ms servo frame after its commanded time.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from board_timing import ack_start_cycle
from synthetic_servos import synthetic_measurements

from mobipulator.errors import HardwareError, PlanFormatError
from mobipulator.hardware import firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.board_clock import board_sleep
from mobipulator.hardware.calibration import (
    Calibration,
    nominal_calibration,
    pulses_to_wheel_speeds,
    wheel_speeds_to_pulses,
)
from mobipulator.hardware.calibration_fit import fit_calibration
from mobipulator.hardware.driver import RunProgress, plan_to_wire_segments, run_plan
from mobipulator.hardware.link import FrameLog, Link, LinkSettings, open_serial_port
from mobipulator.hardware.port_filter import FilteredPort
from mobipulator.hardware.simavr import F_CPU_HZ, PtyBridge, SimulatedUno
from mobipulator.schedule import Plan, load_plan

FRAME_S = 0.020
WIDTH_TOL_US = 3.0  # the firmware's guarantee while frames stream in (docs/PROTOCOL.md)
WATCHDOG_S = 0.250


def write_plan(path: Path, segments: list[tuple[list[float], float, str]]) -> Plan:
    data = {
        "format": "mobipulator-plan",
        "version": 1,
        "robot": {"half_length": 0.06, "half_width": 0.045, "wheel_radius": 0.0127},
        "segments": [{"wheel_speeds": w, "duration": d, "label": lab} for w, d, lab in segments],
    }
    path.write_text(json.dumps(data))
    return load_plan(path)


@pytest.fixture(scope="module")
def calibration() -> Calibration:
    # Four different servos (stop pulses 1487..1513 us, right side mirrored).
    return fit_calibration(synthetic_measurements(np.random.default_rng(0))).calibration


@pytest.fixture
def rig(
    firmware_build: firmware.BuildResult, simulator_library: Path, tmp_path: Path
) -> Iterator[tuple[SimulatedUno, PtyBridge, Link, Path]]:
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    bridge = PtyBridge(uno)
    bridge.start()
    log_path = tmp_path / "run.jsonl"
    log = FrameLog.open(log_path)
    port = open_serial_port(bridge.port)
    link = Link(port, settings=LinkSettings(ready_timeout_s=2.0, reply_timeout_s=0.5), log=log)
    try:
        yield uno, bridge, link, log_path
    finally:
        link.close()
        log.close()
        bridge.stop()
        uno.close()
    assert bridge.error is None


def frames(uno: SimulatedUno) -> list[tuple[float, tuple[float, float, float, float]]]:
    """Servo frames as (start time s, four widths us); a frame starts at a channel-0 rise."""
    per_channel = [uno.pulses(channel=c) for c in range(4)]
    out = []
    for first in per_channel[0]:
        widths = [first.width_us]
        for c in range(1, 4):
            nxt = [
                q
                for q in per_channel[c]
                if first.rise_cycle <= q.rise_cycle < first.rise_cycle + FRAME_S * F_CPU_HZ
            ]
            if not nxt:
                break
            widths.append(nxt[0].width_us)
        if len(widths) == 4:
            out.append((first.rise_s, tuple(widths)))
    return out  # type: ignore[return-value]


def matches(widths: tuple[float, ...], pulses: np.ndarray) -> bool:
    return bool(np.all(np.abs(np.asarray(widths) - pulses) <= WIDTH_TOL_US))


def log_records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_plan_runs_and_the_pulse_trains_match_it(
    rig, calibration: Calibration, tmp_path: Path
) -> None:
    uno, _bridge, link, log_path = rig
    plan = write_plan(
        tmp_path / "plan.json",
        [
            ([1.0, 1.0, 2.0, 2.0], 0.30, "carry"),
            ([-1.5, 0.5, 0.0, 3.0], 0.25, "turn"),
            ([0.0, 0.0, 0.0, 0.0], 0.123, "pause"),
            ([3.5, -3.5, -2.0, 2.0], 0.41, "spin"),
            ([0.3, 0.3, 0.3, 0.3], 0.06, "slide"),
        ],
    )
    expected = wheel_speeds_to_pulses(calibration, plan.wheel_speed_array())
    progress: list[RunProgress] = []
    link.connect()
    result = run_plan(link, plan, calibration, progress=progress.append)
    time.sleep(0.1)
    assert result.status == "completed"
    assert result.started == result.wire_segments == 5
    stops = calibration.stop_pulses_us
    assert tuple(result.final_status.pulse_us) == tuple(stops)

    observed = frames(uno)
    # The first frame of the plan: the first with segment 0's widths.
    t0 = next(t for t, w in observed if matches(w, expected[0]))
    bounds = np.concatenate([[0.0], np.cumsum(plan.durations())])
    for k in range(len(plan.segments)):
        start, end = t0 + bounds[k], t0 + bounds[k + 1]
        # Segment k begins at the first frame start at or after its commanded time.
        inside = [(t, w) for t, w in observed if start - 1e-6 <= t < end - 1e-6]
        assert inside, f"no frame in segment {k}"
        assert inside[0][0] - start < FRAME_S
        for t, w in inside:
            assert matches(w, expected[k]), (k, t - t0, w, expected[k])
        # Through the calibration the widths are the plan's wheel speeds: each within a
        # microsecond of a width that gives them (half a microsecond of integer pulse widths,
        # half of the measured pulse jitter; 0.05-0.06 rad/s where the speed curve is steepest).
        width = np.asarray(inside[0][1])
        ends = [pulses_to_wheel_speeds(calibration, width + d) for d in (-1.0, 1.0)]
        low, high = np.minimum(*ends), np.maximum(*ends)
        want = np.asarray(plan.segments[k].wheel_speeds)
        assert np.all((low <= want + 1e-9) & (want <= high + 1e-9)), (k, width, want, low, high)
    after = [w for t, w in observed if t >= t0 + bounds[-1]]
    assert after and all(matches(w, stops) for w in after)
    # Between the reset on open (the last READY) and the plan: no pulse at all until the host set
    # the stop pulses (a blank EEPROM), then the calibration's stop pulses.
    ready_cycle = max(c for c, m in uno.messages if isinstance(m.message, p.Ready))
    first_pulse = min(q.rise_cycle for q in uno.pulses(since_cycle=ready_cycle))
    set_stop = ack_start_cycle(uno, p.MsgType.SET_STOP_PULSES, ready_cycle)
    assert set_stop < first_pulse < set_stop + FRAME_S * F_CPU_HZ
    before = [w for t, w in observed if ready_cycle / F_CPU_HZ < t < t0]
    assert before and all(matches(w, stops) for w in before)

    assert progress[-1].fraction == 1.0
    assert [pr.segment for pr in progress] == sorted(pr.segment for pr in progress)

    # The log holds every frame: each tx frame decodes to what the line says, the board counted
    # exactly as many good frames as were logged, and every reply the board sent is logged.
    records = log_records(log_path)
    tx = [r for r in records if r["dir"] == "tx" and "type" in r]
    for r in tx:
        frame = p.decode_frame_body(bytes.fromhex(r["raw"])[:-1])
        assert (p.MsgType(frame.type).name, frame.tag) == (r["type"], r["tag"])
    assert len(tx) == result.final_status.frames_ok
    rx = [(r["type"], r["tag"]) for r in records if r["dir"] == "rx" and "type" in r]
    sent = [(m.message.TYPE.name, m.tag) for _, m in uno.messages]
    assert rx == sent[len(sent) - len(rx) :]
    assert rx[0] == ("READY", 0)
    assert [r["dt"] for r in records] == sorted(r["dt"] for r in records)
    queued = [r["fields"] for r in tx if r["type"] == "QUEUE_SEGMENT"]
    assert [q["duration_ms"] for q in queued] == [300, 250, 123, 410, 60]
    assert [tuple(q["pulse_us"]) for q in queued] == [tuple(e) for e in expected]


def test_pulling_the_link_mid_plan_leaves_the_servos_stopped(rig, calibration, tmp_path) -> None:
    uno, bridge, link, _log_path = rig
    plan = write_plan(tmp_path / "plan.json", [([2.0, 2.0, 2.0, 2.0], 1.0, "a")] * 3)
    link.connect()
    cut: list[float] = []

    def pull(pr: RunProgress) -> None:
        if pr.elapsed_s > 0.4 and not cut:
            bridge.cut_link()
            cut.append(uno.time_s)

    with pytest.raises(HardwareError, match="STOP could not be confirmed"):
        run_plan(link, plan, calibration, progress=pull)
    time.sleep(0.3)
    last_rx_s = uno.last_input_cycle / F_CPU_HZ
    assert cut and last_rx_s <= cut[0] + 0.01
    stops = calibration.stop_pulses_us
    observed = frames(uno)
    moving = [t for t, w in observed if not matches(w, stops)]
    assert moving, "the plan never started"
    # Watchdog: no moving frame later than 250 ms + one frame after the last byte received,
    # and the servos stay stopped after it (for the rest of the simulated time).
    assert moving[-1] <= last_rx_s + WATCHDOG_S + FRAME_S
    tail = [w for t, w in observed if t > last_rx_s + WATCHDOG_S + FRAME_S]
    assert len(tail) >= 10 and all(matches(w, stops) for w in tail)
    events = [m.message for _, m in uno.messages if isinstance(m.message, p.Event)]
    assert any(e.event == p.EventCode.WATCHDOG_STOP for e in events)


def test_ctrl_c_sends_stop_and_confirms_it(rig, calibration, tmp_path) -> None:
    uno, _bridge, link, log_path = rig
    plan = write_plan(tmp_path / "plan.json", [([2.5, -2.5, 1.0, 1.0], 0.5, "a")] * 4)
    link.connect()

    def interrupt(pr: RunProgress) -> None:
        if pr.elapsed_s > 0.6:
            raise KeyboardInterrupt

    result = run_plan(link, plan, calibration, progress=interrupt)
    assert result.status == "interrupted"
    stops = calibration.stop_pulses_us
    assert result.final_status.state == p.State.IDLE
    assert tuple(result.final_status.pulse_us) == tuple(stops)
    records = log_records(log_path)
    names = [(r["dir"], r.get("type")) for r in records if "type" in r]
    i_stop = max(i for i, n in enumerate(names) if n == ("tx", "STOP"))
    assert ("rx", "ACK") in names[i_stop:]
    last_status = [r for r in records[i_stop:] if r.get("type") == "STATUS_REPLY"][-1]
    assert tuple(last_status["fields"]["pulse_us"]) == tuple(stops)
    time.sleep(0.1)
    observed = frames(uno)
    expected = wheel_speeds_to_pulses(calibration, plan.wheel_speed_array()[0])
    running = [t for t, w in observed if matches(w, expected)]
    # Stopped in the second segment (about 0.6 s in), long before the plan's 2 s.
    assert 0.55 < running[-1] - running[0] < 1.0
    assert all(matches(w, stops) for t, w in observed if t > running[-1])


class FlakyPort(FilteredPort):
    """A pyserial port that damages chosen frames: corrupts the n-th QUEUE_SEGMENT written and
    swallows the ACK of the m-th QUEUE_SEGMENT read (so the host must not queue it twice)."""

    def __init__(self, port, corrupt_queue_write: int, drop_queue_ack: int) -> None:
        super().__init__(port, drop_rx=self._drop, on_tx=self._corrupt)
        self.corrupt_n = corrupt_queue_write
        self.drop_m = drop_queue_ack
        self.writes = 0
        self.acks = 0
        self.dropped = 0
        self.corrupted = 0

    def _corrupt(self, frame: p.Frame | None, data: bytes) -> bytes:
        if frame is not None and frame.type == p.MsgType.QUEUE_SEGMENT:
            self.writes += 1
            if self.writes == self.corrupt_n:
                self.corrupted += 1
                return bytes([data[0], data[1] ^ 0x40]) + data[2:]
        return data

    def _drop(self, frame: p.Frame | None, data: bytes) -> bool:
        if frame is not None and frame.type == p.MsgType.ACK and frame.payload[0] == 0x03:
            self.acks += 1
            if self.acks == self.drop_m:
                self.dropped += 1
                return True
        return False


def test_retries_after_a_damaged_frame_and_a_lost_ack_queue_each_segment_once(
    firmware_build, simulator_library, calibration, tmp_path
) -> None:
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    plan = write_plan(
        tmp_path / "plan.json", [([0.5 * k, -0.5 * k, 1.0, -1.0], 0.1, f"s{k}") for k in range(6)]
    )
    with PtyBridge(uno) as bridge:
        flaky = FlakyPort(open_serial_port(bridge.port), corrupt_queue_write=2, drop_queue_ack=4)
        log = FrameLog.open(tmp_path / "log.jsonl")
        link = Link(flaky, settings=LinkSettings(ready_timeout_s=2.0, reply_timeout_s=0.5), log=log)
        link.connect()
        result = run_plan(link, plan, calibration)
        link.close()
        log.close()
    uno.close()
    assert flaky.corrupted == 1 and flaky.dropped == 1
    assert result.status == "completed" and result.started == 6
    records = log_records(tmp_path / "log.jsonl")
    queued = [r["fields"]["seq"] for r in records if r.get("type") == "QUEUE_SEGMENT"]
    # Segment 1 was sent twice (its first copy damaged); segment 3's ACK was lost, and the host
    # checked STATUS instead of sending it again.
    assert queued == [0, 1, 1, 2, 3, 4, 5]
    assert any("had reached the board" in r.get("text", "") for r in records)
    nacks = [r for r in records if r.get("type") == "NACK"]
    assert [n["fields"]["error"] for n in nacks] == [p.ErrorCode.BAD_CRC]
    expected = wheel_speeds_to_pulses(calibration, plan.wheel_speed_array())
    observed = frames(uno)
    t0 = next(t for t, w in observed if matches(w, expected[0]))
    for k in range(6):
        inside = [w for t, w in observed if t0 + 0.1 * k <= t < t0 + 0.1 * (k + 1) - 1e-6]
        assert inside and all(matches(w, expected[k]) for w in inside)
    assert all(matches(w, calibration.stop_pulses_us) for t, w in observed if t >= t0 + 0.6)


def test_a_plan_beyond_the_calibration_is_refused_before_anything_is_sent(tmp_path) -> None:
    plan = write_plan(
        tmp_path / "plan.json",
        [([1.0, 1.0, 1.0, 1.0], 1.0, "ok"), ([1.0, -5.0, 1.0, 1.0], 1.0, "fast")],
    )
    with pytest.raises(PlanFormatError) as info:
        plan_to_wire_segments(plan, nominal_calibration())
    assert info.value.field == "segments[1].wheel_speeds[1] (wheel 2)"
    assert info.value.value == -5.0


def test_durations_round_on_cumulative_time_and_long_segments_split(tmp_path) -> None:
    plan = write_plan(
        tmp_path / "plan.json",
        [([0.0] * 4, 0.0004, "a")] * 5 + [([1.0] * 4, 601.0, "long"), ([0.0] * 4, 0.0, "empty")],
    )
    wire = plan_to_wire_segments(plan, nominal_calibration())
    # 0.4 ms each: boundaries 0, 0.4, 0.8, 1.2, 1.6, 2.0 ms round to 0, 0, 1, 1, 2, 2: segments
    # 1 and 3 get 1 ms each, the others none.
    assert [(w.index, w.duration_ms) for w in wire] == [(1, 1), (3, 1), (5, 600_000), (5, 1_000)]
    assert sum(w.duration_ms for w in wire) == round(1000 * plan.duration)
    assert [w.start_ms for w in wire] == [0, 1, 2, 600_002]


def test_a_silent_port_gives_a_clear_error_within_the_timeouts() -> None:
    class Silent:
        def read(self, size: int = 1) -> bytes:
            time.sleep(0.005)
            return b""

        def write(self, data: bytes) -> int:
            return len(data)

        def close(self) -> None:
            pass

    link = Link(
        Silent(), settings=LinkSettings(ready_timeout_s=0.2, reply_timeout_s=0.05, attempts=3)
    )
    t = time.monotonic()
    with pytest.raises(HardwareError, match="no READY banner") as info:
        link.connect()
    assert time.monotonic() - t < 5.0  # bounded: 3 attempts of 0.2 s, not a hang
    assert "firmware flash" in str(info.value)


def test_the_keepalive_holds_off_the_watchdog_while_nothing_else_is_sent(rig) -> None:
    uno, _bridge, link, _log_path = rig
    link.connect()
    link.ack(p.SetStopPulses((1500, 1500, 1500, 1500)))
    pulses = (1600, 1400, 1550, 1450)
    with link.keepalive(0.08) as check:
        link.ack(p.SetPulses(pulses))
        board_sleep(uno, 0.8)  # a person watching the wheel: over three watchdog periods
        check()
        st = link.status()
    assert tuple(st.pulse_us) == pulses and not st.watchdog_tripped
    board_sleep(uno, 0.45)  # no more heartbeats: the watchdog stops the servo
    assert not threading.current_thread().daemon
    st = link.status()
    assert st.watchdog_tripped and tuple(st.pulse_us) == (1500,) * 4


def test_robot_commands_against_the_simulated_uno(
    firmware_build, simulator_library, calibration, tmp_path, capsys
) -> None:
    from mobipulator.cli import main
    from mobipulator.hardware.calibration import save_calibration

    cal_path = tmp_path / "servos.toml"
    save_calibration(calibration, cal_path)
    plan_path = tmp_path / "plan.json"
    write_plan(plan_path, [([1.0, 1.0, 1.0, 1.0], 0.2, "a"), ([-1.0, 1.0, 0.0, 0.0], 0.2, "b")])
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    with PtyBridge(uno) as bridge:
        log = tmp_path / "run.jsonl"
        argv = ["robot", "run", str(plan_path), "--port", bridge.port]
        assert main([*argv, "--calibration", str(cal_path), "--log", str(log)]) == 0
        out, err = capsys.readouterr()
        assert "completed: 2 of 2 segments run" in out
        assert "100%" in err and "firmware 2.0.0" in err
        assert any(r.get("type") == "QUEUE_SEGMENT" for r in log_records(log))
        assert main(["robot", "status", "--port", bridge.port]) == 0
        out, _ = capsys.readouterr()
        assert "protocol 2, firmware 2.0.0" in out and "state: idle" in out
        assert main(["robot", "stop", "--port", bridge.port, "--calibration", str(cal_path)]) == 0
        out, _ = capsys.readouterr()
        stops = ", ".join(str(x) for x in calibration.stop_pulses_us)
        assert f"stopped: every servo at its stop pulse ({stops} us)" in out
        # A plan faster than the servos: refused (exit 2) before the port is opened.
        write_plan(plan_path, [([9.0, 1.0, 1.0, 1.0], 0.2, "too fast")])
        opens = bridge.opens
        assert main([*argv, "--calibration", str(cal_path)]) == 2
        assert "segments[0].wheel_speeds[0] (wheel 1)" in capsys.readouterr().err
        assert bridge.opens == opens
    uno.close()
