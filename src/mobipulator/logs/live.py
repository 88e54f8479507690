"""Stream a run live to the Foxglove app through the foxglove-sdk WebSocket server.

:class:`FoxgloveLive` is a :class:`~mobipulator.logs.recorder.Sink`: the same protobuf messages
as the MCAP file, on the same topics, served on ``ws://127.0.0.1:PORT`` (the loopback only; open
"Foxglove WebSocket" in the app). A simulation runs faster than real time; with ``pace`` the
stream waits for the wall clock to catch up with the world's, so the app shows it as it would
happen (the robot's world runs in real time anyway).
"""

from __future__ import annotations

import time
from typing import Any

from mobipulator.errors import InvalidValueError, MissingDependencyError
from mobipulator.logs.messages import INSTALL_HINT

#: The only address the server binds.
HOST = "127.0.0.1"


class FoxgloveLive:
    """A foxglove-sdk WebSocket server on ``HOST:port`` (0: any free port, see ``port``)."""

    def __init__(self, port: int = 8765, pace: bool = False) -> None:
        try:
            import foxglove
            from mcap_protobuf.schema import build_file_descriptor_set
        except ImportError:
            raise MissingDependencyError(
                f"--foxglove needs foxglove-sdk (the logs extra): {INSTALL_HINT}"
            ) from None
        self._fg = foxglove
        self._fds = build_file_descriptor_set
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="mobipulator", host=HOST, port=port, context=self._context
            )
        except Exception as exc:  # the SDK raises its own error when the port is taken
            raise InvalidValueError(
                "--foxglove-port", port, f"a free TCP port on {HOST} ({exc})"
            ) from None
        self.port = int(self._server.port)
        self._channels: dict[str, Any] = {}
        self._pace = pace
        self._start_wall: float | None = None
        self._start_ns = 0

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}"

    def write(self, topic: str, message: Any, log_time_ns: int) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            name = type(message).DESCRIPTOR.full_name
            schema = self._fg.Schema(
                name=name, encoding="protobuf", data=self._fds(type(message)).SerializeToString()
            )
            ch = self._channels[topic] = self._fg.Channel(
                topic, schema=schema, message_encoding="protobuf", context=self._context
            )
        if self._pace:
            self._wait_for(log_time_ns)
        ch.log(message.SerializeToString(), log_time=log_time_ns)

    def _wait_for(self, t_ns: int) -> None:
        now = time.monotonic()
        if self._start_wall is None:
            self._start_wall, self._start_ns = now, t_ns
            return
        lag = self._start_wall + (t_ns - self._start_ns) * 1e-9 - now
        if lag > 0:
            time.sleep(min(lag, 1.0))

    def flush(self) -> None:
        return None

    def close(self, metadata: dict[str, str] | None = None) -> None:
        self._server.stop()
