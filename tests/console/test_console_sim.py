"""The console in simulation, through its page in Chromium and its API: the desk drawn to scale,
the goal dragged with real pointer events, its validity from the checks of `validate`, Plan,
Go until done with the final poses of `mobipulator run`, Stop by button, Space and Escape."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from console_support import (
    polygon_points,
    rect_corners,
    wait_js,
)

from mobipulator.control.executor import ExecutorOptions, run_closed_loop
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.scenario import load_scenario
from mobipulator.schedule import Plan
from mobipulator.sim import physics_for
from support import run_cli

GOAL = [0.315, 0.21, 0.1]
TESTIDS = (
    "desk goal-sheet goal-x goal-y goal-theta plan-button go-button stop-button run-status message"
).split()


@pytest.fixture(scope="module")
def module_page(browser, server):
    """One page for the module, holding control; fails on any console error at the end."""
    pg = browser.new_page(viewport={"width": 1200, "height": 800})
    problems: list[str] = []
    pg.on("console", lambda m: problems.append(m.text) if m.type in ("error", "warning") else None)
    pg.on("pageerror", lambda e: problems.append(str(e)))
    pg.goto(server.url)
    wait_js(pg, "document.querySelector('#control').textContent.startsWith('you')")
    pg.client = pg.evaluate("sessionStorage.getItem('mobipulator-console-client')")
    yield pg
    pg.close()
    assert problems == []


@pytest.fixture
def page(module_page, server):
    """The page in control, the goal back at the file's (which drops any plan)."""
    pg = module_page
    pg.evaluate("document.activeElement && document.activeElement.blur()")
    server.ok("POST", "/api/control", {"action": "take"}, client=pg.client)
    server.wait_status("idle", "planned", "done", "stopped", "failed")
    server.ok("POST", "/api/scenario", {"goal": GOAL}, client=pg.client)
    pg.wait_for_selector("[data-testid=run-status]:text-is('idle')")
    wait_js(pg, "document.querySelector('[data-testid=goal-x]').value === '0.3150'")
    return pg


def desk_scale(pg, desk_size) -> tuple[float, float, float]:
    """(metres per CSS pixel, x and y of the desk's origin on screen) from the drawing's
    transform, checked to be to scale (the same metres per pixel along x and y, no skew)."""
    a, b, c, d, e, f = pg.evaluate(
        "(() => { const m = document.getElementById('world-layer').getScreenCTM();"
        " return [m.a, m.b, m.c, m.d, m.e, m.f]; })()"
    )
    assert b == pytest.approx(0, abs=1e-9) and c == pytest.approx(0, abs=1e-9)
    assert d == pytest.approx(-a, rel=1e-9)  # to scale, y up
    box = pg.locator("#desk-rect").bounding_box()  # the desk with its 2 mm outline
    assert box["width"] / a == pytest.approx(desk_size[0] + 0.002, abs=1e-4)
    assert box["height"] / a == pytest.approx(desk_size[1] + 0.002, abs=1e-4)
    return 1.0 / a, e, f


def to_screen(pg, desk_size, p) -> tuple[float, float]:
    k, x0, y0 = desk_scale(pg, desk_size)
    return x0 + p[0] / k, y0 - p[1] / k


def test_page_draws_the_desk_to_scale_with_wheel_surfaces(page, server) -> None:
    for tid in TESTIDS:
        assert page.locator(f"[data-testid={tid}]").count() == 1, tid
    assert page.locator("[data-testid=run-status]").text_content() == "idle"
    st = server.status()
    assert st["status"] == "idle" and st["goal"] == GOAL and st["valid"] is True
    sc = st["scene"]
    assert sc["desk"] == [0.60, 0.45] and sc["sheet_size"] == [0.210, 0.148]
    desk_scale(page, sc["desk"])
    goal = polygon_points(page.locator("[data-testid=goal-sheet]").get_attribute("points"))
    assert np.allclose(goal, rect_corners(GOAL, sc["sheet_size"]), atol=1e-4)
    sheet = polygon_points(page.locator("#live-sheet").get_attribute("points"))
    assert np.allclose(sheet, rect_corners([0.275, 0.20, 0.0], sc["sheet_size"]), atol=1e-4)
    # The robot stands with its hands (wheels 1, 2) on the sheet, its feet on the desk.
    wheels = page.locator("#start-robot polygon.wheel")
    assert [wheels.nth(i).get_attribute("class") for i in range(4)] == [
        "wheel on-sheet",
        "wheel on-sheet",
        "wheel on-desk",
        "wheel on-desk",
    ]
    # Wheel 1 (front left) is drawn where the robot's geometry puts it.
    w1 = polygon_points(wheels.nth(0).get_attribute("points")).mean(0)
    assert np.allclose(w1, [0.14 + 0.06, 0.20 + 0.045], atol=1e-4)


