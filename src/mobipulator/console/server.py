"""Serve the console with uvicorn: bind, print ``console: URL``, run until Ctrl-C.

The socket is bound and listening before the URL is printed, so a client that reads the line
can connect at once (``--http-port 0`` picks a free port; the line tells which). A bind to any
address but a loopback one needs an access token (generated when none is given). WebSocket
pings every :data:`PING_INTERVAL_S` notice a page whose connection dropped within about half a
second (the run it drives is then stopped). Ctrl-C: uvicorn shuts down, which stops whatever
runs (on the robot: STOP confirmed) before the process exits.
"""

from __future__ import annotations

import secrets
import socket
import sys
from typing import TextIO

from mobipulator.console import RATE_PER_S
from mobipulator.console.app import create_app, is_loopback
from mobipulator.console.session import Console
from mobipulator.errors import InvalidValueError, MissingDependencyError

#: [s] WebSocket keep-alive ping period and how long a pong may take.
PING_INTERVAL_S = 0.2
PING_TIMEOUT_S = 0.3


def needs_token(host: str, token: str | None) -> str | None:
    """The access token a bind to ``host`` needs: ``token``, or a new one off loopback."""
    if token is not None:
        if len(token) < 8 or not token.isascii() or not token.isprintable() or " " in token:
            raise InvalidValueError("--token", "(hidden)", "at least 8 printable ASCII characters")
        return token
    return None if is_loopback(host) else secrets.token_urlsafe(18)


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (``port`` 0: a free one)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise InvalidValueError("--host", host, f"an address of this machine ({exc})") from None
    family, _, _, _, address = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
    except OSError as exc:
        sock.close()
        raise InvalidValueError(
            "--http-port", port, f"a free port on {host} ({exc.strerror or exc})"
        ) from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def url_of(sock: socket.socket, host: str, token: str | None) -> str:
    """The URL a browser opens: a wildcard bind (0.0.0.0, ::) is shown by the machine's name."""
    port = sock.getsockname()[1]
    if host in ("0.0.0.0", "::", ""):
        host = socket.gethostname() or "127.0.0.1"
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/" + (f"?token={token}" if token else "")


def serve(
    console: Console,
    host: str = "127.0.0.1",
    port: int = 8765,
    token: str | None = None,
    out: TextIO | None = None,
    rate_per_s: float = RATE_PER_S,
) -> None:
    """Serve ``console`` until interrupted (see the module docstring); ``rate_per_s``: the
    requests a second one client may send (``--rate-limit``)."""
    try:
        import uvicorn
    except ImportError:
        raise MissingDependencyError(
            "the console needs its extra: pip install 'mobipulator[console]'"
        ) from None
    token = needs_token(host, token)
    sock = bind(host, port)
    out = out or sys.stdout
    print(f"console: {url_of(sock, host, token)}", file=out, flush=True)
    config = uvicorn.Config(
        create_app(console, token, rate_per_s),
        log_level="warning",
        ws_ping_interval=PING_INTERVAL_S,
        ws_ping_timeout=PING_TIMEOUT_S,
        ws_max_size=1_000_000,
        timeout_graceful_shutdown=3,
        lifespan="on",
    )
    uvicorn.Server(config).run(sockets=[sock])
