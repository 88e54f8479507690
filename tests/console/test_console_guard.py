"""A Stop from another thread, in order terms (no board, no clock): the link writes STOP at once
between the frames of a request under way, and the console's guard lets no frame that starts the
wheels follow it on the wire, however the threads interleave."""

from __future__ import annotations

import threading

import pytest

from mobipulator.control.executor import RunStopped
from mobipulator.hardware import protocol as p
from mobipulator.hardware.link import Link

#: [s] a cap on every wait below, should a test fail (a wait for an event, never a bound).
CAP_S = 10.0


class AnsweringBoard:
    """A port whose board answers every frame at once (STATUS with a STATUS_REPLY, the rest with
    an ACK); while :attr:`hold` is set a read waits (the reply is late) until it is cleared or
    :attr:`release` set. ``written``: the frames the host wrote, in order."""

    def __init__(self) -> None:
        self.written: list[p.Frame] = []
        self._replies = bytearray()
        self._lock = threading.Lock()
        self.hold = False
        self.waiting = threading.Event()  # a read is held
        self.release = threading.Event()

    def write(self, data: bytes) -> int | None:
        frame = p.decode_frame_body(data[:-1])
        if frame.type == p.MsgType.STATUS:
            reply: p.Message = p.Status(0, 0, 0, 16, 7, 1234, (1500,) * 4, 1, 0, 0, 250)
        else:
            reply = p.Ack(frame.type, 0, 16)
        with self._lock:
            self.written.append(frame)
            self._replies += p.encode_message(reply, frame.tag)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        if self.hold:
            self.waiting.set()
            self.release.wait(CAP_S)
        with self._lock:
            out, self._replies[:] = bytes(self._replies), b""
        return out

    def close(self) -> None:
        pass

    def types(self) -> list[p.MsgType]:
        with self._lock:
            return [p.MsgType(f.type) for f in self.written]


def test_send_now_writes_stop_while_another_threads_request_waits_for_its_reply() -> None:
    board = AnsweringBoard()
    link = Link(board)
    board.hold = True
    got: list[p.Status] = []
    asker = threading.Thread(target=lambda: got.append(link.status()), daemon=True)
    asker.start()
    try:
        assert board.waiting.wait(CAP_S)
        tag = link.send_now(p.Stop())  # returns with the STATUS still unanswered
        assert board.types() == [p.MsgType.STATUS, p.MsgType.STOP]
        assert board.written[-1].tag == tag and not got
    finally:
        board.hold = False
        board.release.set()
        asker.join(CAP_S)
    # The STATUS had its own reply (the STOP's ACK, a reply nobody waits for, was dropped), and
    # the next request is answered too.
    assert got and got[0].time_ms == 1234
    assert isinstance(link.ack(p.Heartbeat()), p.Ack)
    assert board.types()[2:] == [p.MsgType.HEARTBEAT]


def test_a_gate_refuses_a_frame_before_anything_is_written() -> None:
    board = AnsweringBoard()
    link = Link(board)

    def gate(message: p.Message) -> None:
        if message.TYPE == p.MsgType.START:
            raise RunStopped("held")

    link.gate = gate
    with pytest.raises(RunStopped, match="held"):
        link.ack(p.Start())
    assert board.types() == []
    link.ack(p.Stop())  # the link is still usable, and the gate let STOP through
    assert board.types() == [p.MsgType.STOP]


def drive(guard, starter: p.Message, sent: threading.Event, told: list[BaseException]) -> None:
    """Send ``starter`` until the guard refuses it (``told`` why); ``sent`` once it went out."""
    try:
        while True:
            guard.ack(starter)
            sent.set()
    except RunStopped as exc:
        told.append(exc)


@pytest.mark.parametrize("starter", [p.Start(), p.SetPulses((1600,) * 4)], ids=["start", "pulses"])
def test_no_frame_that_starts_the_wheels_follows_the_guards_stop(starter: p.Message) -> None:
    from mobipulator.console.robot import GuardedLink

    # A drive thread sends `starter` as fast as it can while another thread stops; in every one
    # of the rounds (each a different interleaving) nothing of the kind follows the STOP, and
    # the drive thread is told the run stopped.
    for _ in range(40):
        board = AnsweringBoard()
        stop = threading.Event()
        guard = GuardedLink(Link(board), stop)
        sent = threading.Event()
        told: list[BaseException] = []
        driver = threading.Thread(target=drive, args=(guard, starter, sent, told), daemon=True)
        driver.start()
        assert sent.wait(CAP_S)
        stop.set()
        guard.halt()
        driver.join(CAP_S)
        kinds = board.types()
        at = kinds.index(p.MsgType.STOP)
        assert starter.TYPE not in kinds[at:], kinds[at - 2 :]
        assert told and str(told[0]) == "stopped from the console"
        # SET_STOP_PULSES (a SET_PULSES message by its class) and STATUS still pass: the
        # confirmation.
        status = guard.confirm((1500,) * 4, 1.0)
        assert status.state == 0 and board.types()[-3:] == [
            p.MsgType.SET_STOP_PULSES,
            p.MsgType.STOP,
            p.MsgType.STATUS,
        ]
        guard.close()
        assert guard._link.gate is None
