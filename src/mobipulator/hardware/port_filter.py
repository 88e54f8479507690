"""A serial port seen through a filter: frames dropped or damaged on the way (fault injection).

Wrap the port a :class:`~mobipulator.hardware.link.Link` talks through (a pyserial port, the
pseudo-terminal of ``robot sim``) to see what the host does when line noise eats a reply or a
banner, or damages a request: :class:`FilteredPort` cuts what the board sends at its frame
delimiters, so a filter judges whole frames, and hands every frame the host writes to another.
:class:`LoseReply` is the common case: the board's reply to the ``nth`` request of a type is
lost once. The tests and benchmarks of the link and the closed loop use them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from mobipulator.hardware import protocol as p

_REPLIES = frozenset({p.MsgType.ACK, p.MsgType.NACK, p.MsgType.HELLO_REPLY, p.MsgType.STATUS_REPLY})


def frame_of(chunk: bytes) -> p.Frame | None:
    """The frame of ``chunk`` (its bytes up to and with the delimiter), or None when it does
    not decode (a damaged frame, or a lone delimiter)."""
    if len(chunk) < 2:
        return None
    try:
        return p.decode_frame_body(chunk[:-1])
    except p.FrameError:
        return None


class FilteredPort:
    """``port`` (anything with ``read(size)``, ``write(data)`` and ``close()``) through filters.

    Args:
        port: the port to wrap; other attributes are its own.
        drop_rx: called with each whole frame the board sent (None if it does not decode) and
            its bytes; True drops it (the host never sees those bytes).
        on_tx: called with each frame the host writes (None if it does not decode) and its
            bytes; returns the bytes to write instead (the same, or damaged).
    """

    def __init__(
        self,
        port: Any,
        *,
        drop_rx: Callable[[p.Frame | None, bytes], bool] | None = None,
        on_tx: Callable[[p.Frame | None, bytes], bytes] | None = None,
    ) -> None:
        self.port = port
        self.drop_rx = drop_rx
        self.on_tx = on_tx
        self._buf = bytearray()

    def write(self, data: bytes) -> int | None:
        if self.on_tx is not None and len(data) > 1 and data[-1] == p.DELIMITER:
            data = self.on_tx(frame_of(data), data)
        return self.port.write(data)

    def read(self, size: int = 1) -> bytes:
        """What the board sent, whole frames only, less the dropped ones (a frame not yet
        complete waits for its delimiter)."""
        self._buf += self.port.read(size)
        out = bytearray()
        while p.DELIMITER in self._buf:
            i = self._buf.index(p.DELIMITER)
            chunk, self._buf = bytes(self._buf[: i + 1]), self._buf[i + 1 :]
            if self.drop_rx is None or not self.drop_rx(frame_of(chunk), chunk):
                out += chunk
        return bytes(out)

    def close(self) -> None:
        self.port.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.port, name)


def dropping(port: Any, *types: p.MsgType) -> FilteredPort:
    """``port`` losing every frame of the board's of these types (a READY banner eaten by
    line noise, say)."""
    wanted = frozenset(int(t) for t in types)
    return FilteredPort(port, drop_rx=lambda frame, _: frame is not None and frame.type in wanted)


class LoseReply(FilteredPort):
    """A port that loses the board's reply to the ``nth`` request of type ``request`` (once).

    Attributes:
        sent: requests of that type written so far; lost: replies lost (0 or 1).
    """

    def __init__(self, port: Any, request: p.MsgType, nth: int) -> None:
        super().__init__(port, drop_rx=self._drop, on_tx=self._count)
        self.request = request
        self.nth = nth
        self.sent = 0
        self.lost = 0
        self._tag: int | None = None

    def _count(self, frame: p.Frame | None, data: bytes) -> bytes:
        if frame is not None and frame.type == self.request:
            self.sent += 1
            if self.sent == self.nth:
                self._tag = frame.tag
        return data

    def _drop(self, frame: p.Frame | None, data: bytes) -> bool:
        if frame is None or self._tag is None or frame.tag != self._tag:
            return False
        if frame.type not in _REPLIES:
            return False
        self._tag = None
        self.lost += 1
        return True
