"""The console's web application: the page, the JSON API (HTTP) and the live state (WebSocket).

A Starlette ASGI app over one :class:`~mobipulator.console.session.Console`; docs/console.md
documents every route. What it enforces at the door:

- on a loopback bind (no token), loopback host names only (``Host`` 127.0.0.1, localhost,
  ::1: 421 otherwise, against DNS rebinding);
- the access token (when the server is not bound to a loopback address): a ``token`` query
  parameter, an ``Authorization: Bearer`` header or the cookie the page gets on its first
  authorised request. Anything else: 401, and a WebSocket is closed (code 4401) at once;
- a WebSocket's ``Origin``, when the browser sends one, must be the server itself (4403), and
  so must a command's (POST, PUT: 403), which must also carry ``X-Console-Client`` (a header
  another site's page cannot send without a CORS preflight); no CORS headers are ever sent, so
  another site's page can neither read the API nor drive the robot, even on loopback;
- request bodies of at most 1 MB, JSON without NaN, the documented fields only (400, one line
  naming the field, the value and what is accepted); a client sending more than
  :data:`RATE_PER_S` requests a second (``--rate-limit``; a burst of :data:`BURST_SECONDS`
  seconds' worth) gets 400 until it slows down;
- static files come from a fixed list of the package's own files; no path is ever opened.

Long work (validity checks with the planners' proofs, planning, running) never runs on the
event loop: the checks go to a thread pool, plans and runs to the console's worker thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import re
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from importlib import resources
from typing import Any

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import BaseRoute, Route, WebSocketRoute
from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketDisconnect

from mobipulator.console import BURST_SECONDS, RATE_LIMIT_RANGE, RATE_PER_S
from mobipulator.console.document import (
    MAX_BODY_BYTES,
    BadRequest,
    parse_json_body,
    parse_scenario_text,
)
from mobipulator.console.session import Console, ConsoleConflict, ConsoleStatus
from mobipulator.errors import InvalidValueError, MobipulatorError, is_finite_number

#: The package files the server may send: URL name -> (file in mobipulator/console/static,
#: content type).
STATIC_FILES = {
    "console.js": ("console.js", "text/javascript; charset=utf-8"),
    "console.css": ("console.css", "text/css; charset=utf-8"),
}
TOKEN_COOKIE = "mobipulator_console_token"
CLIENT_HEADER = "x-console-client"
_CLIENT_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
#: The default burst [requests] (RATE_PER_S, BURST_SECONDS, RATE_LIMIT_RANGE: the package's).
RATE_BURST = BURST_SECONDS * RATE_PER_S
#: [s] between two live messages of a socket at least (the page is sent the latest state).
LIVE_PERIOD_S = 0.02
#: [s] how often a socket looks for a changed status when the world is still.
STATUS_POLL_S = 0.05
#: [s] between two status messages while a plan is computed (its progress).
PROGRESS_PERIOD_S = 0.25
#: WebSocket messages a client may send a second before it is told to stop and dropped.
WS_MESSAGES_PER_S = 50
SECURITY_HEADERS = {
    "x-content-type-options": "nosniff",
    "x-frame-options": "DENY",
    "referrer-policy": "no-referrer",
    "cache-control": "no-store",
    "content-security-policy": "default-src 'self'; img-src 'self' data: blob:; "
    "connect-src 'self'; style-src 'self'; script-src 'self'; frame-ancestors 'none'",
}


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status, headers=SECURITY_HEADERS)


def _ok(doc: Any, status: int = 200) -> JSONResponse:
    return JSONResponse(doc, status_code=status, headers=SECURITY_HEADERS)


class _Buckets:
    """Token buckets per client: each holds up to ``burst`` tokens, gains ``rate`` a second
    [1/s] of ``clock`` (seconds; default the monotonic clock) and a request takes one; a new
    client starts full."""

    def __init__(
        self, rate: float, burst: float, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.rate, self.burst = rate, burst
        self.clock = clock
        self.state: dict[str, tuple[float, float]] = {}

    def allow(self, key: str) -> bool:
        """Whether ``key`` may send a request now (a token taken if so)."""
        now = self.clock()
        level, last = self.state.get(key, (self.burst, now))
        level = min(self.burst, level + (now - last) * self.rate)
        if level < 1.0:
            self.state[key] = (level, now)
            return False
        self.state[key] = (level - 1.0, now)
        if len(self.state) > 10_000:  # forget idle clients (ids are free-form)
            self.state = {k: v for k, v in self.state.items() if now - v[1] < 60}
        return True


class TokenGate:
    """ASGI middleware: the access token on every HTTP request and WebSocket (module
    docstring); ``token`` None lets everything through (a loopback bind)."""

    def __init__(self, app: ASGIApp, token: str | None) -> None:
        self.app = app
        self.token = token

    def _given(self, scope: Scope) -> tuple[str | None, bool]:
        """The token a request carries, and whether it came in the URL."""
        from urllib.parse import parse_qs

        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if "token" in query:
            return query["token"][0], True
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope.get("headers", [])}
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:].strip(), False
        for part in headers.get("cookie", "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == TOKEN_COOKIE:
                return value, False
        return None, False

    async def _refuse(
        self, scope: Scope, receive: Receive, send: Send, ws_code: int, status: int, why: str
    ) -> None:
        if scope["type"] == "websocket":
            await receive()  # websocket.connect
            await send({"type": "websocket.accept"})
            await send({"type": "websocket.close", "code": ws_code, "reason": why[:100]})
            return
        await _error(status, why)(scope, receive, send)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        if self.token is None:
            # No token: a loopback bind, reached by a loopback name only (a page on another
            # site that rebinds its own name to 127.0.0.1 would be same-origin to itself).
            if not is_loopback(_host_name(scope)):
                await self._refuse(scope, receive, send, 4421, 421, "not a loopback host name")
                return
            await self.app(scope, receive, send)
            return
        given, in_url = self._given(scope)
        ok = given is not None and hmac.compare_digest(given.encode(), self.token.encode())
        if not ok:
            await self._refuse(
                scope, receive, send, 4401, 401, "unauthorized: this console needs its access token"
            )
            return
        if not in_url or scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_cookie(message: Any) -> None:
            if message["type"] == "http.response.start":
                cookie = f"{TOKEN_COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict"
                message = {
                    **message,
                    "headers": [*message["headers"], (b"set-cookie", cookie.encode())],
                }
            await send(message)

        await self.app(scope, receive, send_with_cookie)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address, IPv6 with or without brackets) is a loopback
    one."""
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _host_name(scope: Scope) -> str:
    """The Host header's name, without the port."""
    for k, v in scope.get("headers", []):
        if k == b"host":
            host = v.decode("latin-1").strip().lower()
            if host.startswith("["):
                return host.split("]", 1)[0] + "]"
            return host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    return ""


