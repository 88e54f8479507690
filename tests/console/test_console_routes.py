"""Every route of the console's app, one by one: its status, content type, download name and
headers before a run and after one (values asserted against the console's own state), the
405/404 lines that list the routes, and the live socket's refusal of a bad client id."""

from __future__ import annotations

import json
import math
import tomllib

import pytest
from console_support import InProcessServer
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from mobipulator.console.app import SECURITY_HEADERS

#: Every GET of a run's product, and its answer before any run ended.
BEFORE_A_RUN = {
    "/api/run": "no run has ended yet",
    "/api/run/estimate": "no closed-loop run has ended yet",
    "/api/run/log.jsonl": "no run has ended yet",
    "/api/run/replay.html": "no run has ended yet",
    "/api/camera": "no camera frame yet (a closed-loop run with a camera of images)",
    "/api/camera/frame.jpg": "no camera frame placed on the desk yet",
    "/api/plan": "no plan: press Plan (POST /api/plan) first",
}
API = (
    "/api/camera, /api/camera/frame.jpg, /api/check, /api/control, /api/go, /api/plan, "
    "/api/run, /api/run/estimate, /api/run/log.jsonl, /api/run/log.mcap, "
    "/api/run/replay.html, /api/scenario, /api/scenario.toml, /api/status, /api/stop"
)
METHODS = {
    "/api/plan": "GET, POST",
    "/api/scenario": "POST, PUT",
    "/api/go": "POST",
    "/api/run": "GET",
    "/api/camera/frame.jpg": "GET",
    "/": "GET",
}


@pytest.fixture(scope="module")
def server(scenario_file):
    from mobipulator.console.session import Console, ConsoleConfig

    data = tomllib.loads(scenario_file.read_text())
    s = InProcessServer(Console(data, str(scenario_file), ConsoleConfig(speed=math.inf)))
    yield s
    s.close()


def check_headers(headers: dict[str, str]) -> None:
    low = {k.lower(): v for k, v in headers.items()}
    for name, value in SECURITY_HEADERS.items():
        assert low[name] == value, name
    assert not any(k.startswith("access-control-") for k in low)


def test_the_page_and_its_files(server) -> None:
    from importlib import resources

    static = resources.files("mobipulator.console").joinpath("static")
    for path, name, kind in (
        ("/", "index.html", "text/html; charset=utf-8"),
        ("/static/console.js", "console.js", "text/javascript; charset=utf-8"),
        ("/static/console.css", "console.css", "text/css; charset=utf-8"),
    ):
        code, body, headers = server.get_bytes(path)
        assert code == 200 and headers["content-type"] == kind, (path, headers)
        assert body == static.joinpath(name).read_bytes()
        check_headers(headers)
    code, doc, headers = server.request("GET", "/static/index.html")
    assert (code, doc) == (404, {"error": "no such file: index.html"})
    check_headers(headers)


def test_wrong_methods_and_unknown_routes_list_what_is_accepted(server) -> None:
    for path, allowed in METHODS.items():
        code, doc, headers = server.request("DELETE", path)
        assert code == 405
        assert doc == {
            "error": f"DELETE {path}: expected one of the methods {allowed} (docs/console.md)"
        }
        check_headers(headers)
    code, doc, _ = server.request("GET", "/api/nothing")
    assert code == 404
    assert doc == {"error": f"GET /api/nothing: no such route; the API: {API}, WS /api/live"}


def test_a_run_s_products_before_and_after_a_run(server, tmp_path) -> None:
    console = server.console
    for path, message in BEFORE_A_RUN.items():
        code, doc, headers = server.request("GET", path)
        assert (code, doc) == (404, {"error": message}), path
        check_headers(headers)
    code, doc, _ = server.request("GET", "/api/status")
    assert code == 200 and doc == console.status_dict("test-script")
    # The scenario as TOML, a download named after the scenario.
    code, text, headers = server.request("GET", "/api/scenario.toml")
    assert code == 200 and text == console.scenario_text()
    assert headers["content-type"] == "application/toml; charset=utf-8"
    assert headers["content-disposition"] == 'attachment; filename="short-carry.toml"'
    check_headers(headers)
    # A run (closed loop in simulation, as fast as it computes).
    doc = server.ok("POST", "/api/control", {"action": "take"})
    assert doc == console.status_dict("test-script") and doc["controller"] is True
    code, doc, _ = server.request("POST", "/api/go", {})
    assert code == 202 and doc["status"] == "running"
    done = server.wait_status("done", "failed", "stopped", timeout_s=120)
    assert done["status"] == "done", done["message"]
    code, doc, _ = server.request("GET", "/api/run")
    assert code == 200 and doc == json.loads(json.dumps(console.result.to_dict()))
    code, doc, _ = server.request("GET", "/api/run/estimate")
    assert code == 200 and doc == json.loads(json.dumps(console.estimate_doc))
    code, text, headers = server.request("GET", "/api/run/log.jsonl")
    assert code == 200 and text == console.run_log
    assert headers["content-type"] == "application/x-ndjson; charset=utf-8"
    assert headers["content-disposition"] == 'attachment; filename="short-carry-run.jsonl"'
    check_headers(headers)
    code, body, headers = server.get_bytes("/api/run/log.mcap")
    assert code == 200 and body == console.run_log_mcap()
    assert headers["content-type"] == "application/octet-stream"
    assert headers["content-disposition"] == 'attachment; filename="short-carry-run.mcap"'
    code, body, headers = server.get_bytes("/api/run/replay.html")
    assert code == 200 and body == console.replay_html().encode("utf-8")
    assert headers["content-type"] == "text/html; charset=utf-8"
    assert headers["content-disposition"] == 'attachment; filename="short-carry-replay.html"'
    check_headers(headers)
    doc = server.ok("POST", "/api/control", {"action": "release"})
    assert doc["controller"] is False and doc == console.status_dict("test-script")


def test_the_live_socket_refuses_a_bad_client_id(server) -> None:
    url = f"ws://127.0.0.1:{server.port}/api/live?client=not%20ok"
    with connect(url, open_timeout=10) as ws, pytest.raises(ConnectionClosed) as info:
        ws.recv(timeout=10)
    assert info.value.rcvd is not None
    assert (info.value.rcvd.code, info.value.rcvd.reason) == (4400, "bad client id")