def test_drag_the_goal_ghost_with_the_pointer(page, server) -> None:
    desk = server.status()["scene"]["desk"]
    k, _, _ = desk_scale(page, desk)
    x, y = to_screen(page, desk, GOAL)
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 30, y - 10, steps=6)
    page.mouse.move(x + 60, y - 20, steps=6)
    page.mouse.up()
    want = [GOAL[0] + 60 * k, GOAL[1] + 20 * k]
    st = server.wait_for(
        lambda: (s := server.status())["goal"] != GOAL and s, 5, "the dragged goal"
    )
    assert st["goal"][:2] == pytest.approx(want, abs=1.5 * k)
    assert st["goal"][2] == pytest.approx(GOAL[2], abs=1e-9)  # a move keeps the heading
    wait_js(
        page,
        f"Math.abs(parseFloat(document.querySelector('[data-testid=goal-x]').value) - "
        f"{st['goal'][0]}) < 1e-4",
    )
    assert float(page.locator("[data-testid=goal-y]").input_value()) == pytest.approx(
        st["goal"][1], abs=1e-4
    )
    assert st["valid"] is True


def test_press_and_drag_on_the_desk_sets_position_and_heading(page, server) -> None:
    desk = server.status()["scene"]["desk"]
    k, _, _ = desk_scale(page, desk)
    target = [0.45, 0.30]  # outside the ghost: a press there places the goal
    x, y = to_screen(page, desk, target)
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 20, y - 20, steps=5)  # up and to the right on screen: +45 degrees
    page.mouse.move(x + 40, y - 40, steps=5)
    page.mouse.up()
    st = server.wait_for(lambda: (s := server.status())["goal"] != GOAL and s, 5, "the new goal")
    assert st["goal"][:2] == pytest.approx(target, abs=1.5 * k)
    assert st["goal"][2] == pytest.approx(math.pi / 4, abs=0.03)
    theta = float(page.locator("[data-testid=goal-theta]").input_value())
    assert theta == pytest.approx(math.degrees(st["goal"][2]), abs=0.01)


def test_the_robots_start_is_dragged_the_same_way(page, server) -> None:
    desk = server.status()["scene"]["desk"]
    k, _, _ = desk_scale(page, desk)
    start = [0.14, 0.20, 0.0]
    x, y = to_screen(page, desk, [start[0] - 0.03, start[1]])  # on the robot's body
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x, y - 5, steps=3)
    page.mouse.move(x, y - 10, steps=3)  # 10 px up: +y on the desk
    page.mouse.up()
    st = server.wait_for(
        lambda: (s := server.status())["robot_start"] != start and s, 5, "the new start"
    )
    assert st["robot_start"] == pytest.approx([start[0], start[1] + 10 * k, 0.0], abs=1.5 * k)
    assert st["valid"] is True
    # The live view (the world before Go) is at the new start.
    assert st["robot"] == pytest.approx(st["robot_start"], abs=1e-9)
    server.ok("POST", "/api/scenario", {"robot_start": start}, client=page.client)


def test_an_invalid_goal_shows_the_reason_of_validate_and_go_stays_disabled(
    page, server, scenario_file, tmp_path, capsys
) -> None:
    desk = server.status()["scene"]["desk"]
    # While dragged off the desk, the ghost turns red with the reason before it is dropped.
    x, y = to_screen(page, desk, GOAL)
    page.mouse.move(x, y)
    page.mouse.down()
    x2, _ = to_screen(page, desk, [0.58, 0.21])
    page.mouse.move(x2, y, steps=8)
    page.wait_for_selector("[data-testid=goal-sheet][data-valid=false]", timeout=5000)
    assert "outside" in page.locator("[data-testid=goal-reason]").text_content()
    page.mouse.up()
    # Typed exactly: the same message as `mobipulator validate` on a file with that goal.
    page.fill("[data-testid=goal-x]", "0.55")
    page.press("[data-testid=goal-x]", "Enter")
    st = server.wait_for(
        lambda: (s := server.status())["goal"][0] == 0.55 and s, 5, "the typed goal"
    )
    assert st["valid"] is False and st["key"] == "sheet.goal"
    bad = tmp_path / "bad.toml"
    bad.write_text(scenario_file.read_text().replace("goal = [0.315,", "goal = [0.55,"))
    code, _, err = run_cli(capsys, "validate", str(bad))
    assert code == 2
    assert err.strip().endswith(st["reason"])
    page.wait_for_selector("[data-testid=goal-sheet].invalid")
    assert page.locator("[data-testid=go-button]").is_disabled()
    assert page.locator("[data-testid=plan-button]").is_disabled()
    assert st["reason"] in page.locator("[data-testid=goal-reason]").text_content()
    assert st["reason"] in page.locator("[data-testid=message]").text_content()
    # Go from the API is refused with the reason too.
    code, doc, _ = server.request("POST", "/api/go", {}, client=page.client)
    assert code == 409 and st["reason"] in doc["error"]


