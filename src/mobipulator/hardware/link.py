"""The serial link to the firmware: request/reply with tags, bounded retries, a frame log.

``Link`` speaks docs/PROTOCOL.md over any byte port with pyserial's interface (``read(n)`` that
returns within its timeout, ``write``, ``close``; ``serial.Serial`` or a pty opened with pyserial).
Every frame sent and received is written to an optional ``FrameLog`` (JSON lines, flushed line by
line). Nothing blocks without a deadline: every read has a timeout and every request a bounded
number of attempts.

Resets: after ``connect`` the link watches for the board resetting under it (a brown-out, the
reset button, a watchdog reset, a second program opening the port): a ``READY`` banner, a
``HELLO_REPLY``/``STATUS_REPLY``/``EVENT`` whose board time is earlier than the last one seen. The
request in progress then raises
``BoardResetError`` at once, without waiting for its reply or retrying.

Feeding the watchdog: the board stops every servo when no good frame has arrived for its
watchdog timeout (250 ms by default, or what ``SET_WATCHDOG`` set), and a request whose reply was
lost waits ``reply_timeout_s`` (0.25 s) before it is sent again. So while a request waits, the link
sends a ``HEARTBEAT`` whenever it has written nothing for ``FEED_SHARE`` of the watchdog timeout
(its ACK is ignored): a lost reply never leaves the board without a frame for longer than that.

Retries: a request whose reply does not come within ``reply_timeout_s``, or that is answered by a
framing ``NACK`` (the firmware saw a damaged frame: BAD_COBS, TOO_SHORT, BAD_CRC, OVERSIZE), is sent
again, up to ``attempts`` times. A reply that comes late, during a later attempt, is the answer
too (the board did what was asked), and every attempt reads once more after its deadline (a
loaded host may not have been scheduled while the reply arrived). ``QUEUE_SEGMENT`` is the one
request that is not idempotent: before it is re-sent, the caller's ``verify`` hook (see
``driver``) asks the board whether it already took the segment.

Threads: one request at a time (a second thread's request waits for the first one's reply), but
:meth:`Link.send_now` writes a frame at once from any thread, between the frames of a request
under way: a STOP asked for while another thread waits for its reply reaches the board without
waiting for that reply (whose thread still reads it; the STOP's own ACK is dropped as a reply
nobody waits for). Every frame is written whole under one write lock, after :attr:`Link.gate`
had its say: a caller that STOPs from one thread refuses, in the gate, every frame that would
start the wheels, so none can follow its STOP on the wire (the console's Stop does this).
"""

from __future__ import annotations

import errno
import json
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any, Protocol

from mobipulator.errors import HardwareError, ProtocolError
from mobipulator.hardware import protocol as p

BAUD_RATE = 115_200
#: The board's link watchdog after a reset, ms (the firmware's MP_WATCHDOG_DEFAULT_MS).
BOARD_WATCHDOG_DEFAULT_MS = 250
#: While a request waits for its reply, a HEARTBEAT goes out once the link has been silent for
#: this share of the board's watchdog timeout: a lost reply (line noise) makes the host wait
#: its whole reply timeout, 0.25 s, which is the watchdog's default period itself.
FEED_SHARE = 0.4
FRAMING_ERRORS = frozenset(
    {p.ErrorCode.BAD_COBS, p.ErrorCode.TOO_SHORT, p.ErrorCode.BAD_CRC, p.ErrorCode.OVERSIZE}
)


@dataclass(frozen=True)
class BoardReset:
    """A reset of the board noticed by the link.

    Attributes:
        evidence: what showed it ("READY banner", "board time went back from 1234 to 3 ms", ...).
        reset_cause: MCUSR bits from the READY or HELLO_REPLY (None if neither was seen).
        noticed_at: ``time.monotonic()`` when the link noticed it.
    """

    evidence: str
    reset_cause: int | None
    noticed_at: float

    def describe(self) -> str:
        cause = (
            "cause not reported yet"
            if self.reset_cause is None
            else p.reset_cause_text(self.reset_cause)
        )
        return f"the board reset ({cause}; seen as {self.evidence})"


