"""Every wait of the link is bounded: a port nobody drains, a link another thread holds."""

from __future__ import annotations

import os
import threading
import time
import tty

import pytest

from mobipulator.errors import HardwareError
from mobipulator.hardware import protocol as p
from mobipulator.hardware.link import Link, LinkSettings, open_serial_port


def test_a_write_to_a_port_nobody_reads_fails_within_the_write_timeout() -> None:
    # A pty whose other end is never read fills up: the port's descriptor is non-blocking
    # (pyserial's), so a full buffer is its write timeout, never a wait in os.write for good.
    master, slave = os.openpty()
    tty.setraw(slave)
    port = open_serial_port(os.ttyname(slave))
    link = Link(port)
    box: list[BaseException] = []

    def flood() -> None:
        try:
            for _ in range(100_000):  # far more than any pty buffer holds
                link._write(p.encode_message(p.Heartbeat(), 1), None)
        except BaseException as exc:
            box.append(exc)

    writer = threading.Thread(target=flood, daemon=True)
    t0 = time.monotonic()
    writer.start()
    try:
        writer.join(10.0)
        assert not writer.is_alive(), "the write blocked"
        assert len(box) == 1 and isinstance(box[0], HardwareError), box
        assert "serial port write failed: Write timeout" in str(box[0])
        assert time.monotonic() - t0 < 10.0
    finally:
        os.close(master)  # would end a blocked write (EIO)
        writer.join(5.0)
        port.close()
        os.close(slave)


def test_a_request_does_not_wait_for_good_behind_another_thread_holding_the_link() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    port = open_serial_port(os.ttyname(slave))
    link = Link(port, settings=LinkSettings(busy_timeout_s=0.3))
    held = threading.Event()
    release = threading.Event()

    def hold() -> None:
        with link._lock:
            held.set()
            release.wait(10.0)

    holder = threading.Thread(target=hold, daemon=True)
    holder.start()
    try:
        assert held.wait(5.0)
        t0 = time.monotonic()
        with pytest.raises(HardwareError, match=r"STATUS: the link has been busy .* 0\.3 s"):
            link.status()
        assert 0.3 <= time.monotonic() - t0 < 3.0
    finally:
        release.set()
        holder.join(5.0)
        port.close()
        os.close(master)
        os.close(slave)
