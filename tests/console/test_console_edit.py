"""Edit and keep, on the page: obstacles drawn (rectangles, polygons), moved and deleted with the
pointer, desk size typed, the scenario saved as TOML and loaded back (upload), the run's log and
replay page downloaded."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from console_support import ROOT, polygon_points, wait_js

from mobipulator.scenario import scenario_from_dict


def screen_of(pg):
    """Desk metres -> screen pixels, and metres per pixel, from the drawing's transform."""
    a, _, _, d, e, f = pg.evaluate(
        "(() => { const m = document.getElementById('world-layer').getScreenCTM();"
        " return [m.a, m.b, m.c, m.d, m.e, m.f]; })()"
    )
    return (lambda p: (e + a * p[0], f + d * p[1])), 1.0 / a


@pytest.fixture(scope="module")
def page(browser, server, scenario_file: Path):
    server.wait_status("idle", "planned", "done", "stopped", "failed")
    pg = browser.new_page(viewport={"width": 1200, "height": 800})
    problems: list[str] = []
    # (Chromium logs every refused request, "Failed to load resource: ... 400": the refused
    # upload below makes one; any other error or warning fails the module.)
    pg.on(
        "console",
        lambda m: (
            problems.append(m.text)
            if m.type in ("error", "warning") and "status of 400" not in m.text
            else None
        ),
    )
    pg.on("pageerror", lambda e: problems.append(str(e)))
    pg.goto(server.url)
    pg.client = pg.evaluate("sessionStorage.getItem('mobipulator-console-client')")
    server.ok("POST", "/api/control", {"action": "take"}, client=pg.client)
    wait_js(pg, "document.querySelector('#control').textContent.startsWith('you')")
    yield pg
    # Leave the shared server with the file's scenario.
    server.ok("POST", "/api/control", {"action": "take"})
    code, doc, _ = server.request(
        "PUT", f"/api/scenario?name={scenario_file}", raw=scenario_file.read_bytes()
    )
    assert code == 200, doc
    server.ok("POST", "/api/control", {"action": "release"})
    pg.close()
    assert problems == []


def obstacles(server) -> list[np.ndarray]:
    return [np.array(P) for P in server.status()["scene"]["obstacles"]]


def test_draw_move_and_delete_a_rectangle(page, server) -> None:
    at, k = screen_of(page)
    page.click("[data-testid=draw-rect]")
    x0, y0 = at([0.45, 0.05])
    x1, y1 = at([0.55, 0.10])
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move((x0 + x1) / 2, (y0 + y1) / 2, steps=4)
    page.mouse.move(x1, y1, steps=4)
    page.mouse.up()
    server.wait_for(lambda: len(obstacles(server)) == 1, 5, "the obstacle")
    (rect,) = obstacles(server)
    want = np.array([[0.45, 0.05], [0.55, 0.05], [0.55, 0.10], [0.45, 0.10]])
    assert np.allclose(rect, want, atol=1.5 * k)
    page.wait_for_selector("[data-testid=obstacle-0]")
    drawn = polygon_points(page.locator("[data-testid=obstacle-0]").get_attribute("points"))
    assert np.allclose(drawn, rect, atol=1e-5)
    # Drag it 40 px to the left.
    cx, cy = at(rect.mean(0))
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx - 20, cy, steps=4)
    page.mouse.move(cx - 40, cy, steps=4)
    page.mouse.up()
    server.wait_for(lambda: not np.allclose(obstacles(server)[0], rect), 5, "the move")
    moved = obstacles(server)[0]
    assert np.allclose(moved - rect, [[-40 * k, 0.0]] * 4, atol=1.5 * k)
    # It stays selected: Delete removes it.
    page.click("[data-testid=delete-obstacle]")
    server.wait_for(lambda: obstacles(server) == [], 5, "the deletion")
    page.wait_for_selector("[data-testid=obstacle-0]", state="detached")


def test_draw_a_polygon_by_clicks(page, server) -> None:
    at, k = screen_of(page)
    page.click("[data-testid=draw-poly]")
    corners = [[0.05, 0.40], [0.15, 0.40], [0.10, 0.43]]
    for p in corners[:2]:
        page.mouse.click(*at(p))
    page.mouse.dblclick(*at(corners[2]))
    server.wait_for(lambda: len(obstacles(server)) == 1, 5, "the polygon")
    assert np.allclose(obstacles(server)[0], corners, atol=1.5 * k)
    assert server.status()["valid"] is True  # far from the task
    server.ok("POST", "/api/scenario", {"obstacles": []}, client=page.client)


