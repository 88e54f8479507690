"""The firmware binary in the AVR simulator: each test measures pulse trains in simulated time.

Clock: 16 MHz, so 16 cycles a microsecond; a servo frame is 20 ms = 320,000 cycles.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from mobipulator.hardware import protocol as p
from mobipulator.hardware.simavr import (
    BYTE_TIME_S,
    F_CPU_HZ,
    RESET_BROWN_OUT,
    RESET_EXTERNAL,
    RESET_POWER_ON,
    SimulatedUno,
)

FRAME_CYCLES = 320_000
CYCLES_PER_US = 16
STOP = (1500, 1500, 1500, 1500)


def frames(
    uno: SimulatedUno, since: int, until: int | None = None
) -> list[tuple[int, tuple[float, ...]]]:
    """Complete servo frames as (start cycle, four widths in us), channel 0 rising starts one."""
    out: list[tuple[int, tuple[float, ...]]] = []
    by_channel = [uno.pulses(ch, since) for ch in range(4)]
    for k, first in enumerate(by_channel[0]):
        if until is not None and first.rise_cycle >= until:
            break
        widths = [first.width_us]
        for ch in range(1, 4):
            match = [
                q for q in by_channel[ch] if 0 <= q.rise_cycle - first.rise_cycle < FRAME_CYCLES
            ]
            if not match:
                break
            widths.append(match[0].width_us)
        if len(widths) == 4:
            out.append((first.rise_cycle, tuple(widths)))
        del k
    return out


def width_errors(uno: SimulatedUno, since: int, command: tuple[int, ...]) -> np.ndarray:
    fs = frames(uno, since)
    assert fs, "no complete servo frame recorded"
    return np.array([w for _, w in fs]) - np.array(command)


def status(uno: SimulatedUno, tag: int = 200) -> p.Status:
    reply = uno.request(p.StatusRequest(), tag)
    assert isinstance(reply, p.Status)
    return reply


def test_boot_banner_versions_and_no_pulse_until_stop_pulses_are_set(
    fresh_uno: SimulatedUno,
) -> None:
    uno = fresh_uno
    ready = [m.message for _, m in uno.messages]
    assert len(ready) == 1 and isinstance(ready[0], p.Ready)
    assert ready[0].protocol_version == p.PROTOCOL_VERSION
    assert ready[0].reset_cause == RESET_POWER_ON
    hello = uno.request(p.Hello(), 1)
    assert isinstance(hello, p.HelloReply)
    assert (hello.channels, hello.queue_capacity, hello.max_payload) == (4, 16, p.MAX_PAYLOAD)
    assert hello.firmware_version == "2.0.0"
    assert (hello.stop_min_us, hello.stop_max_us) == (p.STOP_MIN_US, p.STOP_MAX_US)
    assert abs(hello.time_ms / 1000 - uno.time_s) < 0.005
    # A blank EEPROM: no pulse at all, whatever the host asks, until it sets stop pulses.
    s = status(uno)
    assert s.outputs_off and not s.watchdog_armed and s.pulse_us == (0, 0, 0, 0)
    nack = uno.request(p.SetPulses((1600, 1600, 1600, 1600)), 2)
    assert isinstance(nack, p.Nack) and nack.error_code is p.ErrorCode.BAD_STATE
    uno.request(p.QueueSegment(0, 500, (1600, 1600, 1600, 1600)), 3)
    nack = uno.request(p.Start(), 4)
    assert isinstance(nack, p.Nack) and nack.error_code is p.ErrorCode.BAD_STATE
    uno.request(p.Clear(), 5)
    uno.run_for(0.1)
    assert uno.edges == [] and uno.levels() == (0, 0, 0, 0)
    stops = (1480, 1520, 1495, 1510)
    assert isinstance(uno.request(p.SetStopPulses(stops), 6), p.Ack)
    since = uno.cycle
    uno.run_for(0.06)
    # The first pulses are the stop pulses; nothing moves, so the watchdog has nothing to cover.
    errors = width_errors(uno, since, stops)
    assert len(errors) >= 2 and np.abs(errors).max() <= 1.0
    s = status(uno)
    assert (s.state, s.pulse_us, s.watchdog_ms, s.seq) == (p.State.IDLE, stops, 250, p.NO_SEQ)
    assert not s.outputs_off and not s.watchdog_armed and not s.stops_from_eeprom


def test_stop_pulses_outside_the_band_are_refused(uno: SimulatedUno) -> None:
    for channel, bad in ((0, p.STOP_MIN_US - 1), (3, p.STOP_MAX_US + 1), (1, 2500)):
        pulses = [1500, 1500, 1500, 1500]
        pulses[channel] = bad
        for tag, msg in (
            (10, p.SetStopPulses(tuple(pulses))),
            (11, p.StoreStopPulses(tuple(pulses))),
        ):
            nack = uno.request(msg, tag)
            assert nack == p.Nack(msg.TYPE, p.ErrorCode.BAD_VALUE, channel)
    edge = (p.STOP_MIN_US, p.STOP_MAX_US, 1500, 1500)
    assert isinstance(uno.request(p.SetStopPulses(edge), 12), p.Ack)
    assert uno.eeprom(0, 12) == b"\xff" * 12  # a refused STORE wrote nothing


def test_the_watchdog_covers_every_output_off_its_stop_pulse(uno: SimulatedUno) -> None:
    # New stop pulses while a wheel is driven: the output stays where it was, and the watchdog
    # still stops it (at the new stop pulses).
    command = (1600, 1500, 1500, 1500)
    new_stops = (1510, 1490, 1505, 1495)
    assert isinstance(uno.request(p.SetPulses(command), 1), p.Ack)
    assert isinstance(uno.request(p.SetStopPulses(new_stops), 2), p.Ack)
    uno.run_for(0.021)
    s = status(uno, 3)
    assert s.watchdog_armed and s.pulse_us == command
    _silence_until_stop(uno, command, 250, new_stops)
    s = status(uno, 4)
    assert s.watchdog_tripped and not s.watchdog_armed and s.pulse_us == new_stops
    # SET_PULSES at exactly the stop pulses moves nothing: not armed, no trip however long.
    events_before = sum(isinstance(m.message, p.Event) for _, m in uno.messages)
    assert isinstance(uno.request(p.SetPulses(new_stops), 5), p.Ack)
    uno.run_for(0.6)
    s = status(uno, 6)
    assert not s.watchdog_armed and s.pulse_us == new_stops
    assert sum(isinstance(m.message, p.Event) for _, m in uno.messages) == events_before


def test_stored_stop_pulses_survive_a_reset_and_a_bad_record_is_ignored(
    uno: SimulatedUno,
) -> None:
    stops = (1487, 1513, 1500, 1495)
    assert isinstance(uno.request(p.StoreStopPulses(stops), 1), p.Ack)
    record = uno.eeprom(0, 12)
    assert record[:2] == bytes([0x4D, 1])
    assert struct.unpack("<4H", record[2:10]) == stops
    assert struct.unpack("<H", record[10:12])[0] == p.crc16_ccitt_false(record[:10])
    assert status(uno).stops_from_eeprom
    for cause in (RESET_BROWN_OUT, RESET_EXTERNAL):
        uno.reset(cause)
        reset_cycle = uno.cycle
        ready = uno.run_until_message(lambda r: isinstance(r.message, p.Ready), 0.05)
        assert isinstance(ready.message, p.Ready) and ready.message.reset_cause == cause
        uno.run_for(0.05)
        # From the first frame after the reset: the stored stop pulses.
        errors = width_errors(uno, reset_cycle, stops)
        assert len(errors) >= 2 and np.abs(errors).max() <= 1.0
        s = status(uno, 2)
        assert s.stops_from_eeprom and not s.outputs_off and s.pulse_us == stops
    # One flipped bit (CRC fails), or a stored value outside the band: no pulses after a reset.
    for damaged in (
        record[:3] + bytes([record[3] ^ 0x01]) + record[4:],
        _record((1200, 1500, 1500, 1500)),
    ):
        uno.write_eeprom(damaged)
        uno.reset()
        reset_cycle = uno.cycle
        uno.run_for(0.08)
        assert uno.pulses(since_cycle=reset_cycle) == []
        s = status(uno, 3)
        assert s.outputs_off and not s.stops_from_eeprom


def _record(pulses: tuple[int, ...]) -> bytes:
    body = bytes([0x4D, 1]) + struct.pack("<4H", *pulses)
    return body + struct.pack("<H", p.crc16_ccitt_false(body))


@pytest.mark.parametrize(
    "command",
    [
        (500, 1000, 1500, 2500),
        (700, 1234, 1777, 2400),
        (2500, 2500, 2500, 2500),
        (1501, 501, 2499, 1001),
    ],
)
def test_pulse_width_and_frame_period_uart_idle(
    uno: SimulatedUno, command: tuple[int, ...]
) -> None:
    assert isinstance(uno.request(p.SetPulses(command), 1), p.Ack)
    uno.run_for(0.021)  # the new widths start with the next frame
    since = uno.cycle
    uno.run_for(0.12)
    assert uno.pending_input == 0
    errors = width_errors(uno, since, command)
    assert len(errors) >= 5
    assert np.abs(errors).max() <= 2.0
    starts = np.array([c for c, _ in frames(uno, since)])
    assert np.abs(np.diff(starts) - FRAME_CYCLES).max() <= 1 * CYCLES_PER_US
    # Channels are sequenced: each one rises on the very write that ends the previous one.
    for ch in range(3):
        falls = [q.fall_cycle for q in uno.pulses(ch, since)]
        rises = {q.rise_cycle for q in uno.pulses(ch + 1, since)}
        assert all(f in rises for f in falls[:-1])


def test_pulse_width_while_frames_stream_in(uno: SimulatedUno) -> None:
    command = (1100, 1900, 1337, 2222)
    assert isinstance(uno.request(p.SetPulses(command), 1), p.Ack)
    uno.run_for(0.021)
    rng = np.random.default_rng(5)
    stream = bytearray()
    tag = 2
    while len(stream) < 5000:
        choice = rng.integers(3)
        if choice == 0:
            stream += p.encode_heartbeat(tag)
        elif choice == 1:
            stream += p.encode_status(tag)
        else:
            stream += bytes(rng.integers(1, 256, 12, dtype=np.uint8)) + b"\x00"  # a NACK each
        tag = tag % 250 + 2
    since = uno.cycle
    uno.write(bytes(stream))
    uno.run_for(0.3)
    # The UART was busy the whole time: input still queued, replies flowing.
    assert uno.pending_input > 0
    replies = [m for c, m in uno.messages if c >= since]
    assert len(replies) > 50
    assert all(not isinstance(m.message, p.Event) for m in replies)  # the watchdog stayed fed
    errors = width_errors(uno, since, command)
    assert len(errors) >= 14
    assert np.abs(errors).max() <= 3.0


def segment_pulses(k: int) -> tuple[int, int, int, int]:
    """Widths unique to segment k (and never the stop pulse on channel 0), so the pulse train says
    which segment is running."""
    return (1000 + 11 * k, 2000 - 10 * k, 1500 + 20 * (k % 7), 1200 + 5 * k)


def test_segments_switch_on_time_without_drift(uno: SimulatedUno) -> None:
    n = 100
    durations = np.random.default_rng(11).integers(20, 71, n)  # ms, mostly not frame multiples
    queued = 0
    tag = 1
    for _ in range(16):
        assert isinstance(
            uno.request(
                p.QueueSegment(queued, int(durations[queued]), segment_pulses(queued)), tag
            ),
            p.Ack,
        )
        queued += 1
    assert isinstance(uno.request(p.Start(), 99), p.Ack)
    busy = 0
    while True:
        uno.run_for(0.08)
        # Top the window up; the queue answers busy when full, and that is fine.
        for _ in range(4):
            if queued == n:
                break
            reply = uno.request(
                p.QueueSegment(queued, int(durations[queued]), segment_pulses(queued)), tag
            )
            tag = tag % 250 + 1
            if isinstance(reply, p.Nack):
                assert reply.error_code is p.ErrorCode.QUEUE_FULL
                busy += 1
                break
            queued += 1
        done = [m.message for _, m in uno.messages if isinstance(m.message, p.Event)]
        if done:
            break
        uno.request(p.Heartbeat(), 251)
    assert busy > 0
    assert done == [p.Event(p.EventCode.QUEUE_DONE, n - 1, done[0].time_ms)]
    fs = frames(uno, 0)
    ch0 = np.array([w[0] for _, w in fs])
    starts = np.array([c for c, _ in fs], dtype=np.int64)
    first_of = []
    for k in range(n):
        idx = np.flatnonzero(np.abs(ch0 - segment_pulses(k)[0]) <= 2.0)
        assert idx.size, f"segment {k} never output"
        first_of.append(int(idx[0]))
        assert np.abs(np.array(fs[idx[0]][1]) - segment_pulses(k)).max() <= 2.0
    switch = starts[first_of]
    t0 = switch[0]
    cum_ms = np.concatenate([[0], np.cumsum(durations)[:-1]])
    commanded = t0 + cum_ms * (F_CPU_HZ // 1000)
    lag = switch - commanded
    # Each segment starts at the first frame at or after its commanded time ...
    assert lag.min() >= 0 and lag.max() < FRAME_CYCLES
    expected_frame = np.array([math.ceil(c / 20) for c in cum_ms])
    assert np.abs(switch - (t0 + expected_frame * FRAME_CYCLES)).max() <= 2 * CYCLES_PER_US
    # ... so the lag does not grow: the last ten lag no more than the first ten could.
    assert lag[-10:].max() < FRAME_CYCLES
    # And the queue ran out exactly at the end of the last segment.
    end = t0 + int(durations.sum()) * (F_CPU_HZ // 1000)
    stop_frames = [c for c, w in fs if c >= end and max(abs(x - 1500) for x in w) <= 2]
    assert 0 <= stop_frames[0] - end < FRAME_CYCLES


def _silence_until_stop(
    uno: SimulatedUno,
    command: tuple[int, ...],
    timeout_ms: int,
    stops: tuple[int, ...] = STOP,
) -> None:
    ack = uno.request(p.Heartbeat(), 77)
    assert isinstance(ack, p.Ack)
    last_input = uno.last_input_cycle
    ack_cycle = next(c for c, m in uno.messages if m.tag == 77 and c >= last_input)
    ack_first_byte = next(b.cycle for b in uno.output if b.cycle >= last_input)
    assert ack_first_byte <= ack_cycle
    uno.run_for(timeout_ms / 1000 + 0.06)
    fs = frames(uno, last_input)
    first_stop = next(
        c for c, w in fs if max(abs(a - b) for a, b in zip(w, stops, strict=True)) <= 2
    )
    # Until the trip every frame still carries the command: the watchdog is not early.
    assert all(
        max(abs(a - b) for a, b in zip(w, command, strict=True)) <= 2
        for c, w in fs
        if c < first_stop
    )
    frame_bytes = len(p.encode_heartbeat(77))
    assert first_stop - ack_first_byte >= timeout_ms / 1000 * F_CPU_HZ
    assert (
        first_stop - last_input
        <= (timeout_ms / 1000 + 0.020 + frame_bytes * BYTE_TIME_S) * F_CPU_HZ
    )
    events = [
        m.message for c, m in uno.messages if c >= last_input and isinstance(m.message, p.Event)
    ]
    assert [e.event for e in events] == [p.EventCode.WATCHDOG_STOP]


def test_watchdog_stops_every_servo(uno: SimulatedUno) -> None:
    command = (1700, 1300, 1650, 1350)
    assert isinstance(uno.request(p.SetPulses(command), 1), p.Ack)
    for i in range(3):  # heartbeats keep it alive past the timeout
        uno.run_for(0.1)
        uno.request(p.Heartbeat(), 2 + i)
    assert not any(isinstance(m.message, p.Event) for _, m in uno.messages)
    _silence_until_stop(uno, command, 250)
    s = status(uno)
    assert s.watchdog_tripped and not s.watchdog_armed and s.pulse_us == STOP


def test_watchdog_timeout_is_configurable_and_drops_the_queue(uno: SimulatedUno) -> None:
    assert isinstance(uno.request(p.SetWatchdog(100), 1), p.Ack)
    command = (1600, 1400, 1600, 1400)
    for k in range(3):
        assert isinstance(uno.request(p.QueueSegment(k, 5000, command), 2 + k), p.Ack)
    assert isinstance(uno.request(p.Start(), 9), p.Ack)
    uno.run_for(0.05)
    _silence_until_stop(uno, command, 100)
    s = status(uno)
    assert (s.state, s.queue_depth, s.watchdog_ms) == (p.State.IDLE, 0, 100)


def test_stop_clear_and_state_errors(uno: SimulatedUno) -> None:
    nack = uno.request(p.Start(), 1)
    assert isinstance(nack, p.Nack) and nack.error_code is p.ErrorCode.BAD_STATE
    for k in range(3):
        uno.request(p.QueueSegment(k, 1000, segment_pulses(k)), 2)
    assert isinstance(uno.request(p.Start(), 3), p.Ack)
    uno.run_for(0.03)
    assert status(uno).state == p.State.RUNNING
    nack = uno.request(p.SetPulses((1600,) * 4), 4)
    assert isinstance(nack, p.Nack) and nack.error_code is p.ErrorCode.BAD_STATE
    ack = uno.request(p.Clear(), 5)
    assert isinstance(ack, p.Ack) and ack.queue_depth == 0
    assert status(uno).state == p.State.RUNNING  # the running segment goes on
    uno.request(p.Stop(), 6)
    stop_sent = uno.last_input_cycle
    uno.run_for(0.045)
    fs = frames(uno, stop_sent)
    assert all(max(abs(x - 1500) for x in w) <= 1 for c, w in fs if c > stop_sent + FRAME_CYCLES)
    assert status(uno).state == p.State.IDLE
    # New stop pulses take effect at once when idle.
    new_stop = (1480, 1520, 1495, 1510)
    uno.request(p.SetStopPulses(new_stop), 7)
    uno.run_for(0.021)
    since = uno.cycle
    uno.run_for(0.04)
    assert np.abs(width_errors(uno, since, new_stop)).max() <= 2.0


def test_full_queue_answers_busy_and_loses_nothing(uno: SimulatedUno) -> None:
    for k in range(16):
        ack = uno.request(p.QueueSegment(k, 40, segment_pulses(k)), k + 1)
        assert isinstance(ack, p.Ack) and ack.queue_free == 15 - k
    nack = uno.request(p.QueueSegment(16, 40, segment_pulses(16)), 50)
    assert isinstance(nack, p.Nack) and nack.error_code is p.ErrorCode.QUEUE_FULL
    assert status(uno).queue_depth == 16
    since = uno.cycle
    uno.request(p.Start(), 51)
    for _ in range(7):
        uno.run_for(0.1)
        uno.request(p.Heartbeat(), 52)
    ch0 = [w[0] for _, w in frames(uno, since)]
    seen = [k for k in range(17) if any(abs(w - segment_pulses(k)[0]) <= 2 for w in ch0)]
    assert seen == list(range(16))
    # Each 40 ms segment fills exactly two frames.
    counts = [sum(abs(w - segment_pulses(k)[0]) <= 2 for w in ch0) for k in range(16)]
    assert counts == [2] * 16


def _bad_frames() -> list[tuple[str, bytes, tuple[int, int, int, int]]]:
    """(name, bytes, expected NACK (tag, request_type, error, detail))."""
    good = p.encode_set_pulses(33, (900, 900, 900, 900))
    flipped = bytearray(good)
    flipped[4] ^= 0x01
    E = p.ErrorCode
    return [
        ("truncated", p.cobs_encode(b"\x02\x05") + b"\x00", (0, 0, E.TOO_SHORT, 0)),
        ("cut short", good[:6] + b"\x00", (0, 0, E.BAD_COBS, 0)),
        ("bad crc", bytes(flipped), (0, 0, E.BAD_CRC, 0)),
        ("oversized", bytes([0x11] * 50) + b"\x00", (0, 0, E.OVERSIZE, 0)),
        ("unknown type", p.encode_frame(0x42, 9, b""), (9, 0x42, E.UNKNOWN_TYPE, 0)),
        ("device type", p.encode_frame(0x80, 10, b"abc"), (10, 0x80, E.UNKNOWN_TYPE, 0)),
        ("bad length", p.encode_frame(0x02, 11, b"\x01\x02"), (11, 2, E.BAD_LENGTH, 0)),
        (
            "pulse out of range",
            p.encode_frame(0x02, 12, struct.pack("<4H", 1500, 1500, 3000, 1500)),
            (12, 2, E.BAD_VALUE, 2),
        ),
        (
            "zero duration",
            p.encode_frame(0x03, 13, struct.pack("<HI4H", 1, 0, *STOP)),
            (13, 3, E.BAD_VALUE, p.DETAIL_DURATION),
        ),
        (
            "watchdog too short",
            p.encode_frame(0x09, 14, struct.pack("<H", 5)),
            (14, 9, E.BAD_VALUE, p.DETAIL_TIMEOUT),
        ),
        (
            "stop pulse out of range",
            p.encode_frame(0x0A, 15, struct.pack("<4H", 400, 1500, 1500, 1500)),
            (15, 0x0A, E.BAD_VALUE, 0),
        ),
        (
            "stop pulse outside the band",
            p.encode_frame(0x0B, 16, struct.pack("<4H", 1500, 1500, 1701, 1500)),
            (16, 0x0B, E.BAD_VALUE, 2),
        ),
    ]


def test_each_bad_frame_gets_its_nack_and_changes_nothing(uno: SimulatedUno) -> None:
    command = (1250, 1750, 1300, 1700)
    uno.request(p.SetPulses(command), 1)
    uno.request(p.QueueSegment(7, 40, segment_pulses(7)), 2)
    uno.request(p.QueueSegment(8, 40, segment_pulses(8)), 3)
    uno.run_for(0.021)
    since = uno.cycle
    for name, wire, (tag, rtype, error, detail) in _bad_frames():
        before = len(uno.messages)
        uno.write(wire)
        reply = uno.run_until_message(lambda r: True, timeout_s=0.05)
        assert reply.tag == tag, name
        assert reply.message == p.Nack(rtype, error, detail), name
        assert len(uno.messages) == before + 1, name
        s = status(uno)
        assert (s.pulse_us, s.queue_depth, s.state) == (command, 2, p.State.IDLE), name
    assert np.abs(width_errors(uno, since, command)).max() <= 3.0
    # The queued segments are intact and run.
    start = uno.cycle
    uno.request(p.Start(), 4)
    uno.run_for(0.12)
    ch0 = [w[0] for _, w in frames(uno, start)]
    assert [sum(abs(w - segment_pulses(k)[0]) <= 2 for w in ch0) for k in (7, 8)] == [2, 2]


def test_random_bytes_never_reset_hang_or_move(uno: SimulatedUno) -> None:
    command = (1600, 1400, 1550, 1450)
    uno.request(p.SetWatchdog(10_000), 1)  # the flood lasts 8.7 s of UART time
    uno.request(p.SetPulses(command), 2)
    uno.run_for(0.021)
    rng = np.random.default_rng(123)
    uniform = rng.integers(0, 256, 50_000, dtype=np.uint8)
    dense = rng.integers(0, 256, 50_000, dtype=np.uint8)
    dense[rng.random(dense.size) < 1 / 12] = 0  # short frames reach the COBS/length/CRC checks
    flood = uniform.tobytes() + dense.tobytes()
    expected = p.FrameDecoder().feed_bytes(flood + b"\x00")  # the 0x00 sent after it
    assert expected[0] == [], "the seeded flood holds no valid frame"
    since = uno.cycle
    first_msg = len(uno.messages)
    uno.write(flood)
    while uno.pending_input:
        uno.run_for(0.25)
    uno.run_for(0.01)
    replies = [m for _, m in uno.messages[first_msg:]]
    assert replies and all(isinstance(r.message, p.Nack) for r in replies)
    codes = {r.message.error for r in replies if isinstance(r.message, p.Nack)}
    assert codes == {1, 2, 3, 4}
    # Never moved: every frame during the flood carries the command.
    errors = width_errors(uno, since, command)
    assert len(errors) > 400
    assert np.abs(errors).max() <= 3.0
    # Never hung, never reset: it answers, the clock ran on, no second banner.
    uno.write(b"\x00")
    s = status(uno, 9)
    assert uno.resets == 0
    assert sum(isinstance(m.message, p.Ready) for _, m in uno.messages) == 1
    assert abs(s.time_ms / 1000 - uno.time_s) < 0.01
    assert s.pulse_us == command and not s.watchdog_tripped
    assert s.frames_bad == len(expected[1]) % 65536
    assert s.frames_ok > 0
