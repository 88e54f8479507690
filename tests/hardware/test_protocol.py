"""Unit and property tests of the host-side protocol codec (docs/PROTOCOL.md)."""

from __future__ import annotations

import binascii
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mobipulator.errors import ProtocolError
from mobipulator.hardware import protocol as p


def test_crc_check_value() -> None:
    # The catalogue check value of CRC-16/CCITT-FALSE.
    assert p.crc16_ccitt_false(b"123456789") == 0x29B1


@given(st.binary(max_size=64))
def test_crc_matches_binascii(data: bytes) -> None:
    # binascii.crc_hqx is the same polynomial, unreflected; init 0xFFFF makes it CCITT-FALSE.
    assert p.crc16_ccitt_false(data) == binascii.crc_hqx(data, 0xFFFF)


@pytest.mark.parametrize(
    ("raw", "encoded"),
    [
        # Reference vectors from Cheshire & Baker / the Wikipedia COBS article.
        (b"\x00", b"\x01\x01"),
        (b"\x00\x00", b"\x01\x01\x01"),
        (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
        (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
        (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
        (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255)) + b"\x01"),
    ],
)
def test_cobs_reference_vectors(raw: bytes, encoded: bytes) -> None:
    assert p.cobs_encode(raw) == encoded
    assert p.cobs_decode(encoded) == raw


@given(st.binary(max_size=600))
def test_cobs_round_trip_has_no_zero(data: bytes) -> None:
    enc = p.cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert p.cobs_decode(enc) == data


def test_cobs_code_past_end_is_rejected() -> None:
    with pytest.raises(p.FrameError) as info:
        p.cobs_decode(b"\x05\x11\x22")
    assert info.value.code is p.ErrorCode.BAD_COBS


def test_frame_layout_by_hand() -> None:
    # HEARTBEAT tag 7: body 08 07, CRC over it appended low byte first, then COBS and 0x00.
    body = b"\x08\x07"
    crc = binascii.crc_hqx(body, 0xFFFF)
    raw = body + bytes([crc & 0xFF, crc >> 8])
    assert p.encode_heartbeat(7) == p.cobs_encode(raw) + b"\x00"


def test_queue_segment_payload_layout() -> None:
    wire = p.encode_queue_segment(
        3, seq=0x1234, duration_ms=70000, pulse_us=[1000, 1500, 2000, 600]
    )
    frame = p.decode_frame_body(wire[:-1])
    assert frame.type == 0x03 and frame.tag == 3
    assert frame.payload == struct.pack("<HI4H", 0x1234, 70000, 1000, 1500, 2000, 600)
    assert len(frame.payload) == 14


messages = st.one_of(
    st.just(p.Hello()),
    st.builds(p.SetPulses, st.tuples(*[st.integers(500, 2500)] * 4)),
    st.builds(p.SetStopPulses, st.tuples(*[st.integers(500, 2500)] * 4)),
    st.builds(
        p.QueueSegment,
        st.integers(0, 0xFFFF),
        st.integers(1, 600_000),
        st.tuples(*[st.integers(500, 2500)] * 4),
    ),
    st.sampled_from([p.Start(), p.Stop(), p.Clear(), p.StatusRequest(), p.Heartbeat()]),
    st.builds(p.SetWatchdog, st.integers(20, 10_000)),
    st.builds(p.Ack, st.integers(0, 255), st.integers(0, 255), st.integers(0, 255)),
    st.builds(p.Nack, st.integers(0, 255), st.integers(0, 255), st.integers(0, 255)),
    st.builds(p.HelloReply, *[st.integers(0, 255)] * 8),
    st.builds(p.Ready, *[st.integers(0, 255)] * 8),
    st.builds(
        p.Status,
        *[st.integers(0, 255)] * 4,
        st.integers(0, 0xFFFF),
        st.integers(0, 2**32 - 1),
        st.tuples(*[st.integers(0, 0xFFFF)] * 4),
        *[st.integers(0, 0xFFFF)] * 4,
    ),
    st.builds(p.Event, st.integers(0, 255), st.integers(0, 0xFFFF), st.integers(0, 2**32 - 1)),
)


@settings(max_examples=300)
@given(st.lists(st.tuples(messages, st.integers(0, 255)), max_size=8), st.binary(max_size=40))
def test_stream_round_trip_after_garbage(items: list[tuple[p.Message, int]], junk: bytes) -> None:
    # Garbage first, then a delimiter: every following message must come through intact.
    wire = junk + b"\x00" + b"".join(p.encode_message(m, t) for m, t in items)
    dec = p.MessageDecoder()
    got, _errors = dec.feed_bytes(wire)
    tail = got[len(got) - len(items) :] if items else []
    assert [(r.message, r.tag) for r in tail] == items
    for message, _ in items:
        assert len(p.encode_message(message, 1)) <= p.MAX_ENCODED + 1


def test_every_type_fits_max_payload() -> None:
    for cls in p.MESSAGE_CLASSES.values():
        assert struct.calcsize(cls.FORMAT) <= p.MAX_PAYLOAD


def test_decoder_errors_and_resync() -> None:
    good = p.encode_status(9)
    bad_crc = bytearray(good)
    bad_crc[2] ^= 0x40  # a data byte, keeps COBS valid
    truncated = p.cobs_encode(b"\x07\x09") + b"\x00"
    oversized = bytes([0x11] * (p.MAX_ENCODED + 5)) + b"\x00"
    bad_cobs = b"\x09\x11\x22\x00"
    dec = p.FrameDecoder()
    frames, errors = dec.feed_bytes(
        bytes(bad_crc) + truncated + oversized + bad_cobs + b"\x00" + good
    )
    assert [e.code for e in errors] == [
        p.ErrorCode.BAD_CRC,
        p.ErrorCode.TOO_SHORT,
        p.ErrorCode.OVERSIZE,
        p.ErrorCode.BAD_COBS,
    ]
    assert frames == [p.Frame(type=0x07, tag=9, payload=b"")]
    assert dec.frames_ok == 1 and dec.frames_bad == 4
    assert all(isinstance(e, ProtocolError) for e in errors)


def test_max_size_frame_is_accepted() -> None:
    wire = p.encode_frame(0x42, 1, bytes(range(1, 33)))
    assert len(wire) == p.MAX_ENCODED + 1
    frames, errors = p.FrameDecoder().feed_bytes(wire)
    assert errors == [] and frames[0].payload == bytes(range(1, 33))


def test_one_byte_more_is_oversized() -> None:
    body = bytes([0x42, 1, *range(1, 34)])
    body += struct.pack("<H", p.crc16_ccitt_false(body))
    _, errors = p.FrameDecoder().feed_bytes(p.cobs_encode(body) + b"\x00")
    assert [e.code for e in errors] == [p.ErrorCode.OVERSIZE]


@pytest.mark.parametrize(
    ("make", "text"),
    [
        (lambda: p.SetPulses((1500, 1500, 1500, 499)), "pulse_us[3] = 499"),
        (lambda: p.SetPulses((1500, 1500, 1500)), "expected 4 pulse widths"),
        (lambda: p.QueueSegment(1, 0, (1500,) * 4), "duration_ms = 0"),
        (lambda: p.QueueSegment(70000, 10, (1500,) * 4), "seq = 70000"),
        (lambda: p.SetWatchdog(5), "timeout_ms = 5"),
        (lambda: p.encode_frame(0x01, 256), "tag = 256"),
        (lambda: p.encode_frame(0x01, 1, bytes(33)), "payload length = 33"),
    ],
)
def test_out_of_range_values_raise(make, text: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ProtocolError, match=text.replace("[", r"\[").replace("]", r"\]")):
        make()


def test_unknown_type_and_bad_length_raise() -> None:
    with pytest.raises(ProtocolError, match="0x42"):
        p.decode_message(p.Frame(0x42, 1, b""))
    with pytest.raises(ProtocolError, match="ACK payload length = 2"):
        p.decode_message(p.Frame(0x80, 1, b"\x01\x02"))


def test_nack_error_code_and_status_flags() -> None:
    assert p.Nack(3, 8, 0).error_code is p.ErrorCode.QUEUE_FULL
    assert p.Nack(3, 0x7E, 0).error_code is None
    s = p.Status(1, 0x05, 2, 14, 7, 1234, (1500, 1500, 1600, 1400), 9, 1, 0, 250)
    assert s.watchdog_tripped and s.watchdog_armed and not s.queue_underrun
    assert p.Status.from_payload(s.payload()) == s
    assert len(s.payload()) == 26
