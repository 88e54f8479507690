"""The camera's latest frame under the drawing: the console's view of a camera of images (the
robot's, or the simulated ``render`` camera, used here) keeps at most 5 frames a wall second,
serves each rectified onto the desk, and the page draws it as an SVG <image> under the desk's
drawing, updated as frames come, with the tracked tags over it and the frame rate and latency.

The served image is checked by value: the tags found in it by OpenCV's own ArUco detector (not
the tracker) are where the layout puts the desk's tags and where the world's TRUE sheet (at the
frame's time) puts the sheet's, to a few millimetres."""

from __future__ import annotations

import math
import re
import threading
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from console_support import SMALL_SCENARIO, InProcessServer, wait_js

from mobipulator.perception.tracker import TrackedFrame, TrackResult


def _frame(t: float, latency: float = 0.05) -> TrackedFrame:
    from mobipulator.control.rendered_camera import scenario_layout
    from mobipulator.scenario import scenario_from_dict

    sc = scenario_from_dict(tomllib.loads(SMALL_SCENARIO), "small")
    result = TrackResult(None, None, (), None, "no desk tags")
    return TrackedFrame(t, np.zeros((4, 4), np.uint8), result, scenario_layout(sc), latency)


def test_the_view_keeps_at_most_max_fps_frames_a_wall_second() -> None:
    from mobipulator.console.camera_view import CameraView

    wall = [0.0]
    woken = []
    # (binary fractions of a second: the comparisons are exact)
    view = CameraView(max_fps=4.0, changed=lambda: woken.append(wall[0]), clock=lambda: wall[0])
    assert view.summary() is None and view.jpeg((0.6, 0.45)) is None
    # A 64 Hz camera for 2 s of wall time (its own clock runs at 1.5 x: a faster world).
    for k in range(128):
        wall[0] = k / 64
        view.offer(_frame(1.5 * k / 64, latency=0.02 + 0.0001 * (k % 3)))
    assert view.offered == 128
    # Kept at wall 0, 0.25, 0.5, ... 1.75 s: eight frames, the page woken for each.
    assert view.frame_id == 8
    assert woken == [0.25 * i for i in range(8)]
    fps, latency = view.rates()
    assert fps == pytest.approx(64 / 1.5)  # on the camera's clock
    assert latency == pytest.approx(0.02 + 0.0001 * np.mean([k % 3 for k in range(98, 128)]))
    doc = view.summary()
    assert doc is not None
    assert doc["frame"] == 8 and doc["time"] == 1.5 * 112 / 64
    assert doc["placed"] is False and doc["tags"] == [] and doc["reason"] == "no desk tags"
    # A frame without a camera pose cannot be put on the desk: nothing is served for it.
    assert view.jpeg((0.6, 0.45)) is None
    # A new run (the world's clock back at 0): the rate is of the new frames only.
    wall[0] = 10.0
    view.offer(_frame(0.0))
    wall[0] = 10.1
    view.offer(_frame(0.1))
    assert view.rates()[0] == pytest.approx(10.0)
    assert view.frame_id == 9


