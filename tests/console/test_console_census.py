"""A careless user at the console's API: every mistake gets a 4xx with one line naming the
field (or the route), the value and what is accepted; never a 500, a traceback or a hang, and
nothing changes (the goal stays, nothing runs). Each case is one row of :data:`CASES`."""

from __future__ import annotations

import json
import tomllib

import pytest
from console_support import SMALL_SCENARIO, InProcessServer
from websockets.sync.client import connect

GOAL = [0.315, 0.21, 0.1]
BIG = b'{"name": "' + b"x" * 2_000_000 + b'"}'


def _scenario(goal: str) -> bytes:
    return SMALL_SCENARIO.replace("goal = [0.315, 0.21, 0.1]", f"goal = {goal}").encode()


#: (method, path, body, extra headers or None to send no client header, HTTP status, the start
#: of the line, [fragments it must hold: the value, what is accepted]).
CASES = [
    ("POST", "/api/scenario", b'{"goal": [0.3, 0.2,', {}, 400, "the request body = ",
     ["Expecting value", "valid JSON (line 1, column 20)"]),
    ("POST", "/api/scenario", b'{"goal": [NaN, 0.2, 0]}', {}, 400, "the request body = 'NaN'",
     ["finite numbers (no NaN or Infinity)"]),
    ("POST", "/api/scenario", b'{"goal": [0.3, -Infinity, 0]}', {}, 400,
     "the request body = '-Infinity'", ["no NaN or Infinity"]),
    ("POST", "/api/scenario", b'{"goal": [1e308, 0.2, 0]}', {}, 400, "goal = [1e+308, 0.2, 0]",
     ["[x, y, theta] (m, m, rad), finite, within +/-1000"]),
    ("POST", "/api/scenario", b'{"goal": [1e999, 0.2, 0]}', {}, 400, "goal = [inf, 0.2, 0]",
     ["finite"]),
    ("POST", "/api/check", b'{"goal": [true, 0.2, 0]}', {}, 400, "goal = [True, 0.2, 0]",
     ["[x, y, theta]"]),
    ("POST", "/api/scenario", b'{"goal": "by the window"}', {}, 400, "goal = 'by the window'",
     ["[x, y, theta]"]),
    ("POST", "/api/scenario", b'{"goal": [0.3, 0.2, 0.1, 0]}', {}, 400, "goal = [0.3, 0.2, 0.1, 0]",
     ["[x, y, theta]"]),
    ("POST", "/api/scenario", b'{"desk_size": ["0.6", 0.45]}', {}, 400,
     "desk_size = ['0.6', 0.45]", ["two sizes in [0.05, 100] m"]),
    ("POST", "/api/scenario", b'{"gaol": [0.3, 0.2, 0]}', {}, 400, "gaol = [0.3, 0.2, 0]",
     ["one of the fields ['goal',"]),
    ("POST", "/api/scenario", b"[0.3, 0.2, 0]", {}, 400, "(body) = 'list'", ["a JSON object"]),
    ("POST", "/api/scenario", b"[" * 100_000 + b"]" * 100_000, {}, 400,
     "the request body = 'a number or nesting too large'", ["plain JSON"]),
    ("POST", "/api/scenario", b'{"goal": [1' + b"0" * 5000 + b", 0, 0]}", {}, 400,
     "the request body = 'a number or nesting too large'", ["plain JSON"]),
    ("POST", "/api/scenario", BIG, {}, 400, f"(body) = '{len(BIG)} bytes'",
     ["at most 1000000 bytes"]),
    ("POST", "/api/scenario", b'{"name": 5}', {}, 400, "name = 5",
     ["a non-empty string of at most 80 characters"]),
    ("POST", "/api/scenario", b'{"obstacles": "none"}', {}, 400, "obstacles = 'none'",
     ["a list of at most 64 polygons"]),
    ("POST", "/api/control", b'{"action": "steal"}', {}, 400, "action = {'action': 'steal'}",
     ['{"action": "take"} or {"action": "release"}']),
    ("POST", "/api/plan", b'{"time_budget": 60}', {}, 400, "(body) = {'time_budget': 60}",
     ["no body or {} (POST /api/plan takes no fields: --planner and --time-budget choose)"]),
    ("POST", "/api/go", b"go!", {}, 400, "the request body = ", ["valid JSON"]),
    ("PUT", "/api/scenario?name=a.toml", b"[robot\nstart = ", {}, 400, "a.toml: (syntax) = ",
     ["at line 1, column 7", "valid TOML"]),
    ("PUT", "/api/scenario?name=a.toml", b"\xff\xfe[robot]", {}, 400, "(file) = 'a.toml'",
     ["a UTF-8 TOML scenario"]),
    ("PUT", "/api/scenario?name=a.toml", _scenario("[nan, 0.21, 0.1]"), {}, 400,
     "a.toml: sheet.goal = [nan, 0.21, 0.1]", ["finite numbers"]),
    ("PUT", "/api/scenario?name=a.toml", _scenario("[0.9, 0.21, 0.1]"), {}, 400,
     "a.toml: sheet.goal = [0.9, 0.21, 0.1]", ["the whole sheet on the desk"]),
    ("PUT", "/api/scenario?name=a.toml", b"#" * 1_100_000, {}, 400, "(body) = '1100000 bytes'",
     ["at most 1000000 bytes"]),
    ("POST", "/api/scenario", b'{"goal": [0.3, 0.2, 0]}', None, 400, "X-Console-Client = (missing)",
     ["1 to 64 letters"]),
    ("POST", "/api/scenario", b'{"goal": [0.3, 0.2, 0]}', {"X-Console-Client": "a b"}, 400,
     "client = 'a b'", ["1 to 64 letters, digits, '-' or '_'"]),
    ("DELETE", "/api/scenario", None, {}, 405, "DELETE /api/scenario",
     ["expected one of the methods POST, PUT"]),
    ("GET", "/api/stat", None, {}, 404, "GET /api/stat: no such route",
     ["/api/status", "WS /api/live"]),
    ("GET", "/api/plan", None, {}, 404, "no plan", ["POST /api/plan"]),
]  # fmt: skip