def _client(request: Request | WebSocket) -> str:
    """The client's id (``X-Console-Client`` header or ``client`` query), or "script"."""
    value = request.headers.get(CLIENT_HEADER) or request.query_params.get("client") or "script"
    if not _CLIENT_ID.match(value):
        raise BadRequest("client", value, "1 to 64 letters, digits, '-' or '_'")
    return value


#: A body over the limit is still read (and dropped) up to this size, so that the client can
#: read the 400 (a server that stops reading makes the client's send fail instead).
DRAIN_BYTES = 16_000_000


async def _body(request: Request) -> bytes:
    """The body, refused past :data:`MAX_BODY_BYTES` (the rest read and dropped up to
    :data:`DRAIN_BYTES`)."""
    length = request.headers.get("content-length")
    if length is not None and not length.isdigit():
        raise BadRequest("(body)", length, "a Content-Length in bytes")
    declared = int(length) if length is not None else 0
    chunks = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size <= MAX_BODY_BYTES and declared <= MAX_BODY_BYTES:
            chunks.append(chunk)
        elif size > DRAIN_BYTES:
            break
    if size > MAX_BODY_BYTES or declared > MAX_BODY_BYTES:
        raise BadRequest(
            "(body)", f"{max(size, declared)} bytes", f"at most {MAX_BODY_BYTES} bytes"
        )
    return b"".join(chunks)


async def _no_fields(request: Request, command: str, note: str = "") -> None:
    """The body of a command that takes no fields: empty, or the JSON object ``{}``."""
    body = await _body(request)
    if body.strip():
        doc = parse_json_body(body)
        if doc != {}:
            raise BadRequest("(body)", doc, f"no body or {{}} ({command} takes no fields{note})")


