"""Host side of the serial protocol in docs/PROTOCOL.md: COBS framing, CRC-16, typed messages.

A frame on the wire is ``COBS(type | tag | payload | crc_lo | crc_hi) 0x00``; the CRC is
CRC-16/CCITT-FALSE over type, tag and payload. Integers are little-endian. Pulse widths are in
microseconds (``pulse_us``), durations in milliseconds (``duration_ms``): the units of the wire.

The byte codes mirror ``firmware/src/protocol_constants.h``; a test checks that they agree.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import ClassVar

from mobipulator.errors import ProtocolError

PROTOCOL_VERSION = 2
DELIMITER = 0x00
MAX_PAYLOAD = 32
#: type + tag + payload + CRC.
MAX_DECODED = 2 + MAX_PAYLOAD + 2
#: COBS adds one byte per started 254 bytes.
MAX_ENCODED = MAX_DECODED + 1
MIN_DECODED = 4
CHANNELS = 4
PULSE_MIN_US = 500
PULSE_MAX_US = 2500
DURATION_MIN_MS = 1
DURATION_MAX_MS = 600_000
WATCHDOG_MIN_MS = 20
WATCHDOG_MAX_MS = 10_000
NO_SEQ = 0xFFFF
#: The stop-pulse band the firmware is built with by default (MP_STOP_MIN_US, MP_STOP_MAX_US):
#: stop pulses outside it are refused. HELLO_REPLY reports the band of the firmware in use.
STOP_MIN_US = 1300
STOP_MAX_US = 1700
#: MCUSR bits of HELLO_REPLY.reset_cause.
RESET_CAUSES = (
    (0x01, "power-on"),
    (0x02, "external reset (DTR or button)"),
    (0x04, "brown-out"),
    (0x08, "watchdog"),
)


class MsgType(enum.IntEnum):
    """Message type codes (first decoded byte of a frame)."""

    HELLO = 0x01
    SET_PULSES = 0x02
    QUEUE_SEGMENT = 0x03
    START = 0x04
    STOP = 0x05
    CLEAR = 0x06
    STATUS = 0x07
    HEARTBEAT = 0x08
    SET_WATCHDOG = 0x09
    SET_STOP_PULSES = 0x0A
    STORE_STOP_PULSES = 0x0B
    ACK = 0x80
    NACK = 0x81
    HELLO_REPLY = 0x82
    READY = 0x83
    STATUS_REPLY = 0x84
    EVENT = 0x85


class ErrorCode(enum.IntEnum):
    """``NACK`` error codes; 0x01-0x04 are framing errors, also raised by :class:`FrameDecoder`."""

    BAD_COBS = 0x01
    TOO_SHORT = 0x02
    BAD_CRC = 0x03
    OVERSIZE = 0x04
    UNKNOWN_TYPE = 0x05
    BAD_LENGTH = 0x06
    BAD_VALUE = 0x07
    QUEUE_FULL = 0x08
    BAD_STATE = 0x09
    EEPROM = 0x0A


class EventCode(enum.IntEnum):
    """``EVENT`` codes."""

    WATCHDOG_STOP = 1
    QUEUE_DONE = 2


class State(enum.IntEnum):
    """``STATUS_REPLY.state``."""

    IDLE = 0
    RUNNING = 1
    START_PENDING = 2


FLAG_WATCHDOG_TRIPPED = 0x01
FLAG_QUEUE_UNDERRUN = 0x02
FLAG_WATCHDOG_ARMED = 0x04
FLAG_OUTPUTS_OFF = 0x08
FLAG_STOPS_FROM_EEPROM = 0x10


def reset_cause_text(cause: int) -> str:
    """What the MCUSR bits of ``HELLO_REPLY.reset_cause`` say, in words."""
    names = [name for bit, name in RESET_CAUSES if cause & bit]
    if not names:
        return "cause unknown (the bootloader cleared it)"
    return " and ".join(names)


class FrameError(ProtocolError):
    """A frame that could not be decoded; ``code`` says why (one of the framing error codes)."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        self.code = code
        super().__init__(f"{code.name}: {message}")


