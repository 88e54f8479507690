"""Helpers of the console tests: a real server (``mobipulator console`` in a subprocess on a
free port), its JSON API over plain HTTP, and the browser rule of the viewer tests."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
from support import CHROMIUM_ARGS, SHORT_CARRY, chromium_path, skip_or_fail  # noqa: E402


def require_tool(ok: bool, what: str) -> None:
    """Fail when CI is set and a tool the project installs is missing; skip otherwise."""
    if not ok:
        skip_or_fail(f"{what} not available (make system-deps / pip install -e '.[test]')")


__all__ = ["CHROMIUM_ARGS", "ROOT", "ConsoleServer", "chromium_path", "require_tool"]

#: A small task: an A5 sheet carried 4 cm and turned 0.1 rad on a 60 x 45 cm desk.
SMALL_SCENARIO = SHORT_CARRY.read_text(encoding="utf-8")


class ConsoleServer:
    """``mobipulator console ARGS --http-port 0`` in a subprocess; ``url`` from its first line."""

    def __init__(self, *args: str, timeout_s: float = 60.0) -> None:
        env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mobipulator.cli", "console", *args, "--http-port", "0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line.startswith("console: http://"):
            self.proc.kill()
            raise AssertionError(f"first line {line!r}; stderr {self.proc.stderr.read()!r}")
        self.first_line = line.strip()
        self.printed_url = line.split(" ", 1)[1].strip()
        # A wildcard bind prints the machine's name; the tests connect over loopback.
        port = self.printed_url.split("://", 1)[1].split("/", 1)[0].rsplit(":", 1)[1]
        self.port = int(port)
        self.base = f"http://127.0.0.1:{port}/"
        query = self.printed_url.split("?", 1)[1] if "?" in self.printed_url else ""
        self.url = self.base + (f"?{query}" if query else "")
        self.token = query.split("token=", 1)[1] if "token=" in query else None
        self.wait_for(lambda: self.status() is not None, timeout_s, "the server to answer")

    def request(
        self,
        method: str,
        path: str,
        body: Any = None,
        *,
        client: str | None = "test-script",
        raw: bytes | None = None,
        token: str | None = "default",
        headers: dict[str, str] | None = None,
    ) -> tuple[int, Any, dict[str, str]]:
        """(HTTP status, JSON or text, headers) of one request."""
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        h = {**({} if client is None else {"X-Console-Client": client}), **(headers or {})}
        tok = self.token if token == "default" else token
        if tok:
            h["Authorization"] = f"Bearer {tok}"
        if data is not None:
            h.setdefault("Content-Type", "application/json")
        req = urllib.request.Request(
            self.base.rstrip("/") + path, data=data, method=method, headers=h
        )
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                code, text, hdrs = r.status, r.read().decode(), dict(r.headers)
        except urllib.error.HTTPError as exc:
            code, text, hdrs = exc.code, exc.read().decode(), dict(exc.headers)
        try:
            return code, json.loads(text), hdrs
        except json.JSONDecodeError:
            return code, text, hdrs

    def get_bytes(self, path: str) -> tuple[int, bytes, dict[str, str]]:
        """(HTTP status, body, headers) of a GET whose body is not text (an image)."""
        h = {"X-Console-Client": "test-script"}
        if self.token:
            h["Authorization"] = f"Bearer {self.token}"
        req = urllib.request.Request(self.base.rstrip("/") + path, headers=h)
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, r.read(), {k.lower(): v for k, v in r.headers.items()}
        except urllib.error.HTTPError as exc:
            return exc.code, exc.read(), {k.lower(): v for k, v in exc.headers.items()}

    def status(self, client: str = "test-script") -> dict[str, Any] | None:
        try:
            code, doc, _ = self.request("GET", "/api/status", client=client)
        except OSError:
            return None
        return doc if code == 200 else None

    def ok(self, method: str, path: str, body: Any = None, client: str = "test-script") -> Any:
        code, doc, _ = self.request(method, path, body, client=client)
        assert code in (200, 202), (code, doc)
        return doc

    def wait_for(self, cond: Any, timeout_s: float, what: str, period_s: float = 0.02) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            v = cond()
            if v:
                return v
            time.sleep(period_s)
        raise AssertionError(f"timed out waiting for {what}")

    def wait_status(self, *states: str, timeout_s: float = 60.0) -> dict[str, Any]:
        def done() -> dict[str, Any] | None:
            st = self.status()
            return st if st is not None and st["status"] in states else None

        return self.wait_for(done, timeout_s, f"status in {states}")

    def close(self) -> tuple[int, str, str]:
        """Ctrl-C (SIGINT) and wait: (exit status, stdout rest, stderr)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, err = self.proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        return self.proc.returncode, out, err


class InProcessServer(ConsoleServer):
    """A console served by uvicorn in a thread of the test process (a world the test holds,
    such as the virtual robot, cannot cross into a subprocess)."""

    def __init__(self, console: Any, token: str | None = None) -> None:
        import threading

        import uvicorn

        from mobipulator.console.app import create_app
        from mobipulator.console.server import bind

        sock = bind("127.0.0.1", 0)
        self.port = sock.getsockname()[1]
        self.base = f"http://127.0.0.1:{self.port}/"
        self.url = self.base + (f"?token={token}" if token else "")
        self.token = token
        self.console = console
        config = uvicorn.Config(
            create_app(console, token),
            log_level="warning",
            ws_ping_interval=0.2,
            ws_ping_timeout=0.3,
            lifespan="on",
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [sock]})
        self.thread.start()
        self.wait_for(lambda: self.status() is not None, 30, "the server to answer")

    def close(self) -> tuple[int, str, str]:  # type: ignore[override]
        self.server.should_exit = True
        self.thread.join(30)
        return 0, "", ""


def wait_js(page: Any, expression: str, timeout_s: float = 10.0) -> Any:
    """Poll a JavaScript expression until it is truthy (``page.wait_for_function`` compiles its
    predicate with eval, which the console's Content-Security-Policy forbids)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = page.evaluate(expression)
        if v:
            return v
        page.wait_for_timeout(20)
    raise AssertionError(f"timed out waiting for {expression}")


def rect_corners(T: Any, size: Any) -> np.ndarray:
    """Corners of a rectangle of ``size`` at pose ``T`` (independent of the page's code)."""
    x, y, th = (float(v) for v in T)
    hx, hy = 0.5 * float(size[0]), 0.5 * float(size[1])
    c, s = math.cos(th), math.sin(th)
    local = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    return np.array([(x + c * a - s * b, y + s * a + c * b) for a, b in local])


def polygon_points(text: str) -> np.ndarray:
    return np.array([[float(v) for v in p.split(",")] for p in text.split()])