def _package_file(name: str) -> bytes:
    return resources.files("mobipulator.console").joinpath("static", name).read_bytes()


def check_rate_limit(rate_per_s: float) -> float:
    """``rate_per_s`` [requests/s] when within :data:`RATE_LIMIT_RANGE`, else
    :class:`InvalidValueError` naming ``--rate-limit``."""
    low, high = RATE_LIMIT_RANGE
    if not is_finite_number(rate_per_s) or not low <= rate_per_s <= high:
        raise InvalidValueError(
            "--rate-limit", rate_per_s, f"requests a second per client in [{low:g}, {high:g}]"
        )
    return float(rate_per_s)


def create_app(
    console: Console, token: str | None = None, rate_per_s: float = RATE_PER_S
) -> ASGIApp:
    """The ASGI app of ``console``; ``token``: the access token every request must carry
    (None: none needed, for a loopback bind); ``rate_per_s``: the requests a second a client
    may send (a burst of :data:`BURST_SECONDS` seconds' worth)."""
    door = _Door(check_rate_limit(rate_per_s))
    routes = _routes(console, door)

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        yield
        await run_in_threadpool(console.shutdown)

    not_found = _NotFound(routes)
    handlers = {404: not_found, 405: not_found}
    app = Starlette(routes=routes, lifespan=lifespan, exception_handlers=handlers)
    return TokenGate(app, token)


#: An API handler: (request, the client's id) -> response.
Handler = Callable[[Request, str], Awaitable[Response]]


def _routes(console: Console, door: _Door) -> list[BaseRoute]:
    """The page, its files, the JSON API (each handler behind ``door``) and the live socket."""
    pages = _Pages()
    commands = _Commands(console)
    products = _Products(console)
    route = door.route
    return [
        Route("/", pages.index),
        Route("/static/{name}", pages.static_file),
        Route("/api/status", route(commands.status)),
        Route("/api/plan", route(commands.get_plan), methods=["GET"]),
        Route("/api/plan", route(commands.post_plan), methods=["POST"]),
        Route("/api/go", route(commands.go), methods=["POST"]),
        Route("/api/stop", route(commands.stop), methods=["POST"]),
        Route("/api/check", route(commands.check), methods=["POST"]),
        Route("/api/scenario", route(commands.edit), methods=["POST"]),
        Route("/api/scenario", route(commands.upload), methods=["PUT"]),
        Route("/api/scenario.toml", route(products.scenario_toml), methods=["GET"]),
        Route("/api/control", route(commands.control), methods=["POST"]),
        Route("/api/run", route(products.run_result), methods=["GET"]),
        Route("/api/run/estimate", route(products.run_estimate), methods=["GET"]),
        Route("/api/run/log.jsonl", route(products.run_log), methods=["GET"]),
        Route("/api/run/log.mcap", route(products.run_log_mcap), methods=["GET"]),
        Route("/api/run/replay.html", route(products.run_replay), methods=["GET"]),
        Route("/api/camera", route(products.camera), methods=["GET"]),
        Route("/api/camera/frame.jpg", route(products.camera_frame), methods=["GET"]),
        WebSocketRoute("/api/live", _LiveSocket(console).serve),
    ]


