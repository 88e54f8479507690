"""The HTML replay: self-contained, and in a real browser it shows what the simulation says."""

from __future__ import annotations

import json
import re
from dataclasses import replace

import matplotlib
import numpy as np
import pytest
from viz_support import Page, state_at

from mobipulator.constraints import CONSTRAINT_NAMES
from mobipulator.schedule import Segment
from mobipulator.sim import simulate
from mobipulator.viz import scene
from mobipulator.viz.replay import replay_data, replay_html, save_replay

TOL = 1e-9  # [m], [rad]: the page interpolates exactly what the simulator computes


def _page_data(text: str) -> dict:
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', text, re.S)
    assert m is not None
    return json.loads(m.group(1))


# ------------------------------------------------------------------ the file itself


def test_page_is_self_contained(obstacle_result):
    text = replay_html(obstacle_result)
    assert "__DATA__" not in text and "__SCRIPT__" not in text
    lowered = text.lower()
    for needle in (
        "http:",
        "https:",
        "<link",
        "@import",
        "url(",
        " src=",
        " href=",
        "fetch(",
        "xmlhttprequest",
        "websocket",
    ):
        assert needle not in lowered, needle
    assert not re.search(r"['\"(]//", text)  # protocol-relative addresses
    assert "default-src 'none'" in text  # and the browser may not fetch anything anyway


def test_inline_data_is_the_result(obstacle_result):
    data = _page_data(replay_html(obstacle_result))
    assert data == json.loads(json.dumps(replay_data(obstacle_result)))
    traj = obstacle_result.trajectory
    np.testing.assert_array_equal(np.array(data["samples"]["robot"]), traj.T_desk_robot)
    np.testing.assert_array_equal(np.array(data["samples"]["shape"]), traj.T_sheet_robot)
    np.testing.assert_array_equal(np.array(data["samples"]["t"]), traj.times)
    np.testing.assert_array_equal(
        np.array(data["samples"]["clearances"], dtype=float), traj.clearances
    )
    assert [c["name"] for c in data["constraints"]] == list(CONSTRAINT_NAMES)
    assert data["events"][0]["time"] == obstacle_result.events[0].time
    ev = obstacle_result.events[0]
    assert data["events"][0]["point_desk"] == ev.point_desk.tolist()
    assert data["events"][0]["boundary_desk"] == ev.boundary_desk.tolist()
    assert data["events"][0]["obstacle"] == ev.obstacle is not None
    assert data["status"] == "violated"


def test_infinite_clearances_become_null(carry_result):
    data = replay_data(carry_result)
    C = data["samples"]["clearances"]
    i = CONSTRAINT_NAMES.index("robot_clear_of_obstacles")
    assert all(row[i] is None for row in C)
    assert all(row[0] is not None for row in C)
    json.dumps(data, allow_nan=False)


def test_text_from_files_cannot_break_out_of_the_page(carry_result):
    evil = "</script><script>alert(1)</script> & <!-- __SCRIPT__"
    plan = carry_result.plan.with_segments(
        [Segment(s.wheel_speeds, s.duration, evil) for s in carry_result.plan.segments]
    )
    sc = replace(carry_result.scenario, name="<b>bold</b> __DATA__")
    r = simulate(sc, plan)
    text = replay_html(r)
    assert "<script>alert(1)" not in text and "<b>bold" not in text
    data = _page_data(text)
    assert data["segments"][0]["label"] == evil
    assert data["scenario"]["name"] == "<b>bold</b> __DATA__"
    assert text.count("<script") == 2


# ------------------------------------------------------------------ in Chromium


@pytest.fixture(scope="module")
def empty_result(carry_result):
    return simulate(carry_result.scenario, carry_result.plan.with_segments([]))