class BoardResetError(HardwareError):
    """The board reset while a request was in progress; ``reset`` says how it was noticed."""

    def __init__(self, reset: BoardReset, during: str) -> None:
        self.reset = reset
        super().__init__(f"{reset.describe()} during {during}")


class BytePort(Protocol):
    """The part of pyserial's ``Serial`` the link uses."""

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def close(self) -> None: ...


def port_holders(port: str) -> list[tuple[int, str]]:
    """Processes that have ``port`` open, as (pid, command line), if the OS tells (Linux /proc;
    only the processes this user may inspect). Empty when nothing is known."""
    try:
        target = os.path.realpath(port)
    except OSError:
        return []
    proc = Path("/proc")
    if not proc.is_dir():
        return []
    out: list[tuple[int, str]] = []
    me = os.getpid()
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fds = list((entry / "fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(fd) == target:
                    raw = (entry / "cmdline").read_bytes()
                    cmd = raw.replace(b"\0", b" ").decode(errors="replace").strip()
                    if int(entry.name) == me:
                        cmd = f"this process ({cmd})"
                    out.append((int(entry.name), cmd or "?"))
                    break
            except OSError:
                continue
    return sorted(out)


def _busy_message(port: str) -> str:
    holders = port_holders(port)
    if not holders:
        return (
            f"serial port {port!r} is in use by another program (the OS does not say which): "
            "close it (another mobipulator command, a serial monitor, ModemManager) and retry"
        )
    who = "; ".join(f"pid {pid}: {cmd[:80]}" for pid, cmd in holders[:3])
    return f"serial port {port!r} is in use by {who}: close that program and retry"


def open_serial_port(port: str, read_timeout_s: float = 0.01) -> BytePort:
    """Open ``port`` (a device path such as /dev/ttyACM0, a pty, or a pyserial URL) at 115200 8N1,
    exclusively: a second program opening it (with pyserial's ``exclusive``, i.e. ``flock``) is
    refused instead of stealing bytes from a run.

    Raises:
        HardwareError: pyserial is missing, the port is busy (naming the process holding it when
            the OS tells) or cannot be opened.
    """
    try:
        import serial
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise HardwareError(
            "pyserial is needed to talk to the robot: pip install 'mobipulator[hardware]'"
        ) from exc
    try:
        port_obj: BytePort = serial.serial_for_url(
            port, baudrate=BAUD_RATE, timeout=read_timeout_s, write_timeout=1.0, exclusive=True
        )
    except (serial.SerialException, OSError, ValueError) as exc:
        code = getattr(exc, "errno", None)
        if code in (errno.EAGAIN, errno.EBUSY) or "exclusively lock" in str(exc):
            raise HardwareError(_busy_message(port)) from exc
        raise HardwareError(f"cannot open serial port {port!r}: {exc}") from exc
    return port_obj


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    return value


class FrameLog:
    """Time-stamped JSON-lines log of the link, one object per line, flushed as it is written.

    Each line has ``t`` (Unix time, s), ``dt`` (s since the log was opened, monotonic clock) and
    ``dir``: "tx" / "rx" for a frame (with ``raw``: the bytes on the wire in hex, ``type``, ``tag``,
    ``fields``), "rx" with ``error`` for bytes that did not decode, or "note" with ``text``.
    """

    def __init__(self, stream: IO[str], *, close: bool = False) -> None:
        self._stream = stream
        self._close = close
        self._t0 = time.monotonic()
        self._lock = threading.Lock()

    @classmethod
    def open(cls, path: str | Path) -> FrameLog:
        """Append to the file at ``path`` (created if missing)."""
        return cls(Path(path).open("a", encoding="utf-8"), close=True)

    def write(self, record: dict[str, Any]) -> None:
        line = {"t": round(time.time(), 6), "dt": round(time.monotonic() - self._t0, 6), **record}
        with self._lock:
            self._stream.write(json.dumps(_jsonable(line)) + "\n")
            self._stream.flush()

    def frame(self, direction: str, raw: bytes, received: p.Received | None) -> None:
        record: dict[str, Any] = {"dir": direction, "raw": raw.hex()}
        if received is not None:
            msg = received.message
            record["type"] = msg.TYPE.name
            record["tag"] = received.tag
            record["fields"] = asdict(msg)
        self.write(record)

    def error(self, raw: bytes, error: Exception) -> None:
        self.write({"dir": "rx", "raw": raw.hex(), "error": str(error)})

    def note(self, text: str) -> None:
        self.write({"dir": "note", "text": text})

    def close(self) -> None:
        if self._close:
            self._stream.close()


@dataclass(frozen=True)
class LinkSettings:
    """Timeouts and retry bounds of the link (seconds, counts).

    Attributes:
        ready_timeout_s: how long to wait for the READY banner after opening (a real Uno resets
            on open and its bootloader takes 0.5-2 s).
        reply_timeout_s: how long to wait for the reply to one request.
        attempts: how many times a request is sent before the link gives up.
        busy_timeout_s: how long a request waits for another thread's request to end (one
            request, its retries and their checks take a few seconds at most: a link held
            longer is stuck, and the waiting request fails instead of waiting with it).
    """

    ready_timeout_s: float = 3.0
    reply_timeout_s: float = 0.25
    attempts: int = 4
    busy_timeout_s: float = 30.0


class Link:
    """Requests and replies over a ``BytePort``; thread-safe (one request at a time).

    Unsolicited ``EVENT`` and ``READY`` messages are kept in ``events`` (and given to ``on_event``).
    """

    def __init__(
        self,
        port: BytePort,
        *,
        settings: LinkSettings = LinkSettings(),
        log: FrameLog | None = None,
        on_event: Callable[[p.Received], None] | None = None,
    ) -> None:
        self.port = port
        self.settings = settings
        self.log = log
        self.on_event = on_event
        self.events: list[p.Received] = []
        self.hello: p.HelloReply | None = None
        self._decoder = p.MessageDecoder()
        self._raw = bytearray()
        self._tag = 0
        self._lock = threading.RLock()
        # Held while a frame is given a tag or written (see send_now): frames never interleave.
        self._tx_lock = threading.RLock()
        #: Called with each message under the write lock just before its frame is written; it
        #: may raise to refuse the frame (nothing is written, the request raises its error).
        self.gate: Callable[[p.Message], None] | None = None
        self.framing_errors = 0
        #: Resets noticed since ``connect`` (oldest first).
        self.resets: list[BoardReset] = []
        #: The latest board time seen (ms since its boot), from any reply or event.
        self.board_time_ms: int | None = None
        self._watch_resets = False
        #: [s] the longest the link stays silent while a request waits (see the module
        #: docstring); follows SET_WATCHDOG, never longer than for the board's default.
        self.feed_s = FEED_SHARE * BOARD_WATCHDOG_DEFAULT_MS / 1000.0
        #: HEARTBEATs sent while a request waited.
        self.feeds = 0
        self._last_tx = time.monotonic()

    # -- bytes --------------------------------------------------------------------------------

    def _read_messages(self) -> list[p.Received]:
        """Read what the port has (waiting at most its read timeout) and decode it."""
        try:
            data = self.port.read(256)
        except OSError as exc:
            raise HardwareError(f"serial port read failed: {exc}") from exc
        except Exception as exc:  # pyserial raises SerialException (an OSError subclass or not)
            raise HardwareError(f"serial port read failed: {exc}") from exc
        out: list[p.Received] = []
        for byte in data:
            self._raw.append(byte)
            try:
                msg = self._decoder.feed(byte)
            except ProtocolError as exc:
                self.framing_errors += 1
                if self.log:
                    self.log.error(bytes(self._raw), exc)
                self._raw.clear()
                continue
            if byte == p.DELIMITER:
                raw = bytes(self._raw)
                self._raw.clear()
                if msg is not None:
                    if self.log:
                        self.log.frame("rx", raw, msg)
                    out.append(msg)
        return out

    def _write(self, data: bytes, received: p.Received | None) -> None:
        with self._tx_lock:
            if received is not None and self.gate is not None:
                self.gate(received.message)
            if self.log:
                self.log.frame("tx", data, received)
            try:
                self.port.write(data)
            except Exception as exc:
                raise HardwareError(f"serial port write failed: {exc}") from exc
            self._last_tx = time.monotonic()

    def _feed(self) -> None:
        """A HEARTBEAT if the link has been silent for ``feed_s`` (a request is waiting)."""
        if time.monotonic() - self._last_tx >= self.feed_s:
            beat = p.Heartbeat()
            tag = self.next_tag()
            self._write(p.encode_message(beat, tag), p.Received(tag, beat))
            self.feeds += 1

    def _note_reset(self, evidence: str, cause: int | None) -> None:
        reset = BoardReset(evidence, cause, time.monotonic())
        self.resets.append(reset)
        if self.log:
            self.log.note(reset.describe())

    def _watch(self, m: p.Received) -> None:
        """Notice a reset from one received message (in arrival order)."""
        msg = m.message
        if isinstance(msg, p.Ready):
            if self._watch_resets:
                self._note_reset("a READY banner", msg.reset_cause)
            self.board_time_ms = msg.time_ms
            return
        now: int | None = None
        if isinstance(msg, p.HelloReply | p.Status | p.Event):
            now = msg.time_ms
        if now is None:
            return
        last = self.board_time_ms
        if self._watch_resets and last is not None and now < last:
            cause = msg.reset_cause if isinstance(msg, p.HelloReply) else None
            self._note_reset(f"board time going back from {last} to {now} ms", cause)
        self.board_time_ms = now

    def _dispatch(self, messages: list[p.Received]) -> list[p.Received]:
        """Take unsolicited messages out of ``messages``; return the rest."""
        rest = []
        for m in messages:
            self._watch(m)
            if isinstance(m.message, p.Event | p.Ready):
                self.events.append(m)
                if self.on_event is not None:
                    self.on_event(m)
            else:
                rest.append(m)
        return rest

    def poll(self) -> None:
        """Read and dispatch whatever has arrived (for events while nothing is requested)."""
        with self._lock:
            # Replies to requests that already gave up are of no use: only events are kept.
            self._dispatch(self._read_messages())

    def next_tag(self) -> int:
        with self._tx_lock:
            self._tag = self._tag % 255 + 1
            return self._tag

    def send_now(self, message: p.Message) -> int:
        """Write ``message`` at once from any thread, without waiting for a request under way
        (it goes out between that request's frames; see the module docstring) and without
        waiting for a reply; its tag. For STOP: a request that waits for its reply must not
        hold the wheels' stop back by a round trip. The sender confirms it by a request of
        its own (``driver.stop_and_confirm``): this frame could be lost to line noise.

        Raises:
            HardwareError: the port failed; or what :attr:`gate` raised for ``message``.
        """
        tag = self.next_tag()
        self._write(p.encode_message(message, tag), p.Received(tag, message))
        return tag

    # -- requests -----------------------------------------------------------------------------

    def request(
        self,
        message: p.Message,
        *,
        verify: Callable[[], p.Status | None] | None = None,
        allow_nack: frozenset[p.ErrorCode] = frozenset(),
    ) -> p.Ack | p.Nack | p.HelloReply | p.Status:
        """Send ``message`` and return its reply (``ACK``, ``HELLO_REPLY`` or ``STATUS_REPLY``).

        Args:
            message: a host-to-device message.
            verify: called before a re-send; if it returns a ``Status`` the request already
                reached the board (its reply was lost) and that status is returned instead.
            allow_nack: NACK codes returned to the caller instead of raised (QUEUE_FULL: busy).

        Raises:
            ProtocolError: the board refused the request with a NACK not in ``allow_nack``.
            HardwareError: no reply after ``settings.attempts`` attempts, or the port failed.
        """
        if not self._lock.acquire(timeout=self.settings.busy_timeout_s):
            raise HardwareError(
                f"{message.TYPE.name}: the link has been busy with another request for more "
                f"than {self.settings.busy_timeout_s:g} s"
            )
        try:
            return self._request(message, verify, allow_nack)
        finally:
            self._lock.release()

    def _request(
        self,
        message: p.Message,
        verify: Callable[[], p.Status | None] | None,
        allow_nack: frozenset[p.ErrorCode],
    ) -> p.Ack | p.Nack | p.HelloReply | p.Status:
        resets_before = len(self.resets)
        last_problem = "no reply"
        tags: set[int] = set()  # of this request's attempts
        for attempt in range(self.settings.attempts):
            if attempt > 0 and verify is not None:
                done = verify()
                if done is not None:
                    if self.log:
                        self.log.note(f"{message.TYPE.name} had reached the board")
                    return done
            tag = self.next_tag()
            tags.add(tag)
            self._write(p.encode_message(message, tag), p.Received(tag, message))
            framing_nacks = 0
            deadline = time.monotonic() + self.settings.reply_timeout_s
            # At least one read after the deadline: a reply that came while this thread was
            # not scheduled (a loaded machine) is read, not taken for a lost one.
            while True:
                self._feed()
                got = self._dispatch(self._read_messages())
                if len(self.resets) > resets_before:
                    raise BoardResetError(self.resets[-1], message.TYPE.name)
                for m in got:
                    reply = m.message
                    if isinstance(reply, p.Nack) and m.tag == 0:
                        code = reply.error_code
                        if code in FRAMING_ERRORS:
                            framing_nacks += 1
                            last_problem = f"framing NACK {code.name if code else reply.error}"
                            # Wait a little for our own reply (the NACK may be for noise),
                            # then re-send.
                            deadline = min(deadline, time.monotonic() + 0.05)
                        continue
                    if m.tag not in tags:
                        continue  # a reply to an earlier request that gave up
                    # (A late reply to an earlier attempt of this one is its answer too: the
                    # board did what was asked; QUEUE_SEGMENT's re-send is verified first.)
                    if isinstance(reply, p.Nack):
                        code = reply.error_code
                        if code in allow_nack:
                            return reply
                        raise ProtocolError(
                            f"{message.TYPE.name} refused: NACK "
                            f"{code.name if code else reply.error} (detail {reply.detail})"
                        )
                    if isinstance(reply, p.Ack | p.HelloReply | p.Status):
                        if isinstance(message, p.SetWatchdog) and isinstance(reply, p.Ack):
                            ms = min(message.timeout_ms, BOARD_WATCHDOG_DEFAULT_MS)
                            self.feed_s = FEED_SHARE * ms / 1000.0
                        return reply
                if time.monotonic() >= deadline:
                    break
            if self.log:
                self.log.note(
                    f"{message.TYPE.name} attempt {attempt + 1}: {last_problem}; "
                    f"{'retrying' if attempt + 1 < self.settings.attempts else 'giving up'}"
                )
        raise HardwareError(
            f"{message.TYPE.name}: {last_problem} after {self.settings.attempts} attempts "
            f"({self.settings.reply_timeout_s:g} s each)"
        )

    def ack(self, message: p.Message, **kw: Any) -> p.Ack | p.Nack | p.Status:
        """Send a request answered by ``ACK`` (or a NACK in ``allow_nack``, or a verify status)."""
        reply = self.request(message, **kw)
        if not isinstance(reply, p.Ack | p.Nack | p.Status):
            raise ProtocolError(f"{message.TYPE.name}: expected ACK, got {reply.TYPE.name}")
        return reply

    def status(self) -> p.Status:
        """Ask for ``STATUS_REPLY``."""
        reply = self.request(p.StatusRequest())
        if not isinstance(reply, p.Status):
            raise ProtocolError(f"STATUS: expected STATUS_REPLY, got {reply.TYPE.name}")
        return reply

    def query_hello(self) -> p.HelloReply:
        """Ask for the protocol and firmware versions."""
        reply = self.request(p.Hello())
        if not isinstance(reply, p.HelloReply):
            raise ProtocolError(f"HELLO: expected HELLO_REPLY, got {reply.TYPE.name}")
        return reply

    # -- start-up -----------------------------------------------------------------------------

    def connect(self) -> p.HelloReply:
        """Wait for the READY banner, then check the versions with HELLO.

        A board that did not reset on open (a pty, an Uno with auto-reset disabled) sends no
        banner: after ``ready_timeout_s`` the link asks HELLO anyway.

        Raises:
            HardwareError: no banner and no HELLO reply, or a protocol version other than 1.
        """
        deadline = time.monotonic() + self.settings.ready_timeout_s
        banner = None
        self._watch_resets = False
        while banner is None and time.monotonic() < deadline:
            for m in self._read_messages():
                self._watch(m)
                if isinstance(m.message, p.Ready):
                    banner = m.message
                    self.events.append(m)
                elif isinstance(m.message, p.Event):
                    self.events.append(m)
        if self.log:
            self.log.note(
                "READY banner received"
                if banner
                else f"no READY banner within {self.settings.ready_timeout_s:g} s; asking HELLO"
            )
        # A lone delimiter flushes whatever partial frame the firmware's parser holds.
        self._write(b"\x00", None)
        try:
            hello = self.query_hello()
        except HardwareError as exc:
            raise HardwareError(
                f"the robot did not answer: {'no READY banner and ' if banner is None else ''}"
                f"{exc}. Is the mobipulator firmware flashed (mobipulator firmware flash)?"
            ) from exc
        if hello.protocol_version != p.PROTOCOL_VERSION:
            raise HardwareError(
                f"firmware speaks protocol version {hello.protocol_version} (firmware "
                f"{hello.firmware_version}); this host speaks version {p.PROTOCOL_VERSION}: "
                "flash the firmware of this release (mobipulator firmware flash)"
            )
        if hello.channels != p.CHANNELS:
            raise HardwareError(f"firmware drives {hello.channels} servos; 4 are needed")
        self.hello = hello
        self.resets.clear()
        self._watch_resets = True
        return hello

    def take_resets(self) -> list[BoardReset]:
        """The resets noticed so far (then forgotten)."""
        with self._lock:
            out = list(self.resets)
            self.resets.clear()
            return out

    def close(self) -> None:
        try:
            self.port.close()
        finally:
            if self.log:
                self.log.note("port closed")

    @contextmanager
    def keepalive(
        self, interval_s: float = 0.1, until: Callable[[], bool] | None = None
    ) -> Iterator[Callable[[], None]]:
        """Send HEARTBEAT from a background thread inside the ``with`` block whenever the link
        has sent nothing for ``interval_s`` (and only while ``until()``, if given, is false: a
        run called off stops feeding the board's watchdog at once, whatever its own thread is
        doing).

        Yields a function that raises the heartbeat thread's error, if it had one (call it from
        the main thread to notice a dead link).
        """
        stop = threading.Event()
        failure: list[BaseException] = []

        def beat() -> None:
            wait = interval_s
            while not stop.wait(wait):
                if until is not None and until():
                    return
                # Any frame feeds the board's watchdog: while the caller's own requests keep
                # the link busy a HEARTBEAT would only make them wait for its reply.
                quiet = time.monotonic() - self._last_tx
                if quiet < interval_s:
                    wait = interval_s - quiet
                    continue
                wait = interval_s
                try:
                    self.ack(p.Heartbeat())
                except Exception as exc:
                    failure.append(exc)
                    return

        def check() -> None:
            if failure:
                raise HardwareError(f"heartbeat failed: {failure[0]}") from failure[0]

        thread = threading.Thread(target=beat, name="mobipulator-heartbeat", daemon=True)
        thread.start()
        try:
            yield check
        finally:
            stop.set()
            thread.join(timeout=2.0 + self.settings.reply_timeout_s * self.settings.attempts)
