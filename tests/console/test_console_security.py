"""The console at its door: the access token off loopback (HTTP 401, WebSocket closed), the
WebSocket's Origin, no CORS, only the package's files; bad input answered with 400 and one line
naming the field; floods; one driver among several pages; a closed page stops its run."""

from __future__ import annotations

import json
import re
import time
import urllib.error
import urllib.request

import pytest
from console_support import wait_js
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

GOAL = [0.315, 0.21, 0.1]


def ws_url(server, token: str | None, client: str = "ws-test") -> str:
    url = f"ws://127.0.0.1:{server.port}/api/live?client={client}"
    return url + (f"&token={token}" if token else "")


def close_code(server, token: str | None, origin: str | None) -> int | None:
    """The close code of a live socket opened with ``token`` and ``origin`` (None: it stayed
    open and sent a status first)."""
    headers = {"Origin": origin} if origin else None
    with connect(ws_url(server, token), additional_headers=headers, open_timeout=10) as ws:
        try:
            doc = json.loads(ws.recv(timeout=10))
        except ConnectionClosed as exc:
            return exc.rcvd.code if exc.rcvd else None
        assert doc["type"] == "status"
        return None


def open_page(browser, server):
    pg = browser.new_page(viewport={"width": 1100, "height": 760})
    pg.goto(server.url)
    pg.wait_for_selector(
        "[data-testid=run-status]:text-is('idle'), "
        "[data-testid=run-status]:text-is('done'), "
        "[data-testid=run-status]:text-is('stopped')"
    )
    pg.client = pg.evaluate("sessionStorage.getItem('mobipulator-console-client')")
    return pg


@pytest.fixture
def idle(server):
    """Nobody in control, the goal at the file's, nothing running."""
    server.wait_status("idle", "planned", "done", "stopped", "failed")
    server.ok("POST", "/api/control", {"action": "take"})
    server.ok("POST", "/api/scenario", {"goal": GOAL})
    server.ok("POST", "/api/control", {"action": "release"})
    return server


def test_off_loopback_every_request_needs_the_token(idle) -> None:
    server = idle
    assert re.fullmatch(r"console: http://\S+:\d+/\?token=[A-Za-z0-9_-]{20,}", server.first_line)
    for path in ("/", "/api/status", "/static/console.js", "/api/plan", "/api/scenario.toml"):
        code, doc, _ = server.request("GET", path, token=None)
        assert code == 401, path
        assert "token" in doc["error"]
        assert server.request("GET", path, token="not-the-token")[0] == 401
    code, doc, _ = server.request("POST", "/api/go", {}, token=None)
    assert code == 401 and server.status()["status"] == "idle"
    # The token in the URL (as printed) works, and leaves a cookie for the page's files.
    with urllib.request.urlopen(server.url, timeout=10) as r:
        assert r.status == 200
        cookie = r.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    req = urllib.request.Request(
        server.base + "static/console.js", headers={"Cookie": cookie.split(";")[0]}
    )
    with urllib.request.urlopen(req, timeout=10) as r:
        assert r.status == 200 and b"mobipulator console" in r.read()


def test_the_websocket_needs_the_token_and_its_own_origin(idle) -> None:
    server = idle
    own = f"http://127.0.0.1:{server.port}"
    assert close_code(server, None, own) == 4401
    assert close_code(server, "wrong-token", own) == 4401
    assert close_code(server, server.token, "http://evil.example") == 4403
    assert close_code(server, server.token, own) is None
    assert close_code(server, server.token, None) is None  # a script sends no Origin


def test_another_sites_page_cannot_send_commands(idle) -> None:
    server = idle
    code, doc, _ = server.request("POST", "/api/go", {}, headers={"Origin": "http://evil.example"})
    assert code == 403 and "another site" in doc["error"]
    req = urllib.request.Request(
        server.base + "api/go",
        data=b"{}",
        method="POST",
        headers={"Authorization": f"Bearer {server.token}", "Content-Type": "text/plain"},
    )
    try:
        urllib.request.urlopen(req, timeout=10)
        raise AssertionError("a command without X-Console-Client was accepted")
    except urllib.error.HTTPError as exc:
        assert exc.code == 400
        assert json.loads(exc.read())["error"].startswith("X-Console-Client = (missing)")
    assert server.status()["status"] == "idle"


def test_no_cors_and_only_the_package_files(idle) -> None:
    server = idle
    code, _, headers = server.request(
        "GET", "/api/status", headers={"Origin": "http://evil.example"}
    )
    assert code == 200
    assert not any(k.lower().startswith("access-control-") for k in headers)
    assert "default-src 'self'" in headers["content-security-policy"]
    for path in (
        "/static/../app.py",
        "/static/%2e%2e%2fapp.py",
        "/static/index.html",
        "/static/..%2f..%2fscenario.py",
        "/static/app.py",
        "/etc/passwd",
    ):
        code, _, _ = server.request("GET", path)
        assert code == 404, path