@pytest.fixture(scope="module")
def pages(browser, tmp_path_factory, long_result, obstacle_result, empty_result, friction_result):
    d = tmp_path_factory.mktemp("replay")
    opened = {
        "long": Page(browser, save_replay(long_result, d / "long.html")),
        "obstacle": Page(browser, save_replay(obstacle_result, d / "obstacle.html")),
        "empty": Page(browser, save_replay(empty_result, d / "empty.html")),
        "friction": Page(browser, save_replay(friction_result, d / "friction.html")),
    }
    yield opened
    for p in opened.values():
        p.close()


def _check_state(st, result, t):
    T_ref, S_ref, P_ref = state_at(result, t)
    assert st["time"] == pytest.approx(t, abs=1e-12)
    np.testing.assert_allclose(st["robot"], T_ref, atol=TOL)
    np.testing.assert_allclose(st["shape"], S_ref, atol=TOL)
    np.testing.assert_allclose(st["sheet"], P_ref, atol=TOL)
    o = scene.robot_outline(result.plan.robot, T_ref)
    np.testing.assert_allclose(st["robot_footprint"], o.footprint, atol=TOL)
    np.testing.assert_allclose(st["wheels"], o.wheels, atol=TOL)
    np.testing.assert_allclose(
        st["sheet_corners"], scene.sheet_outline(result.scenario.world.sheet_size, P_ref), atol=TOL
    )


def test_loads_without_errors_or_requests(pages):
    for p in pages.values():
        assert p.problems == []
        assert p.requests == [p.url]


def test_set_time_draws_the_simulated_poses(pages, long_result):
    p = pages["long"]
    traj = long_result.trajectory
    rng = np.random.default_rng(11)
    times = [
        0.0,
        float(traj.times[7]),
        *rng.uniform(0, traj.times[-1], 6).tolist(),
        float(traj.times[-1]),
    ]
    starts = np.concatenate([[0.0], np.cumsum(long_result.plan.durations())])[:-1]
    for t in times:
        shown = p.js("t => window.mobipulatorReplay.setTime(t)", t)
        assert shown == pytest.approx(t, abs=1e-12)
        st = p.state()
        _check_state(st, long_result, t)
        k = scene.segment_at(starts, t)
        assert st["segment"] == k
        assert st["label"] == long_result.plan.segments[k].label
        assert st["wheel_speeds"] == list(long_result.plan.segments[k].wheel_speeds)
        now = scene.interpolate_values(traj.times, traj.clearances, t)
        for i, name in enumerate(CONSTRAINT_NAMES):
            if np.isfinite(now[i]):
                assert st["clearances"][name] == pytest.approx(now[i], abs=1e-12)
            else:
                assert st["clearances"][name] is None
        # the panel says the same in words
        label = p.page.inner_text("#segment-label")
        assert label == (long_result.plan.segments[k].label or "(no label)")
    assert p.problems == []


def test_a_plan_without_segments_shows_the_start(pages, empty_result):
    p = pages["empty"]
    assert p.js("window.mobipulatorReplay.setTime(1.0)") == 0.0
    st = p.state()
    _check_state(st, empty_result, 0.0)
    assert st["segment"] is None and st["label"] is None
    assert p.page.inner_text("#segment-label") == "no segments"
    assert p.problems == []


def test_times_outside_are_clamped(pages, long_result):
    p = pages["long"]
    assert p.js("window.mobipulatorReplay.setTime(-3)") == 0.0
    end = float(long_result.trajectory.times[-1])
    assert p.js("window.mobipulatorReplay.setTime(1e9)") == pytest.approx(end)
    _check_state(p.state(), long_result, end)


def test_the_slider_moves_the_robot(pages, long_result):
    p = pages["long"]
    slider = p.page.locator("#slider")
    for t in (1.25, 6.5, 9.0):
        slider.fill(str(t))
        _check_state(p.state(), long_result, t)
    # a real click on the track: wherever it lands, the robot is where the simulation says
    box = slider.bounding_box()
    for frac in (0.2, 0.55, 0.9):
        p.page.mouse.click(box["x"] + 7 + frac * (box["width"] - 14), box["y"] + box["height"] / 2)
        st = p.state()
        assert st["time"] == pytest.approx(
            frac * long_result.end_time, abs=0.01 * long_result.end_time
        )
        _check_state(st, long_result, st["time"])
        assert float(slider.input_value()) == pytest.approx(st["time"])


