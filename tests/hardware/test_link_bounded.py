"""Every wait of the link is bounded (a port nobody drains, a link another thread holds), and a
wait never starves the board's link watchdog (a lost reply during ``robot run``)."""

from __future__ import annotations

import itertools
import os
import threading
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from mobipulator.errors import HardwareError
from mobipulator.hardware import firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.driver import run_plan
from mobipulator.hardware.link import Link, LinkSettings, open_serial_port
from mobipulator.hardware.port_filter import LoseReply
from mobipulator.hardware.simavr import F_CPU_HZ, PtyBridge, SimulatedUno
from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration
from mobipulator.robot import Robot
from mobipulator.schedule import Plan, Segment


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


def _frame_types(data: bytes) -> set[p.MsgType]:
    """The types of the whole frames in ``data`` (bytes the bridge handed the board at once)."""
    out = set()
    for body in data.split(b"\x00")[:-1]:
        try:
            out.add(p.decode_frame_body(body).type)
        except p.FrameError:
            continue
    return out


def test_a_lost_reply_during_robot_run_does_not_starve_the_board_watchdog(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> None:
    # A request whose reply is lost waits its whole reply timeout before it is sent again; the
    # link sent nothing meanwhile, so with the default 0.25 s the board saw 250 ms without a
    # frame: its 250 ms watchdog's own period (the soak's "watchdog stopped the servos" after
    # line noise). A 1 s reply timeout makes the old gap certain: the watchdog stopped the run
    # 252 ms after the last frame. Now the waiting link sends HEARTBEATs.
    cal = model_servo_calibration(ServoModelSettings())
    w = np.array([1.0, -1.0, 1.5, -1.5])
    plan = Plan(Robot(), (Segment(w, 0.6, "a"), Segment(-w, 0.6, "b")))
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    bridge = PtyBridge(uno)
    bridge.start()
    link = Link(
        open_serial_port(bridge.port),
        settings=LinkSettings(ready_timeout_s=2.0, reply_timeout_s=1.0),
    )
    try:
        link.connect()
        lossy = LoseReply(link.port, p.MsgType.STATUS, nth=8)
        link.port = lossy
        uno.record_inputs = True
        out = run_plan(link, plan, cal)
        assert out.started == out.wire_segments == 2
        assert lossy.lost == 1 and link.feeds >= 1
        st = link.status()
        assert not st.watchdog_tripped
        # On the board's clock, while the wheels were driven (START to STOP): never as long as
        # its watchdog without a frame from the host.
        writes = [(e.cycle, _frame_types(e.data)) for e in uno.inputs if e.kind == "write"]
        start = next(i for i, (_, t) in enumerate(writes) if p.MsgType.START in t)
        stop = next(i for i, (_, t) in enumerate(writes) if i > start and p.MsgType.STOP in t)
        driven = [c for c, _ in writes[start : stop + 1]]
        silence_s = max(b - a for a, b in itertools.pairwise(driven)) / F_CPU_HZ
        assert silence_s < 0.250, silence_s
    finally:
        link.close()
        bridge.stop()
        uno.close()
    assert bridge.error is None


def _open_ptys() -> int:
    """This process's descriptors of pseudo-terminals (a bridge's master, a link's port)."""
    n = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        n += target == "/dev/ptmx" or target.startswith("/dev/pts/")
    return n


def test_rounds_of_a_virtual_robot_and_a_run_leave_nothing_behind(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> None:
    # The fault soak's memory grew over its rounds; what a round leaves must not: threads,
    # descriptors (the pty, the port) and Python memory back to where they were, round after
    # round (the first round warms caches up: the bound is on the second against the first).
    import gc
    import tracemalloc

    cal = model_servo_calibration(ServoModelSettings())
    plan = Plan(Robot(), (Segment(np.array([1.0, -1.0, 1.5, -1.5]), 0.3, "a"),))

    def one_round() -> None:
        uno = SimulatedUno(firmware_build.elf_path, simulator_library)
        bridge = PtyBridge(uno)
        bridge.start()
        link = Link(open_serial_port(bridge.port), settings=LinkSettings(ready_timeout_s=2.0))
        try:
            link.connect()
            with link.keepalive():
                out = run_plan(link, plan, cal)
            assert out.started == 1
        finally:
            link.close()
            bridge.stop()
            uno.close()

    # (Other tests of this process may still be ending threads or closing ports: a leak is
    # more of them, never fewer.)
    threads, ptys = threading.active_count(), _open_ptys()
    tracemalloc.start()
    try:
        one_round()
        gc.collect()
        after_first = tracemalloc.get_traced_memory()[0]
        one_round()
        gc.collect()
        growth = tracemalloc.get_traced_memory()[0] - after_first
    finally:
        tracemalloc.stop()
    assert threading.active_count() <= threads
    assert _open_ptys() <= ptys
    assert growth < 100_000, f"{growth} bytes more after another round"


class LateBoard:
    """A port whose board answers each STATUS ``delay_s`` late (a loaded machine: the reply
    comes after the host's reply timeout), and only the first one."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.due: list[tuple[float, bytes]] = []
        self.requests = 0

    def write(self, data: bytes) -> int | None:
        frame = p.decode_frame_body(data[:-1]) if len(data) > 1 else None
        if frame is not None and frame.type == p.MsgType.STATUS:
            self.requests += 1
            if self.requests == 1:
                st = p.Status(0, 0, 0, 16, 7, 1234, (1500,) * 4, 1, 0, 0, 250)
                self.due.append((time.monotonic() + self.delay_s, p.encode_message(st, frame.tag)))
        return len(data)

    def read(self, size: int = 1) -> bytes:
        time.sleep(0.005)
        now = time.monotonic()
        out = b"".join(d for t, d in self.due if t <= now)
        self.due = [(t, d) for t, d in self.due if t > now]
        return out

    def close(self) -> None:
        pass


def test_a_late_reply_to_an_earlier_attempt_is_the_answer() -> None:
    # The first STATUS is answered after its 0.1 s timeout, the re-sends never: the late
    # reply (an earlier attempt's tag) was dropped and the request failed after 4 attempts.
    link = Link(LateBoard(0.15), settings=LinkSettings(reply_timeout_s=0.1))
    st = link.status()
    assert st.seq == 7 and st.time_ms == 1234
    assert link.port.requests == 2  # answered during the second attempt


def _rss_bytes() -> int:
    return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def test_powering_simulated_unos_on_and_off_does_not_grow_native_memory(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> None:
    # The harness freed neither the simavr core nor the firmware image it had read: about
    # 33 kB of native memory per simulated Uno (1.3 MB per 40 here), which Python's own
    # accounting never sees; the fault soak powers one on per round.
    def power_cycles(n: int) -> None:
        for _ in range(n):
            SimulatedUno(firmware_build.elf_path, simulator_library).close()

    power_cycles(5)  # the library, the allocator's first arenas
    before = _rss_bytes()
    power_cycles(40)
    growth = _rss_bytes() - before
    assert growth < 600_000, f"{growth / 1e6:.2f} MB more after 40 simulated Unos"