@pytest.mark.parametrize(
    ("body", "field", "accepted"),
    [
        (b"{not json", "the request body", "valid JSON"),
        (b'{"goal": [NaN, 0.2, 0.1]}', "the request body", "no NaN"),
        (b'{"goal": [1e999, 0.2, 0.1]}', "goal", "finite"),
        (b'{"goal": [0.3, 0.2]}', "goal", "[x, y, theta]"),
        (b'{"goal": [0.3, 0.2, 0.1], "speed": 3}', "speed", "one of the fields"),
        (b'{"obstacles": [[[0, 0], [1, 1]]]}', "obstacles[0]", "3 to"),
        (b"[1, 2, 3]", "(body)", "a JSON object"),
        (b"\xff\xfe", "the request body", "UTF-8"),
    ],
)
def test_malformed_edits_are_400_naming_the_field(idle, body, field, accepted) -> None:
    server = idle
    server.ok("POST", "/api/control", {"action": "take"})
    before = server.status()
    for path in ("/api/scenario", "/api/check"):
        code, doc, _ = server.request("POST", path, raw=body)
        assert code == 400, (path, doc)
        line = doc["error"]
        assert "\n" not in line and line.startswith(f"{field} = ") and accepted in line, line
    after = server.status()
    assert after["goal"] == before["goal"] and after["status"] == "idle"
    server.ok("POST", "/api/control", {"action": "release"})


def test_uploads_that_are_not_scenarios_or_too_big_are_refused(idle, scenario_file) -> None:
    server = idle
    server.ok("POST", "/api/control", {"action": "take"})
    big = b"# " + b"x" * 1_000_100 + b"\n"
    code, doc, _ = server.request("PUT", "/api/scenario?name=big.toml", raw=big)
    assert code == 400 and "1000000 bytes" in doc["error"]
    code, doc, _ = server.request("PUT", "/api/scenario?name=x.toml", raw=b'name = "x"\nfoo = 1\n')
    assert code == 400 and doc["error"].startswith("x.toml: foo = 1: expected one of the top-level")
    code, doc, _ = server.request("PUT", "/api/scenario?name=b.toml", raw=b"\x00\x01[[[")
    assert code == 400 and "b.toml" in doc["error"]
    assert server.status()["source"] == str(scenario_file)
    server.ok("POST", "/api/control", {"action": "release"})


def test_the_token_buckets_arithmetic() -> None:
    from mobipulator.console.app import _Buckets

    now = [100.0]
    b = _Buckets(rate=5.0, burst=10.0, clock=lambda: now[0])
    # A new client starts full: 10 at once, the 11th refused (and refusals take nothing).
    assert [b.allow("a") for _ in range(12)] == [True] * 10 + [False] * 2
    assert b.allow("b")  # each client has its own bucket
    now[0] += 0.199  # 0.995 tokens: not yet one
    assert not b.allow("a")
    now[0] += 0.002  # 1.005
    assert b.allow("a") and not b.allow("a")
    now[0] += 1.0  # 5 (+0.005) tokens: five requests, not six
    assert [b.allow("a") for _ in range(6)] == [True] * 5 + [False]
    now[0] += 3600.0  # idle for long: full again, never more than the burst
    assert [b.allow("a") for _ in range(11)] == [True] * 10 + [False]
    assert b.state["a"][0] == pytest.approx(0.0, abs=1e-9)


@pytest.fixture(scope="module")
def limited(scenario_file):
    """A console of its own with ``--rate-limit 5`` (bursts of 10): any loaded machine serves
    more than that, so a flood surely meets the limit."""
    from console_support import ConsoleServer

    s = ConsoleServer(str(scenario_file), "--sim", "--rate-limit", "5")
    yield s
    code, _, err = s.close()
    assert code == 0, err


def test_a_flood_is_refused_and_the_server_stays_up(limited) -> None:
    server = limited
    from concurrent.futures import ThreadPoolExecutor

    def hit(_: int) -> tuple[int, str]:
        code, doc, _ = server.request("GET", "/api/status", client="flooder")
        return code, doc.get("error", "") if isinstance(doc, dict) else ""

    t0 = time.monotonic()
    with ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(hit, range(120)))
    took = time.monotonic() - t0
    refused = [e for c, e in answers if c == 400]
    served = sum(1 for c, _ in answers if c == 200)
    assert refused and served + len(refused) == len(answers)
    assert refused[0].startswith("(requests) = 'more than 5 a second from flooder'")
    # The bucket's bound: the burst, and 5 a second over the flood, no more.
    assert 10 <= served <= 10 + 5.0 * took + 1, (served, took)
    # Other clients are served meanwhile, and the flooder again once it slows down.
    assert server.request("GET", "/api/status", client="calm")[0] == 200
    time.sleep(0.5)
    assert server.request("GET", "/api/status", client="flooder")[0] == 200
    # A flood of socket messages: told once, then the socket is closed.
    with connect(ws_url(server, server.token), open_timeout=10) as ws:
        for _ in range(80):
            ws.send('{"type": "ping"}')
        texts = []
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                texts.append(ws.recv(timeout=10))
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
    assert any("too many messages" in t for t in texts)
    assert server.status()["status"] == "idle"