def test_event_markers_on_the_slider(pages, long_result, obstacle_result):
    p = pages["long"]
    assert p.page.locator("#marks .mark").count() == len(long_result.events) >= 2
    p.page.locator("#marks .mark").nth(1).click()
    st = p.state()
    assert st["time"] == pytest.approx(long_result.events[1].time, abs=1e-12)
    _check_state(st, long_result, st["time"])
    q = pages["obstacle"]
    assert q.page.locator("#marks .mark").count() == 1
    # the run stopped at the event: bands cover what was simulated only
    assert q.page.locator("#bands .band").count() == 2
    assert "sheet_clear_of_obstacles" in q.page.inner_text("#events")
    # the crosses on the canvas stand at the events' witness points
    for page, result in ((p, long_result), (q, obstacle_result)):
        drawn = page.state()["event_markers"]
        np.testing.assert_array_equal(drawn, [e.point_desk for e in result.events])


def test_play_pause_and_speed(browser, tmp_path, long_result):
    """Playback speed on the page's own clock (Playwright's fake clock: performance.now and the
    animation frames advance only when the test says), so a loaded machine changes nothing."""
    p = Page(browser, save_replay(long_result, tmp_path / "clocked.html"), fake_clock=True)
    try:
        p.page.clock.pause_at(p.js("Date.now()") + 1000)  # from here on time moves on request
        p.js("window.mobipulatorReplay.setTime(0)")
        p.page.select_option("#speed", "4")
        assert p.js("window.mobipulatorReplay.speed()") == 4
        p.page.click("#play")
        p.page.clock.run_for(400)
        p.page.click("#play")
        st = p.state()
        assert st["playing"] is False
        # 4 x the page time of the last animation frame in those 0.4 s (frames are 16 ms apart)
        assert 4 * (0.4 - 0.017) <= st["time"] <= 4 * 0.4 + 1e-9
        _check_state(st, long_result, st["time"])
        p.page.clock.run_for(500)  # paused: the page's time does not move
        assert p.js("window.mobipulatorReplay.time()") == st["time"]
        p.js("window.mobipulatorReplay.setSpeed(8)")
        p.js(f"window.mobipulatorReplay.setTime({long_result.end_time - 0.3})")
        p.js("window.mobipulatorReplay.play()")
        p.page.clock.run_for(30)  # 8 x 0.03 s < 0.3 s: still playing
        assert p.js("window.mobipulatorReplay.isPlaying()")
        p.page.clock.run_for(60)
        assert not p.js("window.mobipulatorReplay.isPlaying()")
        assert p.js("window.mobipulatorReplay.time()") == pytest.approx(long_result.end_time)
        with pytest.raises(Exception, match="speed"):
            p.js("window.mobipulatorReplay.setSpeed(-1)")
        assert p.problems == []
    finally:
        p.close()


def test_zoom_about_the_cursor_and_pan(pages):
    p = pages["long"]
    canvas = p.page.locator("#view").bounding_box()
    cx, cy = canvas["x"] + 300, canvas["y"] + 200
    before = p.js("window.mobipulatorReplay.view()")
    under = p.js("q => window.mobipulatorReplay.toWorld(q)", [300, 200])
    p.page.mouse.move(cx, cy)
    p.page.mouse.wheel(0, -300)
    p.wait_until(f"window.mobipulatorReplay.view().scale > {before['scale'] * 1.2}")
    after = p.js("window.mobipulatorReplay.view()")
    # the point under the cursor stays there (to the half pixel the mouse position is rounded to)
    np.testing.assert_allclose(
        p.js("q => window.mobipulatorReplay.toWorld(q)", [300, 200]),
        under,
        atol=0.5 / after["scale"],
    )
    p.page.mouse.down()
    p.page.mouse.move(cx + 80, cy + 30, steps=4)
    p.page.mouse.up()
    panned = p.js("window.mobipulatorReplay.view()")
    assert panned["cx"] == pytest.approx(after["cx"] - 80 / after["scale"])
    assert panned["cy"] == pytest.approx(after["cy"] + 30 / after["scale"])
    p.page.click("#fit")
    p.page.click("#fit")
    assert p.js("window.mobipulatorReplay.view()")["scale"] == pytest.approx(before["scale"])


