"""The firmware's C codec compiled natively (with ASan/UBSan) against the Python codec.

Two independent implementations of docs/PROTOCOL.md must classify every byte stream alike:
the same frames, the same framing errors in the same order, the same request verdicts.
"""

from __future__ import annotations

import re
import struct
import subprocess
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mobipulator.hardware import protocol as p

CONSTANTS_H = Path(__file__).resolve().parents[2] / "firmware" / "src" / "protocol_constants.h"


def python_verdicts(data: bytes) -> list[str]:
    """What the Python codec says about ``data``, in the driver's output format."""
    out: list[str] = []
    dec = p.FrameDecoder()
    for byte in data:
        try:
            frame = dec.feed(byte)
        except p.FrameError as exc:
            out.append(f"ERR {int(exc.code)}")
            continue
        if frame is not None:
            verdict = p.request_error(frame)
            err, detail = (0, 0) if verdict is None else (int(verdict[0]), verdict[1])
            out.append(f"FRAME {frame.type} {frame.tag} {frame.payload.hex()} REQ {err} {detail}")
    return out


def c_verdicts(driver: Path, data: bytes) -> list[str]:
    proc = subprocess.run([str(driver)], input=data, capture_output=True, check=True, timeout=60)
    return proc.stdout.decode().splitlines()


def corrupt(wire: bytes, rng: np.random.Generator) -> bytes:
    """Flip, drop or insert a byte, or cut the frame short."""
    b = bytearray(wire)
    kind = int(rng.integers(4))
    i = int(rng.integers(len(b)))
    if kind == 0:
        b[i] ^= int(rng.integers(1, 256))
    elif kind == 1:
        del b[i]
    elif kind == 2:
        b.insert(i, int(rng.integers(256)))
    else:
        b = b[:i] + b"\x00"
    return bytes(b)


host_frames = st.one_of(
    st.builds(
        lambda t, tag, pl: p.encode_frame(t, tag, pl),
        st.integers(0, 255),
        st.integers(0, 255),
        st.binary(max_size=p.MAX_PAYLOAD),
    ),
    st.builds(
        lambda tag, pulses: p.encode_frame(0x02, tag, struct.pack("<4H", *pulses)),
        st.integers(0, 255),
        st.tuples(*[st.integers(0, 3000)] * 4),
    ),
    st.builds(
        lambda tag, seq, dur, pulses: p.encode_frame(
            0x03, tag, struct.pack("<HI4H", seq, dur, *pulses)
        ),
        st.integers(0, 255),
        st.integers(0, 0xFFFF),
        st.sampled_from([0, 1, 599_999, 600_000, 600_001, 2**32 - 1]),
        st.tuples(*[st.sampled_from([0, 499, 500, 1500, 2500, 2501, 65535])] * 4),
    ),
    st.builds(
        lambda tag, ms: p.encode_frame(0x09, tag, struct.pack("<H", ms)),
        st.integers(0, 255),
        st.sampled_from([0, 19, 20, 250, 10_000, 10_001, 65535]),
    ),
    st.binary(max_size=60),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(host_frames, min_size=1, max_size=30), st.integers(0, 2**32 - 1))
def test_c_and_python_codecs_agree(native_parser: Path, frames: list[bytes], seed: int) -> None:
    rng = np.random.default_rng(seed)
    parts = [corrupt(f, rng) if f and rng.random() < 0.3 else f for f in frames]
    data = b"".join(parts) + b"\x00"
    assert c_verdicts(native_parser, data) == python_verdicts(data)


def test_random_megabyte_agrees_and_is_sanitizer_clean(native_parser: Path) -> None:
    rng = np.random.default_rng(20240601)
    uniform = rng.integers(0, 256, 150_000, dtype=np.uint8)
    # Dense delimiters reach the COBS, length and CRC checks more often than uniform bytes.
    dense = rng.integers(0, 256, 150_000, dtype=np.uint8)
    dense[rng.random(dense.size) < 1 / 12] = 0
    data = uniform.tobytes() + dense.tobytes()
    got = c_verdicts(native_parser, data)
    assert got == python_verdicts(data)
    kinds = {line.split()[1] for line in got if line.startswith("ERR")}
    assert kinds == {"1", "2", "3", "4"}