def test_one_driver_among_several_pages(idle, browser) -> None:
    server = idle
    a = open_page(browser, server)
    b = open_page(browser, server)
    try:
        wait_js(a, "document.querySelector('#control').textContent.startsWith('you')")
        wait_js(b, "document.querySelector('#control').textContent.startsWith('watching')")
        assert b.locator("[data-testid=go-button]").is_disabled()
        assert b.locator("[data-testid=take-control]").is_visible()
        code, doc, _ = server.request("POST", "/api/go", {}, client=b.client)
        assert code == 409 and a.client in doc["error"]
        assert server.status(a.client)["controller"] is True
        assert server.status(b.client)["controller"] is False
        # b takes over (the page asks first); then a watches.
        b.once("dialog", lambda d: d.accept())
        b.click("[data-testid=take-control]")
        wait_js(a, "document.querySelector('#control').textContent.startsWith('watching')")
        assert server.status(b.client)["controller"] is True
        # Two Go at once from the two clients: one run starts, the other is refused.
        server.ok("POST", "/api/control", {"action": "take"}, client=a.client)
        c1, _, _ = server.request("POST", "/api/go", {}, client=a.client)
        c2, d2, _ = server.request("POST", "/api/go", {}, client=b.client)
        assert (c1, c2) == (202, 409), d2
        server.ok("POST", "/api/stop", {}, client=b.client)  # Stop needs no control
        assert server.wait_status("stopped", "done", "failed")["status"] == "stopped"
    finally:
        a.close()
        b.close()
    server.wait_for(lambda: server.status()["controlled_by"] is None, 5, "the pages gone")


def test_closing_the_controlling_page_stops_its_run(idle, browser) -> None:
    server = idle
    pg = open_page(browser, server)
    wait_js(pg, "document.querySelector('#control').textContent.startsWith('you')")
    pg.click("[data-testid=go-button]")
    server.wait_for(
        lambda: (s := server.status())["status"] == "running" and s["robot"] != [0.14, 0.2, 0.0],
        30,
        "the robot moving",
    )
    t0 = time.monotonic()
    pg.close()
    st = server.wait_status("stopped", "done", "failed", timeout_s=5)
    assert time.monotonic() - t0 < 3.0  # the socket's close, not a timeout (5 s)
    assert st["status"] == "stopped"
    assert "page closed" in st["stop"]["why"]
    assert st["controlled_by"] is None


def test_a_loopback_console_answers_loopback_names_only(scenario_file) -> None:
    """Without a token (a loopback bind), a request whose Host is another name (a site that
    rebinds its name to 127.0.0.1) is refused."""
    import tomllib

    from console_support import InProcessServer

    from mobipulator.console.session import Console

    data = tomllib.loads(scenario_file.read_text())
    local = InProcessServer(Console(data, str(scenario_file)))
    try:
        assert local.request("GET", "/api/status")[0] == 200
        for host in ("evil.example:8765", "evil.example"):
            code, doc, _ = local.request("GET", "/api/status", headers={"Host": host})
            assert code == 421 and "loopback" in doc["error"], host
        for name in ("localhost", "127.0.0.2", "[::1]"):
            assert local.request("GET", "/", headers={"Host": f"{name}:{local.port}"})[0] == 200
        # The live socket, by hand (a client library sends its own Host): closed with 4421.
        import base64
        import socket

        with socket.create_connection(("127.0.0.1", local.port), timeout=10) as sock:
            key = base64.b64encode(b"0123456789abcdef").decode()
            sock.sendall(
                (
                    "GET /api/live HTTP/1.1\r\nHost: evil.example\r\nUpgrade: websocket\r\n"
                    f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                    "Sec-WebSocket-Version: 13\r\n\r\n"
                ).encode()
            )
            reply = b""
            while b"\r\n\r\n" not in reply:
                reply += sock.recv(4096)
            head, frame = reply.split(b"\r\n\r\n", 1)
            assert head.startswith(b"HTTP/1.1 101")
            while len(frame) < 4:
                frame += sock.recv(4096)
            assert frame[0] == 0x88  # a close frame
            assert int.from_bytes(frame[2:4], "big") == 4421
    finally:
        local.close()
