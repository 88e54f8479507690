"""The real firmware ELF running in libsimavr, for tests: lock-step simulated time or a pty.

:class:`SimulatedUno` wraps the C harness ``firmware/sim/mpsim.c`` (built by ``make simlib``)
through ctypes. Time advances only in :meth:`SimulatedUno.run_until` and friends, cycle-exact and
deterministic; UART bytes go in respecting the simulated UART's XON/XOFF, UART output and the
edges of the four servo pins (D8-D11) come back stamped with their cycle.

:class:`PtyBridge` runs a :class:`SimulatedUno` in a background thread, paced to the wall clock,
and connects its UART to a pseudo-terminal so that pyserial (the host driver) can talk to the
simulated firmware as to a real Uno. See docs/SIMULATION.md.
"""

from __future__ import annotations

import ctypes
import errno
import math
import os
import random
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from mobipulator.errors import HardwareError, InvalidValueError, is_finite_number
from mobipulator.hardware import protocol

F_CPU_HZ = 16_000_000
SERVO_CHANNELS = 4
#: Uno pins of the servo channels (wheel 1..4).
SERVO_PINS = ("D8", "D9", "D10", "D11")
#: One UART byte at 115200 baud, 8N1: 10 bits.
BYTE_TIME_S = 10 / 115200

#: MCUSR reset-cause bits (protocol.RESET_CAUSES).
RESET_POWER_ON = 0x01
RESET_EXTERNAL = 0x02
RESET_BROWN_OUT = 0x04
RESET_WATCHDOG = 0x08

_CPU_DONE = 6
_CPU_CRASHED = 7


@dataclass(frozen=True)
class Edge:
    """A level change of servo channel ``channel`` (0..3) at ``cycle``."""

    cycle: int
    channel: int
    level: int


@dataclass(frozen=True)
class Pulse:
    """A high pulse of servo ``channel``: rising and falling edge cycles, width in us."""

    channel: int
    rise_cycle: int
    fall_cycle: int

    @property
    def width_us(self) -> float:
        return (self.fall_cycle - self.rise_cycle) * 1e6 / F_CPU_HZ

    @property
    def rise_s(self) -> float:
        return self.rise_cycle / F_CPU_HZ


@dataclass(frozen=True)
class OutputByte:
    """A byte the simulated UART sent, at the CPU cycle it was sent."""

    cycle: int
    value: int


EEPROM_BYTES = 1024

#: Kinds of :class:`InputEvent`: everything from outside that changes what the simulated Uno does.
INPUT_KINDS = ("write", "reset", "drop", "eeprom")


@dataclass(frozen=True)
class InputEvent:
    """Something the outside world did to the simulated Uno at ``cycle``.

    ``write``: bytes queued for the UART (``data``); ``reset``: a reset with MCUSR cause
    ``value``; ``drop``: queued UART input dropped; ``eeprom``: ``data`` written at offset
    ``value``. The simulation is deterministic, so these with their cycles (a *schedule*) replay
    a run exactly, whatever host thread timing produced it (:meth:`SimulatedUno.replay`).
    """

    cycle: int
    kind: str
    data: bytes = b""
    value: int = 0


def _check_eeprom_range(offset: int, size: int) -> None:
    if not (0 <= offset and 0 < size and offset + size <= EEPROM_BYTES):
        raise HardwareError(f"EEPROM range {offset}..{offset + size} outside 0..{EEPROM_BYTES}")