def test_c_encoder_matches_python(native_parser: Path) -> None:
    rng = np.random.default_rng(7)
    for _ in range(40):
        t, tag = (int(v) for v in rng.integers(0, 256, 2))
        payload = rng.integers(0, 256, int(rng.integers(0, 33)), dtype=np.uint8).tobytes()
        proc = subprocess.run(
            [str(native_parser), "--encode", str(t), str(tag), payload.hex()],
            capture_output=True,
            check=True,
        )
        assert bytes.fromhex(proc.stdout.decode().strip()) == p.encode_frame(t, tag, payload)
    proc = subprocess.run(
        [str(native_parser), "--encode", "1", "1", "00" * 33], capture_output=True, check=True
    )
    assert proc.stdout.decode().strip() == "REFUSED"


def _c_constants() -> dict[str, int]:
    text = CONSTANTS_H.read_text()
    return {
        m.group(1): int(m.group(2), 0)
        for m in re.finditer(r"^#define (MP_\w+) (0x[0-9A-Fa-f]+|\d+)U?L?\b", text, re.M)
    }


def test_python_constants_mirror_the_c_header() -> None:
    c = _c_constants()
    for t in p.MsgType:
        assert c[f"MP_{t.name}"] == t.value
    for e in p.ErrorCode:
        assert c[f"MP_ERR_{e.name}"] == e.value
    for ev in p.EventCode:
        assert c[f"MP_EVENT_{ev.name}"] == ev.value
    for s in p.State:
        assert c[f"MP_STATE_{s.name}"] == s.value
    pairs = {
        "MP_PROTOCOL_VERSION": p.PROTOCOL_VERSION,
        "MP_MAX_PAYLOAD": p.MAX_PAYLOAD,
        "MP_MAX_DECODED": p.MAX_DECODED,
        "MP_MAX_ENCODED": p.MAX_ENCODED,
        "MP_MIN_DECODED": p.MIN_DECODED,
        "MP_CHANNELS": p.CHANNELS,
        "MP_PULSE_MIN_US": p.PULSE_MIN_US,
        "MP_PULSE_MAX_US": p.PULSE_MAX_US,
        "MP_DURATION_MIN_MS": p.DURATION_MIN_MS,
        "MP_DURATION_MAX_MS": p.DURATION_MAX_MS,
        "MP_WATCHDOG_MIN_MS": p.WATCHDOG_MIN_MS,
        "MP_WATCHDOG_MAX_MS": p.WATCHDOG_MAX_MS,
        "MP_NO_SEQ": p.NO_SEQ,
        "MP_FLAG_WATCHDOG_TRIPPED": p.FLAG_WATCHDOG_TRIPPED,
        "MP_FLAG_QUEUE_UNDERRUN": p.FLAG_QUEUE_UNDERRUN,
        "MP_FLAG_WATCHDOG_ARMED": p.FLAG_WATCHDOG_ARMED,
        "MP_DETAIL_DURATION": p.DETAIL_DURATION,
        "MP_DETAIL_TIMEOUT": p.DETAIL_TIMEOUT,
        "MP_LEN_STATUS_REPLY": struct.calcsize(p.Status.FORMAT),
        "MP_LEN_QUEUE_SEGMENT": struct.calcsize(p.QueueSegment.FORMAT),
        "MP_LEN_HELLO_REPLY": struct.calcsize(p.HelloReply.FORMAT),
        "MP_LEN_EVENT": struct.calcsize(p.Event.FORMAT),
    }
    for name, value in pairs.items():
        assert c[name] == value, name
