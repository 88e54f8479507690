"""When things happened on the simulated Uno's own clock: a host frame's arrival, the servos' stop.

A host on a loaded machine is slow, the board is not: what the firmware does with a frame
once it has it (a STOP: every servo at its stop pulse from its next servo frame) is timed on
the board's cycle count, whatever the host's load. These read a :class:`SimulatedUno`'s
records (its inputs, kept while ``record_inputs`` is set, and its pin edges) so that a test or
a benchmark can time the board's part of a stop apart from the host's, and wait on the
board's clock (:func:`board_sleep`) where a wall-clock sleep would say nothing of how far the
board got.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from mobipulator.errors import HardwareError
from mobipulator.hardware import protocol as p
from mobipulator.hardware.simavr import BYTE_TIME_S, F_CPU_HZ, SimulatedUno

#: [s] the firmware's servo frame (widths are latched at each frame's start).
SERVO_FRAME_S = 0.020
#: [us] a pulse this close to the stop pulse is the stop pulse (the model servo's tolerance).
STOP_TOLERANCE_US = 3.0


def frame_arrival_s(uno: SimulatedUno, kind: p.MsgType, tag: int) -> float:
    """[s] board time at which the host's last frame of type ``kind`` with ``tag`` was handed
    to the simulated UART (its bytes then enter at the UART's rate: about 87 us each).

    Raises:
        HardwareError: no such frame in the Uno's inputs (``record_inputs`` was off, or the
            frame never reached the board).
    """
    decoder = p.FrameDecoder()
    found: float | None = None
    for event in list(uno.inputs):
        if event.kind == "reset":
            decoder = p.FrameDecoder()
        if event.kind != "write":
            continue
        for byte in event.data:
            try:
                frame = decoder.feed(byte)
            except p.ProtocolError:
                continue
            if frame is not None and frame.type == kind and frame.tag == tag:
                found = event.cycle / F_CPU_HZ
    if found is None:
        raise HardwareError(f"no {kind.name} frame with tag {tag} among the board's inputs")
    return found


def frame_entered_s(uno: SimulatedUno, kind: p.MsgType, tag: int) -> float:
    """[s] board time by which the last byte of the host's last frame of type ``kind`` with
    ``tag`` had entered the simulated UART: the bytes handed to it before (another thread's
    frame, a heartbeat) enter first, one every ``BYTE_TIME_S``, from the time each was handed
    (a drop or a reset empties the queue). Flow control can only make it later, so the
    firmware's part of what follows (reading the frame, acting on it) is timed from here.

    Raises:
        HardwareError: no such frame in the Uno's inputs.
    """
    decoder = p.FrameDecoder()
    found: float | None = None
    free = 0.0  # [s] when the queue has let its last byte in
    for event in list(uno.inputs):
        at = event.cycle / F_CPU_HZ
        if event.kind in ("reset", "drop"):
            free = at
            if event.kind == "reset":
                decoder = p.FrameDecoder()
        if event.kind != "write":
            continue
        free = max(free, at)
        for byte in event.data:
            free += BYTE_TIME_S
            try:
                frame = decoder.feed(byte)
            except p.ProtocolError:
                continue
            if frame is not None and frame.type == kind and frame.tag == tag:
                found = free
    if found is None:
        raise HardwareError(f"no {kind.name} frame with tag {tag} among the board's inputs")
    return found


def stopped_from_s(uno: SimulatedUno, stop_pulses_us: Sequence[int], after_s: float) -> float:
    """[s] board time of the first servo frame at or after ``after_s`` from which every pulse of
    every channel is its stop pulse (the frame's start: channel 0's rise).

    Raises:
        HardwareError: no such frame among the pulses recorded (the servos did not stop).
    """
    trains = [
        [(q.rise_cycle / F_CPU_HZ, q.width_us) for q in uno.pulses(channel=ch)]
        for ch in range(len(stop_pulses_us))
    ]
    # The last pulse that is not a stop pulse, over all channels: the frame after it.
    moving = [
        t
        for train, stop in zip(trains, stop_pulses_us, strict=True)
        for t, w in train
        if t >= after_s and abs(w - stop) > STOP_TOLERANCE_US
    ]
    last = max(moving, default=-1.0)
    for t0, _ in trains[0]:
        if t0 >= after_s and t0 > last:
            return t0
    raise HardwareError(f"the servos are not all at their stop pulses after {after_s:.3f} s")


def board_sleep(uno: SimulatedUno, seconds: float, cap_s: float = 30.0) -> None:
    """Wait until ``seconds`` [s] of the board's time have passed (a loaded machine slows the
    simulated board: its time, not the wall's, is what its windows and servos run on).

    Raises:
        HardwareError: the board did not run that long within ``cap_s`` + 20 x ``seconds`` of
            wall time (the simulator stopped).
    """
    until = uno.time_s + seconds
    deadline = time.monotonic() + cap_s + 20.0 * seconds
    while uno.time_s < until:
        if time.monotonic() > deadline:
            raise HardwareError(f"the simulated board did not run {seconds} s")
        time.sleep(0.005)