# --- CRC and COBS -------------------------------------------------------------------------------


def crc16_ccitt_false(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR."""
    crc = 0xFFFF
    for byte in bytes(data):
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def cobs_encode(data: bytes | bytearray) -> bytes:
    """COBS-encode ``data`` (no delimiter appended); the result contains no zero byte."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes | bytearray) -> bytes:
    """Decode one COBS block (without its delimiter).

    Raises:
        FrameError: BAD_COBS if a code byte points past the end or a zero byte is present.
    """
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError(ErrorCode.BAD_COBS, f"zero byte inside a frame at offset {i}")
        end = i + code
        if end > n:
            raise FrameError(
                ErrorCode.BAD_COBS, f"code byte {code} at offset {i} runs past the end ({n})"
            )
        block = data[i + 1 : end]
        if 0 in block:
            raise FrameError(ErrorCode.BAD_COBS, f"zero byte inside a frame near offset {i}")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


# --- frames -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Frame:
    """A decoded frame whose CRC was good: ``type`` (not necessarily a known one), tag, payload."""

    type: int
    tag: int
    payload: bytes


def _check_byte(field: str, value: int) -> int:
    if not isinstance(value, int) or not 0 <= value <= 255:
        raise ProtocolError(f"{field} = {value!r}: expected an integer in 0..255")
    return value


def encode_frame(msg_type: int, tag: int, payload: bytes = b"") -> bytes:
    """The bytes on the wire for one frame, delimiter included."""
    _check_byte("type", msg_type)
    _check_byte("tag", tag)
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(
            f"payload length = {len(payload)}: expected at most {MAX_PAYLOAD} bytes"
        )
    body = bytes([msg_type, tag]) + bytes(payload)
    body += struct.pack("<H", crc16_ccitt_false(body))
    return cobs_encode(body) + b"\x00"


def decode_frame_body(encoded: bytes | bytearray) -> Frame:
    """Decode the bytes between two delimiters (must not be empty).

    Raises:
        FrameError: OVERSIZE, BAD_COBS, TOO_SHORT or BAD_CRC, checked in that order (the order
            the firmware checks them in).
    """
    if len(encoded) > MAX_ENCODED:
        raise FrameError(
            ErrorCode.OVERSIZE, f"{len(encoded)} encoded bytes, at most {MAX_ENCODED} accepted"
        )
    body = cobs_decode(encoded)
    if len(body) < MIN_DECODED:
        raise FrameError(
            ErrorCode.TOO_SHORT, f"{len(body)} decoded bytes, at least {MIN_DECODED} needed"
        )
    (crc_rx,) = struct.unpack_from("<H", body, len(body) - 2)
    crc = crc16_ccitt_false(body[:-2])
    if crc != crc_rx:
        raise FrameError(ErrorCode.BAD_CRC, f"CRC 0x{crc_rx:04X} received, 0x{crc:04X} computed")
    return Frame(type=body[0], tag=body[1], payload=bytes(body[2:-2]))


class FrameDecoder:
    """Byte-at-a-time frame decoder with the firmware's resynchronisation rules.

    Bytes are collected up to the ``0x00`` delimiter; more than ``MAX_ENCODED`` bytes make the
    frame oversized (the rest is discarded up to the delimiter). Empty frames are ignored.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.frames_ok = 0
        self.frames_bad = 0

    def reset(self) -> None:
        """Forget a partly received frame."""
        self._buf.clear()
        self._overflow = False

    def feed(self, byte: int) -> Frame | None:
        """Take one byte; return a frame when its delimiter arrives.

        Raises:
            FrameError: on the delimiter of a damaged frame; the decoder is already resynchronised,
                so the caller may keep feeding.
        """
        if byte != DELIMITER:
            if len(self._buf) < MAX_ENCODED:
                self._buf.append(byte)
            else:
                self._overflow = True
            return None
        if self._overflow:
            self.reset()
            self.frames_bad += 1
            raise FrameError(ErrorCode.OVERSIZE, f"more than {MAX_ENCODED} encoded bytes")
        if not self._buf:
            return None
        data = bytes(self._buf)
        self.reset()
        try:
            frame = decode_frame_body(data)
        except FrameError:
            self.frames_bad += 1
            raise
        self.frames_ok += 1
        return frame

    def feed_bytes(self, data: Iterable[int]) -> tuple[list[Frame], list[FrameError]]:
        """Feed many bytes; return the good frames and the errors, each in arrival order."""
        frames: list[Frame] = []
        errors: list[FrameError] = []
        for byte in data:
            try:
                frame = self.feed(byte)
            except FrameError as exc:
                errors.append(exc)
                continue
            if frame is not None:
                frames.append(frame)
        return frames, errors


# --- messages -----------------------------------------------------------------------------------


def _pulses(field: str, pulse_us: Sequence[int]) -> tuple[int, int, int, int]:
    values = tuple(int(p) for p in pulse_us)
    if len(values) != CHANNELS:
        raise ProtocolError(f"{field} = {pulse_us!r}: expected {CHANNELS} pulse widths")
    for i, p in enumerate(values):
        if not PULSE_MIN_US <= p <= PULSE_MAX_US:
            raise ProtocolError(
                f"{field}[{i}] = {p}: expected a pulse width in {PULSE_MIN_US}..{PULSE_MAX_US} us"
            )
    return values  # type: ignore[return-value]


def _range(field: str, value: int, lo: int, hi: int) -> int:
    if not isinstance(value, int) or not lo <= value <= hi:
        raise ProtocolError(f"{field} = {value!r}: expected an integer in {lo}..{hi}")
    return value


@dataclass(frozen=True)
class Message:
    """Base of the typed messages; ``TYPE`` is the type code, ``payload()`` the encoded payload."""

    TYPE: ClassVar[MsgType]
    FORMAT: ClassVar[str] = "<"

    def payload(self) -> bytes:
        return b""

    @classmethod
    def from_payload(cls, payload: bytes) -> Message:
        _expect_length(cls, payload)
        return cls()


def _expect_length(cls: type[Message], payload: bytes) -> None:
    size = struct.calcsize(cls.FORMAT)
    if len(payload) != size:
        raise ProtocolError(
            f"{cls.TYPE.name} payload length = {len(payload)}: expected {size} bytes"
        )


# Host to device.


@dataclass(frozen=True)
class Hello(Message):
    """HELLO: ask the board for its versions and limits (answered by HELLO_REPLY)."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO


@dataclass(frozen=True)
class SetPulses(Message):
    """Set the four outputs now (from the next servo frame)."""

    TYPE: ClassVar[MsgType] = MsgType.SET_PULSES
    FORMAT: ClassVar[str] = "<4H"
    pulse_us: tuple[int, int, int, int]

    def __post_init__(self) -> None:
        object.__setattr__(self, "pulse_us", _pulses("pulse_us", self.pulse_us))

    def payload(self) -> bytes:
        return struct.pack(self.FORMAT, *self.pulse_us)

    @classmethod
    def from_payload(cls, payload: bytes) -> SetPulses:
        _expect_length(cls, payload)
        return cls(struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True)
class SetStopPulses(SetPulses):
    """Set the four stop pulses (the calibration's neutral widths); turns the outputs on."""

    TYPE: ClassVar[MsgType] = MsgType.SET_STOP_PULSES


@dataclass(frozen=True)
class StoreStopPulses(SetPulses):
    """Set the four stop pulses and keep them in the board's EEPROM (used after every reset)."""

    TYPE: ClassVar[MsgType] = MsgType.STORE_STOP_PULSES


@dataclass(frozen=True)
class QueueSegment(Message):
    """Append a timed segment: ``duration_ms`` of the four ``pulse_us``, tagged ``seq``."""

    TYPE: ClassVar[MsgType] = MsgType.QUEUE_SEGMENT
    FORMAT: ClassVar[str] = "<HI4H"
    seq: int
    duration_ms: int
    pulse_us: tuple[int, int, int, int]

    def __post_init__(self) -> None:
        _range("seq", self.seq, 0, 0xFFFF)
        _range("duration_ms", self.duration_ms, DURATION_MIN_MS, DURATION_MAX_MS)
        object.__setattr__(self, "pulse_us", _pulses("pulse_us", self.pulse_us))

    def payload(self) -> bytes:
        return struct.pack(self.FORMAT, self.seq, self.duration_ms, *self.pulse_us)

    @classmethod
    def from_payload(cls, payload: bytes) -> QueueSegment:
        _expect_length(cls, payload)
        seq, duration, *pulses = struct.unpack(cls.FORMAT, payload)
        return cls(seq, duration, tuple(pulses))


@dataclass(frozen=True)
class Start(Message):
    """START: run the queued segments."""

    TYPE: ClassVar[MsgType] = MsgType.START


@dataclass(frozen=True)
class Stop(Message):
    """STOP: every servo to its stop pulse at once; the queue is cleared."""

    TYPE: ClassVar[MsgType] = MsgType.STOP


@dataclass(frozen=True)
class Clear(Message):
    """CLEAR: drop the queued segments that have not started."""

    TYPE: ClassVar[MsgType] = MsgType.CLEAR


@dataclass(frozen=True)
class StatusRequest(Message):
    """STATUS: ask for a STATUS_REPLY."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS


@dataclass(frozen=True)
class Heartbeat(Message):
    """HEARTBEAT: keeps the board's link watchdog from stopping the servos."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT


@dataclass(frozen=True)
class SetWatchdog(Message):
    """Set the link watchdog timeout in milliseconds."""

    TYPE: ClassVar[MsgType] = MsgType.SET_WATCHDOG
    FORMAT: ClassVar[str] = "<H"
    timeout_ms: int

    def __post_init__(self) -> None:
        _range("timeout_ms", self.timeout_ms, WATCHDOG_MIN_MS, WATCHDOG_MAX_MS)

    def payload(self) -> bytes:
        return struct.pack(self.FORMAT, self.timeout_ms)

    @classmethod
    def from_payload(cls, payload: bytes) -> SetWatchdog:
        _expect_length(cls, payload)
        return cls(*struct.unpack(cls.FORMAT, payload))


# Device to host.


@dataclass(frozen=True)
class Ack(Message):
    """The request of type ``request_type`` was accepted; queue occupancy after it."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    FORMAT: ClassVar[str] = "<BBB"
    request_type: int
    queue_depth: int
    queue_free: int

    def payload(self) -> bytes:
        return struct.pack(self.FORMAT, self.request_type, self.queue_depth, self.queue_free)

    @classmethod
    def from_payload(cls, payload: bytes) -> Ack:
        _expect_length(cls, payload)
        return cls(*struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True)
class Nack(Message):
    """The request was refused with ``error``; ``detail`` is a field index for BAD_VALUE.

    ``error`` is kept as a plain int so that a newer firmware's unknown code still decodes;
    :attr:`error_code` gives the enum when known.
    """

    TYPE: ClassVar[MsgType] = MsgType.NACK
    FORMAT: ClassVar[str] = "<BBB"
    request_type: int
    error: int
    detail: int

    @property
    def error_code(self) -> ErrorCode | None:
        try:
            return ErrorCode(self.error)
        except ValueError:
            return None

    def payload(self) -> bytes:
        return struct.pack(self.FORMAT, self.request_type, self.error, self.detail)

    @classmethod
    def from_payload(cls, payload: bytes) -> Nack:
        _expect_length(cls, payload)
        return cls(*struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True)
class HelloReply(Message):
    """Protocol and firmware versions and the firmware's capacities."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO_REPLY
    FORMAT: ClassVar[str] = "<8BIHH"
    protocol_version: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    channels: int
    queue_capacity: int
    max_payload: int
    reset_cause: int
    time_ms: int = 0
    stop_min_us: int = STOP_MIN_US
    stop_max_us: int = STOP_MAX_US

    @property
    def firmware_version(self) -> str:
        return f"{self.fw_major}.{self.fw_minor}.{self.fw_patch}"

    def payload(self) -> bytes:
        return struct.pack(
            self.FORMAT,
            self.protocol_version,
            self.fw_major,
            self.fw_minor,
            self.fw_patch,
            self.channels,
            self.queue_capacity,
            self.max_payload,
            self.reset_cause,
            self.time_ms,
            self.stop_min_us,
            self.stop_max_us,
        )

    @classmethod
    def from_payload(cls, payload: bytes) -> HelloReply:
        _expect_length(cls, payload)
        return cls(*struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True)
class Ready(HelloReply):
    """The unsolicited boot banner (same fields as :class:`HelloReply`)."""

    TYPE: ClassVar[MsgType] = MsgType.READY


@dataclass(frozen=True)
class Status(Message):
    """``STATUS_REPLY``: see docs/PROTOCOL.md for each field."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS_REPLY
    FORMAT: ClassVar[str] = "<BBBBHI4HHHHH"
    state: int
    flags: int
    queue_depth: int
    queue_free: int
    seq: int
    time_ms: int
    pulse_us: tuple[int, int, int, int]
    frames_ok: int
    frames_bad: int
    tx_dropped: int
    watchdog_ms: int

    @property
    def watchdog_tripped(self) -> bool:
        return bool(self.flags & FLAG_WATCHDOG_TRIPPED)

    @property
    def queue_underrun(self) -> bool:
        return bool(self.flags & FLAG_QUEUE_UNDERRUN)

    @property
    def watchdog_armed(self) -> bool:
        return bool(self.flags & FLAG_WATCHDOG_ARMED)

    @property
    def outputs_off(self) -> bool:
        """No pulses at all: the board has known no stop pulses since its reset."""
        return bool(self.flags & FLAG_OUTPUTS_OFF)

    @property
    def stops_from_eeprom(self) -> bool:
        return bool(self.flags & FLAG_STOPS_FROM_EEPROM)

    def payload(self) -> bytes:
        return struct.pack(
            self.FORMAT,
            self.state,
            self.flags,
            self.queue_depth,
            self.queue_free,
            self.seq,
            self.time_ms,
            *self.pulse_us,
            self.frames_ok,
            self.frames_bad,
            self.tx_dropped,
            self.watchdog_ms,
        )

    @classmethod
    def from_payload(cls, payload: bytes) -> Status:
        _expect_length(cls, payload)
        v = struct.unpack(cls.FORMAT, payload)
        return cls(v[0], v[1], v[2], v[3], v[4], v[5], tuple(v[6:10]), v[10], v[11], v[12], v[13])


@dataclass(frozen=True)
class Event(Message):
    """Unsolicited event: ``event`` code, the last segment's ``seq``, firmware ``time_ms``."""

    TYPE: ClassVar[MsgType] = MsgType.EVENT
    FORMAT: ClassVar[str] = "<BHI"
    event: int
    seq: int
    time_ms: int

    def payload(self) -> bytes:
        return struct.pack(self.FORMAT, self.event, self.seq, self.time_ms)

    @classmethod
    def from_payload(cls, payload: bytes) -> Event:
        _expect_length(cls, payload)
        return cls(*struct.unpack(cls.FORMAT, payload))


MESSAGE_CLASSES: dict[int, type[Message]] = {
    cls.TYPE: cls
    for cls in (
        Hello,
        SetPulses,
        QueueSegment,
        Start,
        Stop,
        Clear,
        StatusRequest,
        Heartbeat,
        SetWatchdog,
        SetStopPulses,
        StoreStopPulses,
        Ack,
        Nack,
        HelloReply,
        Ready,
        Status,
        Event,
    )
}


@dataclass(frozen=True)
class Received:
    """A decoded message with the tag of its frame."""

    tag: int
    message: Message


def encode_message(message: Message, tag: int = 0) -> bytes:
    """The bytes on the wire for ``message`` with ``tag``."""
    return encode_frame(message.TYPE, tag, message.payload())


def decode_message(frame: Frame) -> Received:
    """Interpret a frame as a typed message.

    Raises:
        ProtocolError: unknown type or wrong payload length (out-of-range fields of host messages
            too, as the firmware would refuse them).
    """
    cls = MESSAGE_CLASSES.get(frame.type)
    if cls is None:
        raise ProtocolError(f"frame type = 0x{frame.type:02X}: not a known message type")
    return Received(tag=frame.tag, message=cls.from_payload(frame.payload))


def encode_set_pulses(tag: int, pulse_us: Sequence[int]) -> bytes:
    """One SET_PULSES frame [us, wheels 1..4], COBS-framed."""
    return encode_message(SetPulses(tuple(pulse_us)), tag)  # type: ignore[arg-type]


def encode_set_stop_pulses(tag: int, pulse_us: Sequence[int]) -> bytes:
    """One SET_STOP_PULSES frame [us, wheels 1..4], COBS-framed."""
    return encode_message(SetStopPulses(tuple(pulse_us)), tag)  # type: ignore[arg-type]


def encode_queue_segment(tag: int, seq: int, duration_ms: int, pulse_us: Sequence[int]) -> bytes:
    """One QUEUE_SEGMENT frame (sequence number, duration [ms], pulses [us])."""
    return encode_message(QueueSegment(seq, duration_ms, tuple(pulse_us)), tag)  # type: ignore[arg-type]


def encode_status(tag: int) -> bytes:
    """One STATUS request frame."""
    return encode_message(StatusRequest(), tag)


def encode_heartbeat(tag: int) -> bytes:
    """One HEARTBEAT frame."""
    return encode_message(Heartbeat(), tag)


HOST_TYPES = frozenset(t for t in MsgType if t < 0x80)
#: ``NACK.detail`` of BAD_VALUE for the non-pulse fields (pulse fields give their channel 0-3).
DETAIL_DURATION = 4
DETAIL_TIMEOUT = 5


def request_error(frame: Frame) -> tuple[ErrorCode, int] | None:
    """How the firmware's request check answers a good-CRC frame: None (accepted) or the
    ``(error, detail)`` of its NACK. State errors (QUEUE_FULL, BAD_STATE) are not decided here.
    """
    if frame.type not in HOST_TYPES:
        return ErrorCode.UNKNOWN_TYPE, 0
    cls = MESSAGE_CLASSES[frame.type]
    if len(frame.payload) != struct.calcsize(cls.FORMAT):
        return ErrorCode.BAD_LENGTH, 0
    values = struct.unpack(cls.FORMAT, frame.payload)
    pulses: tuple[int, ...] = ()
    if cls in (SetPulses, SetStopPulses, StoreStopPulses):
        pulses = values
    elif cls is QueueSegment:
        if not DURATION_MIN_MS <= values[1] <= DURATION_MAX_MS:
            return ErrorCode.BAD_VALUE, DETAIL_DURATION
        pulses = values[2:]
    elif cls is SetWatchdog and not WATCHDOG_MIN_MS <= values[0] <= WATCHDOG_MAX_MS:
        return ErrorCode.BAD_VALUE, DETAIL_TIMEOUT
    for channel, pulse in enumerate(pulses):
        if not PULSE_MIN_US <= pulse <= PULSE_MAX_US:
            return ErrorCode.BAD_VALUE, channel
    if cls in (SetStopPulses, StoreStopPulses):
        for channel, pulse in enumerate(pulses):
            if not STOP_MIN_US <= pulse <= STOP_MAX_US:
                return ErrorCode.BAD_VALUE, channel
    return None


class MessageDecoder:
    """Byte stream to typed messages: a :class:`FrameDecoder` plus :func:`decode_message`."""

    def __init__(self) -> None:
        self.frames = FrameDecoder()

    def feed(self, byte: int) -> Received | None:
        """Take one byte; return a message when a frame completes.

        Raises:
            ProtocolError: a damaged frame (:class:`FrameError`) or an unknown or malformed
                message; the decoder stays usable.
        """
        frame = self.frames.feed(byte)
        return None if frame is None else decode_message(frame)

    def feed_bytes(self, data: Iterable[int]) -> tuple[list[Received], list[ProtocolError]]:
        """Feed many bytes; return the messages and the errors, each in arrival order."""
        messages: list[Received] = []
        errors: list[ProtocolError] = []
        for byte in data:
            try:
                msg = self.feed(byte)
            except ProtocolError as exc:
                errors.append(exc)
                continue
            if msg is not None:
                messages.append(msg)
        return messages, errors