class _Door:
    """What every API request passes before its handler (module docstring): a command's
    origin and client header, the client's id and its rate [requests/s]; the refusals of the
    handler (bad input, a conflict) as one-line JSON errors."""

    def __init__(self, rate_per_s: float) -> None:
        self.rate_per_s = rate_per_s
        self.buckets = _Buckets(rate_per_s, BURST_SECONDS * rate_per_s)

    def route(self, handler: Handler) -> Callable[[Request], Awaitable[Response]]:
        """The endpoint of ``handler``: the request through this door first."""

        async def endpoint(request: Request) -> Response:
            return await self.guarded(request, handler)

        return endpoint

    async def guarded(self, request: Request, handler: Handler) -> Response:
        """``handler``'s response to ``request``, or the refusal (403, 400, 409)."""
        if request.method in ("POST", "PUT"):
            refused = self._refused_command(request)
            if refused is not None:
                return refused
        try:
            client = _client(request)
            if not self.buckets.allow(client):
                raise BadRequest(
                    "(requests)",
                    f"more than {self.rate_per_s:g} a second from {client}",
                    "fewer requests (slow down and retry)",
                )
            return await handler(request, client)
        except BadRequest as exc:
            return _error(400, str(exc))
        except ConsoleConflict as exc:
            return _error(409, str(exc))
        except InvalidValueError as exc:  # a scenario the reader refused, an out-of-range value
            return _error(400, str(exc))
        except MobipulatorError as exc:
            return _error(400, str(exc))

    @staticmethod
    def _refused_command(request: Request) -> Response | None:
        """Another site's page may send a simple POST to this machine (a CSRF): refuse a
        foreign Origin, and require the client header, which no page can send across sites
        without the CORS preflight this server never approves."""
        origin = request.headers.get("origin")
        if origin is not None and origin.split("://", 1)[-1] != request.headers.get("host"):
            return _error(403, f"refused: a command from another site's page ({origin})")
        if CLIENT_HEADER not in request.headers:
            return _error(
                400,
                "X-Console-Client = (missing): expected the header on every command "
                "(1 to 64 letters, digits, '-' or '_': who sends it)",
            )
        return None


class _Pages:
    """The page and its files: from the package, read once; no path is ever opened."""

    def __init__(self) -> None:
        self.page = _package_file("index.html")
        self.static = {name: (_package_file(f), kind) for name, (f, kind) in STATIC_FILES.items()}

    async def index(self, request: Request) -> Response:
        return Response(self.page, media_type="text/html; charset=utf-8", headers=SECURITY_HEADERS)

    async def static_file(self, request: Request) -> Response:
        name = request.path_params["name"]
        if name not in self.static:
            return _error(404, f"no such file: {name}")
        body, kind = self.static[name]
        return Response(body, media_type=kind, headers=SECURITY_HEADERS)


class _Commands:
    """The status and what changes the console: plan, go, stop, check and edit the scenario,
    upload one, take or release control. Long work goes to a thread (module docstring)."""

    def __init__(self, console: Console) -> None:
        self.console = console

    async def status(self, request: Request, client: str) -> Response:
        return _ok(self.console.status_dict(client))

    async def get_plan(self, request: Request, client: str) -> Response:
        doc = self.console.plan_doc
        if doc is None:
            return _error(404, "no plan: press Plan (POST /api/plan) first")
        return _ok(doc)

    async def post_plan(self, request: Request, client: str) -> Response:
        await _no_fields(request, "POST /api/plan", ": --planner and --time-budget choose")
        self.console.start_plan(client)
        return _ok(self.console.status_dict(client), 202)

    async def go(self, request: Request, client: str) -> Response:
        await _no_fields(request, "POST /api/go")
        self.console.start_run(client)
        return _ok(self.console.status_dict(client), 202)

    async def stop(self, request: Request, client: str) -> Response:
        # Whatever the body says (a safety stop is never refused for its form). On the event
        # loop, as the socket's Stop: no thread-pool hop before the STOP is written (the
        # console takes its lock and writes one frame; the confirmation has its own thread).
        self.console.stop(client)
        return _ok(self.console.status_dict(client))

    async def check(self, request: Request, client: str) -> Response:
        edit = parse_json_body(await _body(request))
        validity = await run_in_threadpool(self.console.check_edit, edit)
        return _ok(validity.to_dict())

    async def edit(self, request: Request, client: str) -> Response:
        edit = parse_json_body(await _body(request))
        await run_in_threadpool(self.console.edit, client, edit)
        return _ok(self.console.status_dict(client))

    async def upload(self, request: Request, client: str) -> Response:
        body = await _body(request)
        name = request.query_params.get("name", "upload.toml")[:100]
        try:
            text = body.decode("utf-8")
        except UnicodeDecodeError:
            raise BadRequest("(file)", name, "a UTF-8 TOML scenario") from None
        data = await run_in_threadpool(parse_scenario_text, text, name)
        await run_in_threadpool(self.console.load, client, data, name)
        return _ok(self.console.status_dict(client))

    async def control(self, request: Request, client: str) -> Response:
        doc = parse_json_body(await _body(request))
        action = doc.get("action") if isinstance(doc, dict) else None
        if not isinstance(doc, dict) or set(doc) != {"action"} or action not in ("take", "release"):
            raise BadRequest("action", doc, '{"action": "take"} or {"action": "release"}')
        if action == "take":
            self.console.take_control(client)
        else:
            self.console.release_control(client)
        return _ok(self.console.status_dict(client))