def test_desk_size_typed_redraws_and_is_checked(page, server) -> None:
    page.fill("[data-testid=desk-w]", "0.7")
    page.press("[data-testid=desk-w]", "Enter")
    server.wait_for(lambda: server.status()["scene"]["desk"] == [0.7, 0.45], 5, "the desk")
    wait_js(page, "document.getElementById('desk-rect').getAttribute('width') === '0.7'")
    # A desk too small for the sheet's start is refused with the reader's reason.
    page.fill("[data-testid=desk-w]", "0.3")
    page.press("[data-testid=desk-w]", "Enter")
    st = server.wait_for(lambda: (s := server.status())["valid"] is False and s, 5, "refusal")
    assert st["key"] == "sheet.start" or st["key"] == "robot.start", st["reason"]
    page.wait_for_selector("[data-testid=go-button]:disabled")
    server.ok("POST", "/api/scenario", {"desk_size": [0.6, 0.45]}, client=page.client)
    page.evaluate("document.activeElement.blur()")


def test_save_as_toml_and_load_it_back(page, server) -> None:
    server.ok("POST", "/api/scenario", {"goal": [0.32, 0.205, 0.05]}, client=page.client)
    before = server.status()
    code, text, headers = server.request("GET", "/api/scenario.toml")
    assert code == 200 and 'filename="short-carry.toml"' in headers["content-disposition"]
    data = tomllib.loads(text)
    assert data["sheet"]["goal"] == [0.32, 0.205, 0.05]
    sc = scenario_from_dict(data, "saved")
    assert list(sc.world.desk_size) == before["scene"]["desk"]
    # Load another scenario through the page's file input, then the saved one back.
    other = ROOT / "scenarios" / "a4-carry.toml"
    page.set_input_files("[data-testid=upload]", str(other))
    server.wait_for(lambda: server.status()["name"] == "a4-carry", 5, "the upload")
    assert server.status()["scene"]["desk"] == [0.8, 0.6]
    page.wait_for_selector("[data-testid=scenario-name]:text-is('a4-carry')")
    code, doc, _ = server.request(
        "PUT", "/api/scenario?name=saved.toml", raw=text.encode(), client=page.client
    )
    assert code == 200, doc
    after = server.status()
    assert after["goal"] == before["goal"] and after["scene"] == before["scene"]
    assert after["name"] == "short-carry" and after["source"] == "saved.toml"


def test_a_file_that_is_not_a_scenario_is_refused_on_the_page(page, server) -> None:
    page.set_input_files(
        "[data-testid=upload]",
        files=[{"name": "notes.toml", "mimeType": "text/plain", "buffer": b"[desk]\nsize = 3\n"}],
    )
    # The message box may still show an earlier test's error: wait for this upload's.
    message = "document.querySelector('[data-testid=message]')"
    assert wait_js(page, f"{message}.textContent.startsWith('notes.toml: ')")
    assert "error" in (page.locator("[data-testid=message]").get_attribute("class") or "")
    assert server.status()["name"] == "short-carry"


def test_download_the_run_log_and_its_replay_page(page, server, tmp_path) -> None:
    assert server.request("GET", "/api/run/log.jsonl")[0] in (200, 404)
    page.click("[data-testid=go-button]")
    page.wait_for_selector("[data-testid=run-status]:text-is('done')", timeout=60000)
    code, run, _ = server.request("GET", "/api/run")
    code, text, headers = server.request("GET", "/api/run/log.jsonl")
    assert code == 200 and "attachment" in headers["content-disposition"]
    lines = [json.loads(line) for line in text.splitlines()]
    kinds = {line["kind"] for line in lines}
    assert {"note", "estimate", "plan", "event", "result"} <= kinds
    result = next(line for line in lines if line["kind"] == "result")
    assert result["final"] == run["final"] and result["status"] == "exact"
    # The same run as MCAP (docs/logs.md), written by the run recorder: it reads back whole.
    import urllib.request

    from mobipulator.logs.messages import pose_of
    from mobipulator.logs.reader import log_info, read_log

    auth = {"X-Console-Client": "test-script", "Authorization": f"Bearer {server.token}"}
    req = urllib.request.Request(server.base.rstrip("/") + "/api/run/log.mcap", headers=auth)
    with urllib.request.urlopen(req, timeout=30) as r:
        assert "run.mcap" in r.headers["content-disposition"]
        (tmp_path / "run.mcap").write_bytes(r.read())
    c = read_log(tmp_path / "run.mcap")
    assert c.complete and log_info(c).outcome["final"] == run["final"]
    sheet = [
        pose_of(m.translation, m.rotation) for m in c.of("/tf/true") if m.child_frame_id == "sheet"
    ][-1]
    np.testing.assert_allclose(sheet, run["final"]["sheet"], atol=1e-9)
    code, html, headers = server.request("GET", "/api/run/replay.html")
    assert code == 200 and "attachment" in headers["content-disposition"]
    assert html.startswith("<!DOCTYPE html>") and "mobipulator console run: short-carry" in html
    page.wait_for_selector("[data-testid=run-log]:not([hidden])")
    page.wait_for_selector("[data-testid=run-log-mcap]:not([hidden])")
    page.wait_for_selector("[data-testid=run-replay]:not([hidden])")
