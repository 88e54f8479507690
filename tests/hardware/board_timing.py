"""When the simulated board acted on a request, read off its UART output."""

from __future__ import annotations

from mobipulator.hardware import protocol as p
from mobipulator.hardware.link import BAUD_RATE
from mobipulator.hardware.simavr import F_CPU_HZ, SimulatedUno


def ack_start_cycle(uno: SimulatedUno, request_type: int, after_cycle: int) -> int:
    """The cycle at which the board began to send its first ACK of ``request_type`` after
    ``after_cycle``: a message is stamped with its last byte's cycle (a byte is stamped when it
    ends), but the board acts on a request before it writes the acknowledgement's first byte, so a
    servo frame it started may begin while the ACK is still on the wire."""
    ack_end, ack = next(
        (c, m)
        for c, m in uno.messages
        if c > after_cycle
        and isinstance(m.message, p.Ack)
        and m.message.request_type == request_type
    )
    last = next(i for i, b in enumerate(uno.output) if b.cycle == ack_end)
    first = last - (len(p.encode_message(ack.message, ack.tag)) - 1)
    return uno.output[first].cycle - 10 * F_CPU_HZ // BAUD_RATE