def _download(content: str | bytes, media_type: str, filename: str) -> Response:
    """``content`` as an attachment named ``filename`` (never shown as a page here)."""
    return Response(
        content,
        media_type=media_type,
        headers={**SECURITY_HEADERS, "content-disposition": f'attachment; filename="{filename}"'},
    )


class _Products:
    """What the console made, to read or download: the scenario as TOML, the last run's result,
    estimate, logs and replay page, and the camera's latest frame (404 until there is one)."""

    def __init__(self, console: Console) -> None:
        self.console = console

    def _name(self, default: str) -> str:
        """The scenario's name as a file name (other characters as ``_``)."""
        return re.sub(r"[^A-Za-z0-9_.-]", "_", str(self.console.data.get("name", default)))

    async def scenario_toml(self, request: Request, client: str) -> Response:
        safe = self._name("scenario") or "scenario"
        media = "application/toml; charset=utf-8"
        return _download(self.console.scenario_text(), media, f"{safe}.toml")

    async def run_result(self, request: Request, client: str) -> Response:
        result = self.console.result
        if result is None:
            return _error(404, "no run has ended yet")
        return _ok(result.to_dict())

    async def run_estimate(self, request: Request, client: str) -> Response:
        doc = self.console.estimate_doc
        if doc is None:
            return _error(404, "no closed-loop run has ended yet")
        return _ok(doc)

    async def run_log(self, request: Request, client: str) -> Response:
        if self.console.result is None:
            return _error(404, "no run has ended yet")
        media = "application/x-ndjson; charset=utf-8"
        return _download(self.console.run_log, media, f"{self._name('run')}-run.jsonl")

    async def run_log_mcap(self, request: Request, client: str) -> Response:
        from mobipulator.logs import require_logs

        require_logs()  # a MissingDependencyError names the extra
        data = await run_in_threadpool(self.console.run_log_mcap)
        if data is None:
            return _error(404, "no run has ended yet")
        return _download(data, "application/octet-stream", f"{self._name('run')}-run.mcap")

    async def run_replay(self, request: Request, client: str) -> Response:
        html = await run_in_threadpool(self.console.replay_html)
        if html is None:
            return _error(404, "no run has ended yet")
        # The replay page is a download (its own inline script), never served as a page here.
        media = "text/html; charset=utf-8"
        return _download(html.encode("utf-8"), media, f"{self._name('run')}-replay.html")

    async def camera(self, request: Request, client: str) -> Response:
        doc = await run_in_threadpool(self.console.camera.summary)
        if doc is None:
            return _error(404, "no camera frame yet (a closed-loop run with a camera of images)")
        return _ok(doc)

    async def camera_frame(self, request: Request, client: str) -> Response:
        desk = self.console.desk_size()
        got = None if desk is None else await run_in_threadpool(self.console.camera.jpeg, desk)
        if got is None:
            return _error(404, "no camera frame placed on the desk yet")
        n, t, data = got
        return Response(
            data,
            media_type="image/jpeg",
            headers={**SECURITY_HEADERS, "x-camera-frame": str(n), "x-camera-time": repr(t)},
        )


class _LiveSocket:
    """``WS /api/live``: its origin and client id checked, then the live state sent
    (:func:`_send_live`) while the client's messages are read (:func:`_receive`)."""

    def __init__(self, console: Console) -> None:
        self.console = console

    async def serve(self, ws: WebSocket) -> None:
        """One socket, from its opening to its close (a method: Starlette treats any other
        callable as a bare ASGI app)."""
        origin = ws.headers.get("origin")
        host = ws.headers.get("host", "")
        if origin is not None and origin.split("://", 1)[-1] != host:
            await ws.accept()
            await ws.close(code=4403, reason="origin not allowed")
            return
        try:
            client = _client(ws)
        except BadRequest:
            await ws.accept()
            await ws.close(code=4400, reason="bad client id")
            return
        await ws.accept()
        console = self.console
        console.connect(client)
        sender = asyncio.create_task(_send_live(ws, console, client))
        try:
            await _receive(ws, console, client)
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender
            console.disconnect(client)