def test_plan_draw_scrub_go_done_equals_the_library_run(page, server, scenario_file) -> None:
    page.click("[data-testid=plan-button]")
    page.wait_for_selector("[data-testid=run-status]:text-is('planned')", timeout=30000)
    code, doc, _ = server.request("GET", "/api/plan")
    assert code == 200
    plan = Plan.from_dict(doc["plan"])
    assert doc["duration_s"] == pytest.approx(plan.duration)
    page.wait_for_selector("[data-testid=plan-segment]")
    tube = page.locator("[data-testid=plan-tube]")
    assert float(tube.get_attribute("stroke-width")) == pytest.approx(
        2 * ExecutorOptions().tube_position_m
    )
    assert page.locator("[data-testid=plan-segment]").count() >= 1
    # The plan's last sample is the planner's end: the sheet at its goal.
    end = doc["samples"]["sheet"][-1]
    assert np.allclose(end[:2], GOAL[:2], atol=3e-3)
    # Scrubbing to the middle draws the plan's state there.
    page.locator("[data-testid=plan-scrub]").fill(str(plan.duration / 2))
    page.wait_for_selector("#scrub-ghost:not([hidden])")
    assert "/" in page.locator("[data-testid=plan-time]").text_content()
    page.click("[data-testid=go-button]")
    page.wait_for_selector("[data-testid=run-status]:text-is('done')", timeout=60000)
    st = server.status()
    sc = load_scenario(scenario_file)
    world = physics_for(sc, "ideal")
    ref = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), ExecutorOptions(), plan)
    assert np.allclose(st["sheet"], ref.final.T_desk_sheet, atol=1e-9, rtol=0)
    assert np.allclose(st["robot"], ref.final.T_desk_robot, atol=1e-9, rtol=0)
    assert st["goal_error"] == pytest.approx(list(ref.goal_error), abs=1e-12)
    # The page's live drawing ends on the world's final sheet.
    wait_js(page, "document.querySelector('#live-sheet').getAttribute('points') !== ''")
    drawn = polygon_points(page.locator("#live-sheet").get_attribute("points"))
    assert np.allclose(drawn, rect_corners(st["sheet"], st["scene"]["sheet_size"]), atol=2e-5)
    assert "goal error" in page.locator("[data-testid=result]").text_content()
    # The run's estimate: its final sheet and the 2-sigma ellipse of its position, drawn.
    code, est, _ = server.request("GET", "/api/run/estimate")
    assert code == 200
    assert np.allclose(est["final_sheet"], ref.estimate.T_desk_sheet, atol=1e-9, rtol=0)
    cov = ref.trace.est_cov_sheet[-1]
    assert sorted(est["ellipse"]["radii"]) == pytest.approx(
        sorted(2 * np.sqrt(np.linalg.eigvalsh(cov))), rel=1e-9
    )
    page.wait_for_selector("[data-testid=estimate-ellipse]")
    assert page.locator("[data-testid=estimate-path]").count() == 1


def test_go_without_a_plan_ends_where_mobipulator_run_ends(server, scenario_file, capsys) -> None:
    server.ok("POST", "/api/control", {"action": "take"})
    server.ok("POST", "/api/scenario", {"goal": GOAL})  # an edit drops any plan
    assert server.status()["has_plan"] is False
    server.ok("POST", "/api/go", {})
    st = server.wait_status("done", "failed", timeout_s=60)
    code, out, _ = run_cli(capsys, "run", str(scenario_file), "--json")
    cli = json.loads(out)
    assert st["status"] == ("done" if code == 0 else "failed")
    assert st["sheet"] == pytest.approx(cli["final"]["sheet"], abs=1e-9)
    assert st["robot"] == pytest.approx(cli["final"]["robot"], abs=1e-9)
    assert st["goal_error"][0] == pytest.approx(cli["goal_error"]["position_m"], abs=1e-12)
    code, run, _ = server.request("GET", "/api/run")
    assert code == 200 and run["status"] == cli["status"] and run["replans"] == cli["replans"]
    server.ok("POST", "/api/control", {"action": "release"})


@pytest.mark.parametrize("how", ["button", "Space", "Escape"])
def test_stop_half_way_stops_the_world_within_one_control_step(page, server, how) -> None:
    page.click("[data-testid=go-button]")
    server.wait_for(
        lambda: (s := server.status())["status"] == "running" and (s["robot"] != [0.14, 0.2, 0.0]),
        30,
        "the robot moving",
    )
    # The robot moves: the carry is under way (it takes seconds of world time).
    if how == "button":
        page.click("[data-testid=stop-button]")
    else:
        page.keyboard.press(how)
    st = server.wait_status("stopped", "done", "failed", timeout_s=10)
    assert st["status"] == "stopped", st["message"]
    page.wait_for_selector("[data-testid=run-status]:text-is('stopped')", timeout=5000)
    stop = st["stop"]
    dt = ExecutorOptions().control_step_s
    assert stop["stopped_at_s"] is not None
    # The world moved at most the control step under way when Stop arrived.
    assert stop["stopped_at_s"] - stop["requested_at_s"] <= dt + 1e-9
    assert stop["end_time_s"] == pytest.approx(stop["stopped_at_s"], abs=1e-9)
    assert st["goal_error"][0] > 1e-3  # it did stop short of the goal
    before = server.status()["sheet"]
    page.wait_for_timeout(200)
    assert server.status()["sheet"] == before  # nothing moves after the stop
    assert "stopped from the console" in page.locator("[data-testid=message]").text_content()
