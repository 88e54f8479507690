"""hardware.board_clock on made-up records: a frame's arrival read from the board's inputs, and the
first servo frame from which every servo is at its stop pulse."""

from __future__ import annotations

import pytest

from mobipulator.errors import HardwareError
from mobipulator.hardware import protocol as p
from mobipulator.hardware.board_clock import frame_arrival_s, frame_entered_s, stopped_from_s
from mobipulator.hardware.simavr import BYTE_TIME_S, F_CPU_HZ, InputEvent, Pulse

STOPS = (1500, 1490, 1510, 1505)
US = F_CPU_HZ // 1_000_000  # cycles per microsecond


class Records:
    """What a SimulatedUno keeps: its inputs and, per channel, its pulses."""

    def __init__(self, inputs: list[InputEvent], frames: list[tuple[int, ...]]) -> None:
        self.inputs = inputs
        self._pulses = []
        for k, widths in enumerate(frames):  # 20 ms frames, channels one after another
            t = k * 20_000 * US
            for ch, w in enumerate(widths):
                self._pulses.append(Pulse(ch, t, t + w * US))
                t += w * US

    def pulses(self, channel: int | None = None, since_cycle: int = 0) -> list[Pulse]:
        return [q for q in self._pulses if channel is None or q.channel == channel]


def test_a_frames_arrival_is_the_write_that_completed_it() -> None:
    stop = p.encode_message(p.Stop(), 9)
    other = p.encode_message(p.Stop(), 8)
    status = p.encode_message(p.StatusRequest(), 9)
    inputs = [
        InputEvent(100, "write", other + status),
        InputEvent(200, "write", stop[:3]),  # a frame split over two of the bridge's reads
        InputEvent(300, "write", stop[3:]),
        InputEvent(400, "eeprom", b"\x00", 0),
    ]
    rec = Records(inputs, [])
    assert frame_arrival_s(rec, p.MsgType.STOP, 9) == 300 / F_CPU_HZ
    assert frame_arrival_s(rec, p.MsgType.STOP, 8) == 100 / F_CPU_HZ
    with pytest.raises(HardwareError, match="no STOP frame with tag 7"):
        frame_arrival_s(rec, p.MsgType.STOP, 7)


def test_a_frame_enters_after_the_bytes_queued_before_it_one_byte_time_each() -> None:
    stop = p.encode_message(p.Stop(), 9)
    status = p.encode_message(p.StatusRequest(), 5)
    n = len(status)
    inputs = [
        InputEvent(100, "write", status),  # still entering when the STOP is handed over
        InputEvent(101, "write", stop),
    ]
    rec = Records(inputs, [])
    assert frame_entered_s(rec, p.MsgType.STOP, 9) == pytest.approx(
        100 / F_CPU_HZ + (n + len(stop)) * BYTE_TIME_S
    )
    # An idle queue: from the time it was handed; a drop empties what was queued before.
    late = 100 + int(F_CPU_HZ)  # a second later
    rec = Records([*inputs, InputEvent(late, "write", stop)], [])
    assert frame_entered_s(rec, p.MsgType.STOP, 9) == pytest.approx(
        late / F_CPU_HZ + len(stop) * BYTE_TIME_S
    )
    dropped = [InputEvent(100, "write", status * 50), InputEvent(200, "drop"), inputs[1]]
    rec = Records(dropped, [])
    assert frame_entered_s(rec, p.MsgType.STOP, 9) == pytest.approx(
        200 / F_CPU_HZ + len(stop) * BYTE_TIME_S
    )
    with pytest.raises(HardwareError, match="no STOP frame with tag 7"):
        frame_entered_s(rec, p.MsgType.STOP, 7)


def test_stopped_from_is_the_frame_after_the_last_moving_pulse_of_any_channel() -> None:
    moving = (1600, 1400, 1600, 1400)
    last_moves = (*STOPS[:3], 1400)  # channel 3 still moving in this frame
    rec = Records([], [moving, moving, last_moves, STOPS, STOPS])
    frame = 0.020
    assert stopped_from_s(rec, STOPS, 0.0) == pytest.approx(3 * frame)
    # Asked from later on: the first frame after that moment.
    assert stopped_from_s(rec, STOPS, 3.5 * frame) == pytest.approx(4 * frame)
    with pytest.raises(HardwareError, match="not all at their stop pulses"):
        stopped_from_s(Records([], [moving, last_moves]), STOPS, 0.0)