def _load_library(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    vp = ctypes.c_void_p
    u64 = ctypes.c_uint64
    size = ctypes.c_size_t
    u8p = ctypes.POINTER(ctypes.c_uint8)
    u64p = ctypes.POINTER(ctypes.c_uint64)
    lib.mpsim_create.argtypes = [ctypes.c_char_p, ctypes.c_char_p, size]
    lib.mpsim_create.restype = vp
    lib.mpsim_destroy.argtypes = [vp]
    lib.mpsim_destroy.restype = None
    for name, restype in (
        ("mpsim_cycle", u64),
        ("mpsim_frequency", ctypes.c_uint32),
        ("mpsim_pc", ctypes.c_uint32),
        ("mpsim_resets", ctypes.c_uint32),
        ("mpsim_state", ctypes.c_int),
        ("mpsim_uart_pending", size),
        ("mpsim_uart_last_input_cycle", u64),
        ("mpsim_lost", u64),
    ):
        fn = getattr(lib, name)
        fn.argtypes = [vp]
        fn.restype = restype
    lib.mpsim_run_until.argtypes = [vp, u64]
    lib.mpsim_run_until.restype = ctypes.c_int
    lib.mpsim_reset.argtypes = [vp]
    lib.mpsim_reset.restype = None
    lib.mpsim_reset_with_cause.argtypes = [vp, ctypes.c_uint8]
    lib.mpsim_reset_with_cause.restype = None
    lib.mpsim_eeprom.argtypes = [vp, ctypes.c_uint32, u8p, ctypes.c_uint32, ctypes.c_int]
    lib.mpsim_eeprom.restype = ctypes.c_int
    lib.mpsim_uart_drop_pending.argtypes = [vp]
    lib.mpsim_uart_drop_pending.restype = None
    lib.mpsim_uart_write.argtypes = [vp, ctypes.c_char_p, size]
    lib.mpsim_uart_write.restype = size
    lib.mpsim_uart_read.argtypes = [vp, u8p, u64p, size]
    lib.mpsim_uart_read.restype = size
    lib.mpsim_edges.argtypes = [vp, u64p, u8p, u8p, size]
    lib.mpsim_edges.restype = size
    return lib


class SimulatedUno:
    """The firmware in libsimavr, stepped in simulated time.

    Args:
        elf_path: the firmware ELF (``BuildResult.elf_path``).
        library_path: ``libmpsim.so`` (``build_simulator_library()``).

    Everything received is kept: :attr:`output` (UART bytes with cycles), :attr:`edges` (servo
    pin edges); :meth:`pulses` pairs the edges into pulses. All methods are thread-safe (one lock),
    so a :class:`PtyBridge` thread and a test can share an instance.
    """

    _BUF = 4096

    def __init__(self, elf_path: Path | str, library_path: Path | str) -> None:
        self._lib = _load_library(Path(library_path))
        err = ctypes.create_string_buffer(256)
        handle = self._lib.mpsim_create(str(elf_path).encode(), err, len(err))
        if not handle:
            raise HardwareError(f"simulator: {err.value.decode(errors='replace')}")
        self._sim: int | None = handle
        self._lock = threading.RLock()
        # The cycle count changes only in run_until() and reset(); kept here so that reading the
        # clock never waits for the lock (a PtyBridge thread holds it for most of every step).
        self._cycle = int(self._lib.mpsim_cycle(handle))
        self.output: list[OutputByte] = []
        self.edges: list[Edge] = []
        self._levels = [0] * SERVO_CHANNELS
        self._decoded_upto = 0
        self._decoder = protocol.MessageDecoder()
        self.messages: list[tuple[int, protocol.Received]] = []
        self.decode_errors: list[tuple[int, protocol.ProtocolError]] = []
        self._out_bytes = (ctypes.c_uint8 * self._BUF)()
        self._out_cycles = (ctypes.c_uint64 * self._BUF)()
        self._edge_cycles = (ctypes.c_uint64 * self._BUF)()
        self._edge_pins = (ctypes.c_uint8 * self._BUF)()
        self._edge_levels = (ctypes.c_uint8 * self._BUF)()
        #: Every input with its cycle (see :class:`InputEvent`), kept while ``record_inputs``.
        self.inputs: list[InputEvent] = []
        self.record_inputs = False

    def _record(self, kind: str, data: bytes = b"", value: int = 0) -> None:
        if self.record_inputs:
            self.inputs.append(InputEvent(self._cycle, kind, bytes(data), value))

    def replay(self, events: list[InputEvent], until_cycle: int, step_cycles: int = 32_000) -> None:
        """Feed ``events`` at their cycles and run to ``until_cycle`` (a recorded schedule on a
        freshly powered Uno reproduces the recorded run, cycle for cycle).

        Raises:
            HardwareError: an event is dated before the current cycle, or the core stopped.
        """
        for event in sorted(events, key=lambda e: e.cycle):
            if event.cycle < self.cycle:
                raise HardwareError(f"replay: {event.kind} at cycle {event.cycle} is in the past")
            while self.cycle < event.cycle:
                self.run_until(min(event.cycle, self.cycle + step_cycles))
            if event.kind == "write":
                self.write(event.data)
            elif event.kind == "reset":
                self.reset(event.value)
            elif event.kind == "drop":
                self.drop_pending_input()
            elif event.kind == "eeprom":
                self.write_eeprom(event.data, event.value)
            else:
                raise HardwareError(f"replay: unknown input kind {event.kind!r}")
        while self.cycle < until_cycle:
            self.run_until(min(until_cycle, self.cycle + step_cycles))

    @classmethod
    def from_sources(cls, output_dir: Path | str) -> SimulatedUno:
        """Build the firmware and the harness into ``output_dir`` and power on a simulated Uno."""
        from mobipulator.hardware import firmware

        result = firmware.build(output_dir)
        return cls(result.elf_path, firmware.build_simulator_library(output_dir))

    # --- life cycle ---------------------------------------------------------------------------

    def close(self) -> None:
        with self._lock:
            if self._sim is not None:
                self._lib.mpsim_destroy(self._sim)
                self._sim = None

    def __enter__(self) -> SimulatedUno:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _handle(self) -> int:
        if self._sim is None:
            raise HardwareError("simulator already closed")
        return self._sim

    # --- time ---------------------------------------------------------------------------------

    @property
    def cycle(self) -> int:
        """Simulated cycles since power-on, as of the last completed step.

        Read without the lock: a thread watching a running :class:`PtyBridge` gets the time of
        the bridge's last step at once instead of waiting for the step in progress.
        """
        return self._cycle

    @property
    def time_s(self) -> float:
        """Simulated time since power-on, s (as of the last completed step; see ``cycle``)."""
        return self._cycle / F_CPU_HZ

    def run_until(self, cycle: int) -> None:
        """Advance simulated time to ``cycle``; collects output and edges on the way.

        Raises:
            HardwareError: the simulated core stopped or crashed.
        """
        with self._lock:
            handle = self._handle()
            state = self._lib.mpsim_run_until(handle, int(cycle))
            self._cycle = int(self._lib.mpsim_cycle(handle))
            self._drain()
        if state in (_CPU_DONE, _CPU_CRASHED):
            raise HardwareError(f"simulated AVR stopped (state {state}) at PC 0x{self.pc:04X}")

    def run_for(self, seconds: float) -> None:
        """Advance simulated time by ``seconds``."""
        self.run_until(self.cycle + round(seconds * F_CPU_HZ))

    def run_until_message(
        self,
        predicate: Callable[[protocol.Received], bool],
        timeout_s: float = 0.5,
        step_s: float = 0.0005,
    ) -> protocol.Received:
        """Run until a decoded message satisfying ``predicate`` arrives (from now on).

        Raises:
            HardwareError: none within ``timeout_s`` of simulated time.
        """
        start = len(self.messages)
        deadline = self.cycle + round(timeout_s * F_CPU_HZ)
        while True:
            for _, received in self.messages[start:]:
                if predicate(received):
                    return received
            start = len(self.messages)
            if self.cycle >= deadline:
                raise HardwareError(f"no matching message within {timeout_s} s simulated")
            self.run_until(min(deadline, self.cycle + round(step_s * F_CPU_HZ)))

    def reset(self, cause: int = RESET_EXTERNAL) -> None:
        """Reset the core; ``cause`` is what the firmware finds in MCUSR (default: external, as
        the Uno's DTR line does when a port opens; ``RESET_BROWN_OUT`` for a sagging supply)."""
        with self._lock:
            handle = self._handle()
            self._record("reset", value=cause)
            self._lib.mpsim_reset_with_cause(handle, cause)
            self._cycle = int(self._lib.mpsim_cycle(handle))
            # The harness drives the servo pins low at the reset (the chip tri-states them).
            self._drain()

    def eeprom(self, offset: int = 0, size: int = 1024) -> bytes:
        """The EEPROM bytes ``offset .. offset + size`` (0xFF where never written)."""
        _check_eeprom_range(offset, size)
        buf = (ctypes.c_uint8 * size)()
        with self._lock:
            # (simavr 1.6 returns -1 from a successful read: the range is checked above instead)
            self._lib.mpsim_eeprom(self._handle(), offset, buf, size, 0)
        return bytes(buf)

    def write_eeprom(self, data: bytes, offset: int = 0) -> None:
        """Set EEPROM bytes directly (a chip programmed beforehand; survives resets)."""
        _check_eeprom_range(offset, len(data))
        buf = (ctypes.c_uint8 * len(data)).from_buffer_copy(data)
        with self._lock:
            self._record("eeprom", data, offset)
            self._lib.mpsim_eeprom(self._handle(), offset, buf, len(data), 1)

    # --- UART ---------------------------------------------------------------------------------

    def write(self, data: bytes) -> None:
        """Queue bytes for the firmware's UART; they enter as the simulated UART allows."""
        with self._lock:
            self._record("write", data)
            n = self._lib.mpsim_uart_write(self._handle(), bytes(data), len(data))
        if n != len(data):
            raise HardwareError(f"simulator input queue full: {len(data) - n} bytes refused")

    def send(self, message: protocol.Message, tag: int) -> None:
        """Encode and queue one message."""
        self.write(protocol.encode_message(message, tag))

    def request(
        self, message: protocol.Message, tag: int, timeout_s: float = 0.05
    ) -> protocol.Message:
        """Send ``message`` and run until the reply with ``tag`` arrives; returns the reply."""
        self.send(message, tag)
        return self.run_until_message(lambda r: r.tag == tag, timeout_s).message

    @property
    def pending_input(self) -> int:
        """Bytes written but not yet taken by the simulated UART."""
        with self._lock:
            return int(self._lib.mpsim_uart_pending(self._handle()))

    @property
    def last_input_cycle(self) -> int:
        """Cycle at which the last written byte entered the simulated UART."""
        with self._lock:
            return int(self._lib.mpsim_uart_last_input_cycle(self._handle()))

    def drop_pending_input(self) -> None:
        with self._lock:
            self._record("drop")
            self._lib.mpsim_uart_drop_pending(self._handle())

    @property
    def resets(self) -> int:
        """Core resets since power-on (an external reset or a watchdog reset adds one)."""
        with self._lock:
            return int(self._lib.mpsim_resets(self._handle()))

    @property
    def pc(self) -> int:
        with self._lock:
            return int(self._lib.mpsim_pc(self._handle()))

    def take_output(self, start: int = 0) -> bytes:
        """UART output bytes from index ``start`` of :attr:`output`."""
        with self._lock:
            return bytes(b.value for b in self.output[start:])

    # --- pins ---------------------------------------------------------------------------------

    def pulses(self, channel: int | None = None, since_cycle: int = 0) -> list[Pulse]:
        """Complete pulses (rise and fall seen) whose rising edge is at or after ``since_cycle``."""
        with self._lock:
            edges = list(self.edges)
        rise: dict[int, int] = {}
        out: list[Pulse] = []
        for e in edges:
            if channel is not None and e.channel != channel:
                continue
            if e.level:
                rise[e.channel] = e.cycle
            elif e.channel in rise:
                start = rise.pop(e.channel)
                if start >= since_cycle:
                    out.append(Pulse(e.channel, start, e.cycle))
        return out

    def levels(self) -> tuple[int, ...]:
        """Current level of each servo pin."""
        with self._lock:
            return tuple(self._levels)

    def _drain(self) -> None:
        h = self._handle()
        while True:
            n = self._lib.mpsim_uart_read(h, self._out_bytes, self._out_cycles, self._BUF)
            for i in range(n):
                cyc = int(self._out_cycles[i])
                value = int(self._out_bytes[i])
                self.output.append(OutputByte(cyc, value))
                try:
                    msg = self._decoder.feed(value)
                except protocol.ProtocolError as exc:
                    self.decode_errors.append((cyc, exc))
                    continue
                if msg is not None:
                    self.messages.append((cyc, msg))
            if n < self._BUF:
                break
        while True:
            n = self._lib.mpsim_edges(
                h, self._edge_cycles, self._edge_pins, self._edge_levels, self._BUF
            )
            for i in range(n):
                e = Edge(int(self._edge_cycles[i]), int(self._edge_pins[i]), self._edge_levels[i])
                self._levels[e.channel] = e.level
                self.edges.append(e)
            if n < self._BUF:
                break
        if self._lib.mpsim_lost(h):
            raise HardwareError("simulator trace buffers overflowed: run in shorter steps")


@dataclass(frozen=True)
class PulseAnomaly:
    """A pulse no command explains: its width is more than the tolerance off every width the
    host commanded for its channel, or it was cut by a reset and is still longer than them all."""

    pulse: Pulse
    cut_by_reset: bool
    nearest_commanded_us: float | None


def commanded_widths(inputs: list[InputEvent]) -> dict[int, set[int]]:
    """The pulse widths (us) per channel that the host's frames in ``inputs`` asked for (pulses,
    stop pulses, queued segments), decoded as the firmware would."""
    decoder = protocol.MessageDecoder()
    out: dict[int, set[int]] = {ch: set() for ch in range(SERVO_CHANNELS)}
    for event in inputs:
        if event.kind == "reset":
            decoder = protocol.MessageDecoder()
        if event.kind != "write":
            continue
        for byte in event.data:
            try:
                received = decoder.feed(byte)
            except protocol.ProtocolError:
                continue
            if received is not None and isinstance(
                received.message, protocol.SetPulses | protocol.QueueSegment
            ):
                for ch, width in enumerate(received.message.pulse_us):
                    out[ch].add(int(width))
    return out


def audit_pulses(
    edges: list[Edge],
    inputs: list[InputEvent],
    tolerance_us: float = 3.0,
    also_us: dict[int, set[int]] | None = None,
) -> list[PulseAnomaly]:
    """Every complete pulse in ``edges`` that no commanded width explains (see
    :class:`PulseAnomaly`). ``also_us``: widths commanded otherwise (stop pulses already in
    the EEPROM). A pulse cut short by a reset is fine; one a reset made *longer* is not."""
    widths = commanded_widths(inputs)
    for ch, extra in (also_us or {}).items():
        widths[ch] |= extra
    reset_cycles = {e.cycle for e in inputs if e.kind == "reset"}
    rise: dict[int, int] = {}
    out: list[PulseAnomaly] = []
    for e in edges:
        if e.level:
            rise[e.channel] = e.cycle
            continue
        if e.channel not in rise:
            continue
        pulse = Pulse(e.channel, rise.pop(e.channel), e.cycle)
        known = widths[e.channel]
        nearest = min(known, key=lambda w: abs(w - pulse.width_us)) if known else None
        cut = e.cycle in reset_cycles
        if cut:
            ok = bool(known) and pulse.width_us <= max(known) + tolerance_us
        else:
            ok = nearest is not None and abs(pulse.width_us - nearest) <= tolerance_us
        if not ok:
            out.append(PulseAnomaly(pulse, cut, None if nearest is None else float(nearest)))
    return out


FAULT_KINDS = ("reset", "brownout", "cut-link", "garbage")
#: Bytes of line noise a "garbage" fault sends each way.
GARBAGE_BYTES = 48


@dataclass(frozen=True)
class FaultRecord:
    """A fault the bridge injected: kind, simulated time (s) and ``time.monotonic()`` then."""

    kind: str
    sim_time_s: float
    wall_time: float


class PtyBridge:
    """Connect a :class:`SimulatedUno` to a pseudo-terminal, in (approximately) real time.

    ``port`` is the slave device name to open with pyserial. A background thread advances the
    simulation in ``step_s`` slices paced to the wall clock (``speed`` = simulated seconds per
    wall-clock second, capped by what the machine manages), forwards bytes both ways and keeps
    recording pin edges in the shared :class:`SimulatedUno`.

    With ``reset_on_open`` the simulated Uno is reset each time a client opens the port (after
    ``boot_delay_s`` of wall-clock time, like the bootloader), as a real Uno is by DTR, so a
    host that waits for the ``READY`` banner sees one. :meth:`cut_link` stops all traffic both
    ways (a pulled cable) while the firmware keeps running.

    ``hold_s`` (simulated seconds, None: no hold) stops simulated time at that instant until it is
    cleared, while bytes keep arriving (they are read by the firmware after the hold): a test's
    simulated person "presses a key" at an exact simulated instant however late its thread runs.
    After a hold the pacing starts again from the held instant.

    ``max_lag_s`` (None: no limit) bounds how far simulated time may fall behind its pace before
    the lag is given up: a bridge thread starved of CPU (a loaded machine) then resumes at
    ``speed`` from where it is instead of running flat out to catch up. A real board's clock
    never runs faster than the wall clock, and a host that times its requests by the wall clock
    is right to count on that: with catch-up, a 0.1 s window could pass in 30 ms of wall time
    after a stall, and the host's next window arrived "late" on a board that had raced.
    Without catch-up a starved simulator is a board that ran slow, as ``speed`` < 1 is.
    """

    def __init__(
        self,
        sim: SimulatedUno,
        *,
        reset_on_open: bool = True,
        boot_delay_s: float = 0.05,
        speed: float = 1.0,
        step_s: float = 0.002,
        max_lag_s: float | None = None,
    ) -> None:
        if max_lag_s is not None and not (is_finite_number(max_lag_s) and max_lag_s > 0):
            raise InvalidValueError("max_lag_s", max_lag_s, "None or a number of seconds > 0")
        self.max_lag_s = max_lag_s
        self.sim = sim
        self.reset_on_open = reset_on_open
        self.boot_delay_s = boot_delay_s
        self.speed = speed
        self.step_s = step_s
        master, slave = os.openpty()
        tty.setraw(slave)
        self.port = os.ttyname(slave)
        # Closing our slave end lets the master see EIO until a client opens the port.
        os.close(slave)
        os.set_blocking(master, False)
        self._master = master
        self._stop = threading.Event()
        self._link_up = threading.Event()
        self._link_up.set()
        self._thread: threading.Thread | None = None
        self.connected = False
        self.opens = 0
        self.error: BaseException | None = None
        self._sent = len(sim.output)
        #: Called in the bridge thread after every step (a servo model reading the edges).
        self.on_step: Callable[[], None] | None = None
        #: Called once by :meth:`stop` after the thread has ended (a trace file is closed).
        self.on_stop: Callable[[], None] | None = None
        #: Called with a line of text for each client open/close and fault.
        self.on_report: Callable[[str], None] | None = None
        #: Drop output bytes once forwarded and all but the latest decoded messages (a long run).
        self.trim_history = False
        self.faults_fired: list[FaultRecord] = []
        self._faults: list[tuple[str, float]] = []
        self._fired: set[int] = set()
        self._motion_at: float | None = None
        self._decoder_in = protocol.MessageDecoder()
        #: Do not run simulated time past this instant (s) while set; see the class docstring.
        self.hold_s: float | None = None
        #: Draws the bytes of "garbage" faults (seeded: a soak replays).
        self.garbage_rng = random.Random(0)

    def __enter__(self) -> PtyBridge:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="PtyBridge", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the thread and close the pty (the simulator stays usable)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
            if self.on_stop is not None:
                self.on_stop()
        if self._master >= 0:
            os.close(self._master)
            self._master = -1

    def cut_link(self) -> None:
        """Drop every byte in both directions from now on (the cable is pulled)."""
        self._link_up.clear()

    def restore_link(self) -> None:
        self._link_up.set()

    def _read_master(self) -> bytes | None:
        """Bytes from the client; None while no client has the port open."""
        try:
            return os.read(self._master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                return None
            raise

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # reported to the test through .error
            self.error = exc

    def _loop(self) -> None:
        sim = self.sim
        wall0 = time.monotonic()
        sim0 = sim.time_s
        reset_at: float | None = None
        held = False
        while not self._stop.is_set():
            data = self._read_master()
            if data is None:
                if self.connected:
                    self.connected = False
                    sim.drop_pending_input()
                    self._session_closed()
            else:
                if not self.connected:
                    self.connected = True
                    self.opens += 1
                    self._session_opened()
                    if self.reset_on_open:
                        reset_at = time.monotonic() + self.boot_delay_s
                if data and self._link_up.is_set() and reset_at is None:
                    self._sniff(data)
                    sim.write(data)
            if reset_at is not None and time.monotonic() >= reset_at:
                sim.reset()
                reset_at = None
                with sim._lock:
                    self._sent = len(sim.output)
            self._fire_faults()
            # Pace simulated time to the wall clock; never run more than one step at once.
            target_s = sim0 + (time.monotonic() - wall0) * self.speed
            now_s = sim.time_s
            hold_s = self.hold_s
            reached = False
            if hold_s is not None and hold_s <= target_s:
                reached = hold_s - now_s < 1.0 / F_CPU_HZ  # to one cycle
                held = held or reached
                target_s = now_s if reached else hold_s
            elif held:  # released: go on at the pacing speed from the held instant
                held = False
                wall0, sim0 = time.monotonic(), now_s
                target_s = now_s
            elif self.max_lag_s is not None and target_s - now_s > self.max_lag_s * self.speed:
                # Starved: give the lag up (see the class docstring), keep one lag's worth.
                wall0 = time.monotonic() - self.max_lag_s
                sim0 = now_s
                target_s = now_s + self.max_lag_s * self.speed
            if now_s < target_s:
                sim.run_for(min(self.step_s, target_s - now_s))
            elif reached:
                time.sleep(self.step_s / self.speed)
            else:
                time.sleep(min(self.step_s, (now_s - target_s) / self.speed))
            out = sim.take_output(self._sent)
            self._sent += len(out)
            if out and self.connected and self._link_up.is_set() and reset_at is None:
                try:
                    os.write(self._master, out)
                except OSError as exc:
                    if exc.errno != errno.EIO:
                        raise
            if self.on_step is not None:
                self.on_step()
            if self.trim_history:
                with sim._lock:
                    del sim.output[: self._sent]
                    self._sent = 0
                    del sim.messages[:-64]

    # --- fault injection ------------------------------------------------------------------------

    def schedule_fault(self, kind: str, after_s: float) -> None:
        """Inject a fault ``after_s`` simulated seconds after the client first tells a wheel to
        move (the first START or SET_PULSES since it opened the port); once per opening.

        ``kind``: "reset" (the reset button: MCUSR external), "brownout" (the supply sagged:
        MCUSR brown-out), "cut-link" (the cable pulled until the client closes the port),
        "garbage" (line noise: ``GARBAGE_BYTES`` random bytes, zeros among them, each way).
        """
        if kind not in FAULT_KINDS:
            raise InvalidValueError("fault", kind, ", ".join(FAULT_KINDS))
        if not (isinstance(after_s, int | float) and math.isfinite(after_s) and after_s >= 0):
            raise InvalidValueError(f"{kind} after", after_s, "a time >= 0 s")
        self._faults.append((kind, float(after_s)))

    def clear_faults(self) -> None:
        """Forget the scheduled faults (a soak schedules new ones for each opening)."""
        self._faults = []
        self._fired = set()

    def _session_opened(self) -> None:
        self._decoder_in = protocol.MessageDecoder()
        self._motion_at = None
        self._fired = set()
        self._link_up.set()
        self._report(f"client opened {self.port}")

    def _session_closed(self) -> None:
        self._motion_at = None  # faults not yet fired are for the next opening
        self._report(f"client closed {self.port}")

    def _sniff(self, data: bytes) -> None:
        """Watch the client's frames for the first command that moves a wheel."""
        if self._motion_at is not None or not self._faults:
            return
        for byte in data:
            try:
                msg = self._decoder_in.feed(byte)
            except protocol.ProtocolError:
                continue
            if msg is not None and isinstance(msg.message, protocol.Start | protocol.SetPulses):
                if not isinstance(msg.message, protocol.SetStopPulses | protocol.StoreStopPulses):
                    self._motion_at = self.sim.time_s
                    return

    def _fire_faults(self) -> None:
        if self._motion_at is None:
            return
        now = self.sim.time_s
        for index, (kind, after_s) in enumerate(self._faults):
            if index in self._fired or now < self._motion_at + after_s:
                continue
            self._fired.add(index)
            if kind == "cut-link":
                self.cut_link()
            elif kind == "garbage":
                self._line_noise()
            else:
                self.sim.reset(RESET_BROWN_OUT if kind == "brownout" else RESET_EXTERNAL)
            record = FaultRecord(kind, now, time.monotonic())
            self.faults_fired.append(record)
            self._report(f"fault: {kind} at {now - self._motion_at:.3f} s after the first motion")

    def _line_noise(self) -> None:
        rng = self.garbage_rng
        to_board = bytes(rng.randrange(256) for _ in range(GARBAGE_BYTES))
        to_host = bytes(rng.randrange(256) for _ in range(GARBAGE_BYTES))
        if self._link_up.is_set():
            self.sim.write(to_board)
            if self.connected:
                try:
                    os.write(self._master, to_host)
                except OSError as exc:
                    if exc.errno != errno.EIO:
                        raise

    def _report(self, text: str) -> None:
        if self.on_report is not None:
            self.on_report(text)