def _screenshot(page, path):
    from PIL import Image

    page.page.locator("#view").screenshot(path=str(path))
    return np.asarray(Image.open(path).convert("RGB"), dtype=float)


def test_screenshot_shows_the_scene(pages, long_result, obstacle_result, tmp_path):
    for name, result in (("long", long_result), ("obstacle", obstacle_result)):
        p = pages[name]
        p.page.click("#fit")
        if p.js("window.mobipulatorReplay.view()")["scale"] < 1000:  # the desk fit; back to motion
            p.page.click("#fit")
        t = 0.6 * float(result.end_time)
        p.js(f"window.mobipulatorReplay.setTime({t})")
        img = _screenshot(p, tmp_path / f"{name}.png")
        assert img.std() > 20
        packed = img.astype(np.int64) @ np.array([65536, 256, 1])
        assert len(np.unique(packed)) > 30
        st = p.state()
        for k, wheel in enumerate(st["wheels"]):
            centre = np.mean(wheel, axis=0).tolist()
            x, y = p.js("q => window.mobipulatorReplay.toScreen(q)", centre)
            colour = (
                np.array(
                    matplotlib.colors.to_rgb(scene.HAND_COLOUR if k < 2 else scene.FOOT_COLOUR)
                )
                * 255
            )
            patch = img[int(y) - 1 : int(y) + 2, int(x) - 1 : int(x) + 2]
            assert np.abs(patch - colour).max(-1).min() < 30, (name, k)
    ob = obstacle_result.scenario.world.obstacles[0].mean(axis=0).tolist()
    p = pages["obstacle"]
    img = _screenshot(p, tmp_path / "ob.png")
    x, y = p.js("q => window.mobipulatorReplay.toScreen(q)", ob)
    want = np.array(matplotlib.colors.to_rgb(scene.OBSTACLE_FACE)) * 255
    assert np.abs(img[int(y), int(x)] - want).max() < 30


def test_friction_run_shows_the_ideal_ghost_and_the_slip(pages, friction_result):
    p = pages["friction"]
    ideal = friction_result.ideal
    traj = friction_result.trajectory
    assert ideal is not None and traj.slip_speed is not None
    for t in (0.0, 1.3, 3.9, float(traj.times[-1])):
        p.js("t => window.mobipulatorReplay.setTime(t)", t)
        st = p.state()
        real = scene.interpolate_poses(traj.times, traj.T_desk_robot, t)
        np.testing.assert_allclose(st["robot"], real, atol=TOL)
        ghost_robot = scene.interpolate_poses(ideal.times, ideal.T_desk_robot, t)
        ghost_sheet = scene.interpolate_poses(ideal.times, ideal.T_desk_sheet, t)
        np.testing.assert_allclose(st["ideal"]["robot"], ghost_robot, atol=TOL)
        np.testing.assert_allclose(st["ideal"]["sheet"], ghost_sheet, atol=TOL)
        # the slip of the step that ends at the next sample
        k = min(int(np.searchsorted(traj.times, t - 1e-12)), len(traj.times) - 1)
        np.testing.assert_allclose(st["wheel_slip"], traj.slip_speed[k, :4], atol=1e-12)
    # the ghost and the real sheet part ways: the turn while holding slips
    assert np.linalg.norm(np.array(st["ideal"]["sheet"][:2]) - st["sheet"][:2]) > 0.01
    assert p.problems == []


def test_ideal_runs_carry_no_ghost_or_slip(carry_result):
    d = replay_data(carry_result)
    assert d["physics"] == "ideal" and d["ideal"] is None and d["slip"] is None