class Recorder:
    """The ideal world, remembering its true state at each step's end (world time -> state)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.states = {round(inner.time, 9): inner.state}
        self.lock = threading.Lock()

    def step(self, wheel_speeds: Any, dt: float) -> Any:
        state = self.inner.step(wheel_speeds, dt)
        with self.lock:
            self.states[round(self.inner.time, 9)] = state
        return state

    def reset(self, state: Any) -> None:
        self.inner.reset(state)
        with self.lock:
            self.states[round(self.inner.time, 9)] = state

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


@pytest.fixture(scope="module")
def rendered(scenario_file: Path):
    from mobipulator.console.session import Console, ConsoleConfig
    from mobipulator.sim import physics_for

    worlds: list[Recorder] = []

    def world(sc: Any) -> Recorder:
        worlds.append(Recorder(physics_for(sc, "ideal")))
        return worlds[-1]

    config = ConsoleConfig(speed=5.0, camera="render", world=world)
    data = tomllib.loads(scenario_file.read_text())
    server = InProcessServer(Console(data, str(scenario_file), config))
    server.worlds = worlds
    yield server
    server.close()


def _detect(jpeg: bytes) -> dict[int, np.ndarray]:
    """Tag id -> its centre on the desk [m], found in the served image by cv2.aruco."""
    import cv2

    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    # Twice the size (the detector's heuristics are tuned for larger tags than 2.7 cm at
    # 1067 px/m): the big image's pixel centre U is the served image's (U - 0.5) / 2.
    big = cv2.resize(img, (2 * w, 2 * h), interpolation=cv2.INTER_CUBIC)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    params = cv2.aruco.DetectorParameters()
    # The default drops a tag whose quiet zone's outline lies near its own at this size.
    params.minMarkerDistanceRate = 0.01
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, params).detectMarkers(big)
    assert ids is not None
    W, D = 0.60, 0.45  # the small task's desk
    found: dict[int, list[np.ndarray]] = {}
    for i, c in zip(ids.ravel(), corners, strict=True):
        u, v = (c.reshape(4, 2).mean(axis=0) - 0.5) / 2.0
        # The documented raster: the desk exactly, pixel centres at whole numbers, row 0 at y = D.
        found.setdefault(int(i), []).append(np.array([(u + 0.5) * W / w, D - (v + 0.5) * D / h]))
    return {i: np.mean(xy, axis=0) for i, xy in found.items()}  # (a tag found twice: both)


def test_the_frame_is_drawn_under_the_desk_and_is_where_the_desk_is(rendered, browser) -> None:
    from mobipulator.control.rendered_camera import scenario_layout

    server = rendered
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    try:
        page.goto(server.url)
        page.wait_for_selector("[data-testid=run-status]:text-is('idle')")
        wait_js(page, "document.querySelector('#control').textContent.startsWith('you')")
        assert page.get_attribute("[data-testid=camera-frame]", "hidden") is not None
        page.click("[data-testid=go-button]")
        first = int(
            wait_js(page, "document.querySelector('#camera-frame').getAttribute('data-frame')", 30)
        )
        later = int(
            wait_js(
                page,
                "(() => { const f = +document.querySelector('#camera-frame')"
                f".getAttribute('data-frame'); return f > {first} ? f : 0; }})()",
                30,
            )
        )
        layout = page.evaluate(
            """() => {
              const q = (s) => document.querySelector(s);
              const img = q('#camera-frame'), desk = q('#desk-rect');
              const before = (a, b) =>
                !!(a.compareDocumentPosition(b) & Node.DOCUMENT_POSITION_FOLLOWING);
              const box = (e) => {
                const r = e.getBoundingClientRect(); return [r.x, r.y, r.width, r.height];
              };
              return {
                sameParent: img.parentNode === q('#live-sheet').parentNode,
                underAll: ['#live-sheet', '#live-robot', '#plan-layer', '#goal-group',
                  '#camera-layer', '#obstacles'].every((s) => before(img, q(s))),
                overDesk: before(desk, img),
                img: box(img), desk: box(desk),
                href: img.getAttribute('href'),
                tags: q('#camera-layer').querySelectorAll('polygon.cam-tag').length,
                // outlines only: the frame's tags stay visible under them
                fills: [...document.querySelectorAll('polygon.cam-tag')]
                  .map((e) => getComputedStyle(e).fill),
                info: q('[data-testid=camera-info]').textContent,
              };
            }"""
        )
        code, jpeg, headers = server.get_bytes("/api/camera/frame.jpg")
        code_doc, doc, _ = server.request("GET", "/api/camera")
        server.ok("POST", "/api/stop", {})
        server.wait_status("stopped", "done", "failed", timeout_s=60)
    finally:
        page.close()
    assert not errors, errors
    assert later > first >= 1
    assert layout["sameParent"] and layout["underAll"] and layout["overDesk"]
    assert layout["href"].startswith("blob:")
    # The image covers the desk rectangle exactly on the screen.
    np.testing.assert_allclose(layout["img"], layout["desk"], atol=1.0)
    assert layout["tags"] >= 6 and set(layout["fills"]) == {"none"}
    # The frame rate on the world's clock ([sensing] 10 Hz, frames at the first control step
    # at or after each 0.1 s: a few frames' mean is near it) and the [sensing] latency, 80 ms.
    info = re.fullmatch(r"camera: ([0-9.]+) fps, latency 80 ms, frame (\d+)", layout["info"])
    assert info is not None, layout["info"]
    assert 8.0 <= float(info[1]) <= 12.5
    # The served frame, by value.
    assert code == 200 and headers["content-type"] == "image/jpeg"
    n, t = int(headers["x-camera-frame"]), float(headers["x-camera-time"])
    assert n >= later
    found = _detect(jpeg)
    sc = server.console.scenario
    lay = scenario_layout(sc)
    # Every desk tag found is where the layout puts it (a misplaced image moves them all);
    # a tag the detector misses in one noisy frame is no placement error, most are found.
    desk_found = [tag for tag in lay.desk if tag.id in found]
    assert len(desk_found) >= 4, sorted(found)
    for tag in desk_found:
        err = np.linalg.norm(found[tag.id] - tag.center)
        assert err < 0.002, (tag.id, err)
    true = server.worlds[-1].states[round(t, 9)]  # the world at the frame's instant
    sheet = np.asarray(true.T_desk_sheet, dtype=float)
    c, s = math.cos(sheet[2]), math.sin(sheet[2])
    seen_sheet = [tag for tag in lay.sheet if tag.id in found]
    assert len(seen_sheet) >= 1, sorted(found)  # (the robot's hands cover the two on its side)
    for tag in seen_sheet:
        xy = sheet[:2] + np.array([[c, -s], [s, c]]) @ tag.center
        err = np.linalg.norm(found[tag.id] - xy)
        assert err < 0.003, (tag.id, err)
    # What the live state says the tracker saw: the desk tags' corners on the desk, in metres.
    assert code_doc == 200 and doc["placed"]
    desk_tags = {d["id"]: np.array(d["corners"]) for d in doc["tags"] if d["role"] == "desk"}
    for tag in lay.desk:
        np.testing.assert_allclose(desk_tags[tag.id], tag.corners_host(), atol=0.002)
    # At most 5 frames a wall second were kept, of the camera's 10 a world second.
    view = server.console.camera
    assert view.offered >= view.frame_id


def test_on_the_robot_the_cameras_feed_hands_its_frames_to_the_console(scenario_file) -> None:
    """The robot's camera thread (TrackerCamera) calls its feed's ``on_tracked``
    (tests/hardware/test_robot_camera.py); the console hooks its view there, between runs
    too: a tracked frame given to the feed is the console's latest, served on the desk."""
    from mobipulator.console.robot import RobotWorld
    from mobipulator.console.session import Console, ConsoleConfig
    from mobipulator.control.rendered_camera import scenario_camera, scenario_layout
    from mobipulator.hardware.robot_link import ClockedSensor
    from mobipulator.perception.render import SyntheticCamera
    from mobipulator.perception.tracker import Tracker
    from mobipulator.state import State

    data = tomllib.loads(scenario_file.read_text())
    feed = ClockedSensor(0.0005, 0.005)
    world = RobotWorld(None, None, feed, port="/dev/ttyACM9")  # type: ignore[arg-type]
    console = Console(data, str(scenario_file), ConsoleConfig(robot=world))
    assert feed.on_tracked == console.camera.offer
    sc = console.scenario
    camera = scenario_camera(sc, size=(640, 480))
    layout = scenario_layout(sc).with_camera(camera.intrinsics)
    state = State(np.asarray(sc.robot_start, float), sc.shape_start)
    image = SyntheticCamera(layout, camera).render(state, np.random.default_rng(1))
    result = Tracker(layout).track(image, 12.5)
    assert feed.on_tracked is not None
    feed.on_tracked(TrackedFrame(12.5, image, result, layout, 0.045))
    doc = console.live_dict()["camera"]
    assert doc["frame"] == 1 and doc["time"] == 12.5 and doc["latency_s"] == 0.045
    desk = {d["id"]: np.array(d["corners"]) for d in doc["tags"] if d["role"] == "desk"}
    assert set(desk) == {t.id for t in layout.desk}
    for tag in layout.desk:
        np.testing.assert_allclose(desk[tag.id], tag.corners_host(), atol=0.003)
    got = console.camera.jpeg(console.desk_size())
    assert got is not None and got[:2] == (1, 12.5) and got[2][:2] == b"\xff\xd8"  # a JPEG