class _NotFound:
    """The 404 and 405 answer: one line naming the request and what is accepted (not
    Starlette's bare "Not Found")."""

    def __init__(self, routes: list[BaseRoute]) -> None:
        self.methods: dict[str, list[str]] = {}
        for r in routes:
            if isinstance(r, Route):
                self.methods.setdefault(r.path, []).extend(sorted((r.methods or set()) - {"HEAD"}))

    async def __call__(self, request: Request, exc: Exception) -> Response:
        methods = self.methods
        path = request.url.path
        if path in methods:
            allowed = ", ".join(sorted(set(methods[path])))
            what = f"{request.method} {path}"
            return _error(405, f"{what}: expected one of the methods {allowed} (docs/console.md)")
        api = ", ".join(sorted(p for p in methods if p.startswith("/api/")))
        return _error(404, f"{request.method} {path}: no such route; the API: {api}, WS /api/live")


async def _send_live(ws: WebSocket, console: Console, client: str) -> None:
    """Send the status when it changes (and the progress while planning), and the latest live
    state as soon as it changes (the world's thread wakes this task), at most every
    :data:`LIVE_PERIOD_S`."""
    loop = asyncio.get_running_loop()
    changed = asyncio.Event()
    pending = False

    def wake() -> None:  # from the world's thread: one wake-up in flight at a time
        nonlocal pending
        if not pending:
            pending = True
            loop.call_soon_threadsafe(changed.set)

    console.watchers.add(wake)
    seen_status = -1
    seen_live = -1
    last_progress = 0.0
    try:
        while True:
            now = time.monotonic()
            planning = console.status is ConsoleStatus.PLANNING
            if console.status_version != seen_status or (
                planning and now - last_progress >= PROGRESS_PERIOD_S
            ):
                seen_status = console.status_version
                last_progress = now
                await ws.send_text(json.dumps(console.status_dict(client)))
            if console.live_version != seen_live:
                doc = console.live_dict()
                seen_live = doc["version"]
                await ws.send_text(json.dumps(doc))
                await asyncio.sleep(LIVE_PERIOD_S)  # at most one state per period
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(changed.wait(), STATUS_POLL_S)
            pending = False  # before the clear: a wake-up in between sets the event again
            changed.clear()
    finally:
        console.watchers.discard(wake)


async def _receive(ws: WebSocket, console: Console, client: str) -> None:
    """Read the client's messages: ``{"type": "stop"}`` stops what runs (as POST /api/stop);
    ``{"type": "ping", "t": ...}`` is answered with a pong carrying the server's time (the page
    measures its latency with it); anything else is an error message; a flood closes the
    socket."""
    window_start = time.monotonic()
    count = 0
    while True:
        try:
            message = await ws.receive()
        except (WebSocketDisconnect, RuntimeError):
            return
        if message["type"] == "websocket.disconnect":
            return
        text = message.get("text")
        now = time.monotonic()
        if now - window_start >= 1.0:
            window_start, count = now, 0
        count += 1
        if count > WS_MESSAGES_PER_S:
            await ws.send_text(
                json.dumps({"type": "error", "error": "too many messages: the socket is closed"})
            )
            await ws.close(code=1008, reason="flood")
            return
        try:
            if text is None:  # a binary frame: told, not dropped (the page would stop its run)
                size = len(message.get("bytes") or b"")
                raise BadRequest("the message", f"{size} bytes, binary", "a text message of JSON")
            doc = parse_json_body(text.encode("utf-8"), "the message")
            kind = doc.get("type") if isinstance(doc, dict) else None
            if kind == "stop":
                # Stop on the socket already open: no new connection, no thread-pool hop
                # (Console.stop sets flags and writes the STOP frame; its confirmation has a
                # thread of its own).
                console.stop(client)
                continue
            if kind != "ping":
                raise BadRequest(
                    "type",
                    doc,
                    'a {"type": "ping"} or {"type": "stop"} message (commands go to the HTTP API)',
                )
            await ws.send_text(
                json.dumps({"type": "pong", "t": doc.get("t"), "server": time.time()})
            )
        except BadRequest as exc:
            await ws.send_text(json.dumps({"type": "error", "error": str(exc)}))