@pytest.fixture(scope="module")
def console_server(scenario_file):
    from mobipulator.console.session import Console, ConsoleConfig

    data = tomllib.loads(scenario_file.read_text())
    server = InProcessServer(Console(data, str(scenario_file), ConsoleConfig(speed=20.0)))
    server.ok("POST", "/api/control", {"action": "take"})
    yield server
    server.close()


@pytest.mark.parametrize(
    ("method", "path", "body", "headers", "code", "start", "holds"),
    CASES,
    ids=[f"{c[0]} {c[1].split('?')[0]} {i}" for i, c in enumerate(CASES)],
)
def test_a_careless_request_is_refused_naming_what_is_wrong(
    console_server, method, path, body, headers, code, start, holds
) -> None:
    server = console_server
    before = server.status()
    client = None if headers is None else "test-script"
    got, doc, _ = server.request(method, path, raw=body, client=client, headers=headers or {})
    assert got == code, doc
    line = doc["error"]
    assert "\n" not in line and "Traceback" not in line
    assert line.startswith(start), line
    for fragment in holds:
        assert fragment in line, (fragment, line)
    after = server.status()
    assert after["goal"] == before["goal"] == GOAL
    assert after["status"] == "idle" and after["run_version"] == 0
    assert server.console.worker is None  # nothing was started


def test_stop_before_go_go_twice_and_a_goal_off_the_desk(console_server) -> None:
    server = console_server
    # Stop before Go: a stop is never refused (whatever its body); nothing starts.
    for body in (None, b"{}", b"\xff not json"):
        got, doc, _ = server.request("POST", "/api/stop", raw=body)
        assert got == 200 and doc["status"] == "idle"
    assert server.console.worker is None
    # A goal off the desk is kept (the page shows it red, with the reason), but Plan and Go
    # are refused with that reason (409), naming the key and the value.
    got, doc, _ = server.request("POST", "/api/check", {"goal": [0.9, 0.21, 0.1]})
    assert got == 200 and doc["valid"] is False and doc["key"] == "sheet.goal"
    reason = doc["reason"]
    assert reason.startswith("sheet.goal = [0.9, 0.21, 0.1]: expected a goal with the whole sheet")
    server.ok("POST", "/api/scenario", {"goal": [0.9, 0.21, 0.1]})
    for path in ("/api/plan", "/api/go"):
        got, doc, _ = server.request("POST", path, {})
        assert got == 409 and doc["error"].endswith(reason), doc
    assert server.console.worker is None and server.status()["run_version"] == 0
    # Go twice: one run.
    server.ok("POST", "/api/scenario", {"goal": GOAL})
    got, doc, _ = server.request("POST", "/api/go", {})
    assert got == 202 and doc["status"] == "running"
    got, doc, _ = server.request("POST", "/api/go", {})
    assert got == 409 and doc["error"] == "cannot start a run while running"
    got, doc, _ = server.request("POST", "/api/scenario", raw=json.dumps({"goal": GOAL}).encode())
    assert got == 409 and doc["error"] == "cannot edit the scenario while running"
    server.ok("POST", "/api/stop", {})
    assert server.wait_status("stopped", "done", "failed", timeout_s=60)["run_version"] == 1


#: Careless live-socket messages: (what is sent, the start of the error, what it must hold).
WS_CASES = [
    ('{"type": "stop"', "the message = \"Expecting ',' delimiter\"", "valid JSON (line 1"),
    ('{"type": "ping", "t": NaN}', "the message = 'NaN'", "no NaN or Infinity"),
    ('{"type": "go"}', "type = {'type': 'go'}", 'a {"type": "ping"} or {"type": "stop"}'),
    ('["stop"]', "type = ['stop']", "(commands go to the HTTP API)"),
    (b"\x00\x01stop", "the message = '6 bytes, binary'", "a text message of JSON"),
]


def test_careless_socket_messages_get_an_error_and_the_socket_stays(console_server) -> None:
    server = console_server
    before = server.status()
    url = f"ws://127.0.0.1:{server.port}/api/live?client=careless"
    with connect(url, open_timeout=10) as ws:
        for sent, start, holds in WS_CASES:
            ws.send(sent)
            while (doc := json.loads(ws.recv(timeout=10)))["type"] != "error":
                pass  # (status and state messages)
            line = doc["error"]
            assert "\n" not in line and line.startswith(start) and holds in line, (sent, line)
        ws.send('{"type": "ping", "t": 7}')  # still open, still answering
        while (doc := json.loads(ws.recv(timeout=10)))["type"] != "pong":
            pass
        assert doc["t"] == 7
    after = server.status()
    assert (after["status"], after["run_version"]) == (before["status"], before["run_version"])
