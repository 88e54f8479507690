"""The tracker in its thread (`robot run-closed --device`): rendered frames from a stream in, timed
poses out; a stream that ends or fails makes the sensor stop the run, naming the camera."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.control.executor import RunStopped
from mobipulator.hardware.robot_link import ClockedSensor, WorldClock
from mobipulator.perception.sources import Frame, FrameSource
from mobipulator.scenario import Scenario, load_scenario
from mobipulator.state import State
from support import ROOT, require_module


def scenario(name: str) -> Scenario:
    return load_scenario(ROOT / "scenarios" / f"{name}.toml")


def start_of(sc: Scenario) -> State:
    return State(np.asarray(sc.robot_start, float).copy(), sc.shape_start)


class RenderedStream(FrameSource):
    """``count`` rendered frames of one state, then the end of the stream (or an error)."""

    def __init__(self, images: list[np.ndarray], error: Exception | None = None) -> None:
        self.images = images
        self.error = error
        self.closed = False

    def __iter__(self) -> Iterator[Frame]:
        for k, img in enumerate(self.images):
            yield Frame(k / 30.0, img)
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        self.closed = True


def wait_for(feed: ClockedSensor, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while feed.failure() is None and time.monotonic() < deadline:
        time.sleep(0.02)


@pytest.mark.parametrize("error", [None, OSError("device unplugged")])
def test_tracked_poses_arrive_timed_and_the_streams_end_stops_the_run(error) -> None:
    require_module("cv2")
    from mobipulator.control.rendered_camera import scenario_camera, scenario_layout
    from mobipulator.hardware.robot_camera import TrackerCamera
    from mobipulator.perception.render import SyntheticCamera
    from mobipulator.perception.tracker import Tracker

    sc = scenario("a4-corner")
    camera = scenario_camera(sc)
    layout = scenario_layout(sc).with_camera(camera.intrinsics)
    state = start_of(sc)
    rng = np.random.default_rng(0)
    images = [SyntheticCamera(layout, camera).render(state, rng) for _ in range(2)]
    source = RenderedStream(images, error)
    feed = ClockedSensor(0.0005, 0.005)
    tracked: list = []  # what a live view gets (the console's: the frame under the drawing)
    feed.on_tracked = lambda f: tracked.append((f, time.monotonic()))
    before = time.monotonic()
    delay = 0.05  # the camera's own exposure-to-frame delay
    cam = TrackerCamera(source, Tracker(layout), feed, "/dev/video7", delay).start()
    wait_for(feed)
    frames = feed.take_raw()
    assert len(frames) == 2
    assert [f.time for f, _ in tracked] == [taken for taken, _, _ in frames]
    for k, (f, seen) in enumerate(tracked):
        assert f.image is images[k] and f.layout is layout
        # the fitted camera pose and the intrinsics place the frame on the desk
        assert f.result.camera_pose is not None and f.result.intrinsics is not None
        centre = f.result.camera_pose.center_desk
        assert np.linalg.norm(centre - camera.pose.center_desk) < 0.01
        # from the exposure (read less the delay) to the poses: at least the delay
        assert delay <= f.latency_s <= seen - f.time
    assert feed.sheet_look == ("tags", "none")  # the sheet's own tags: its heading is known
    for taken, robot, sheet in frames:
        assert before - delay <= taken <= time.monotonic() - delay
        assert robot is not None and sheet is not None
        assert float(se2.distance(robot, state.T_desk_robot)[0]) < 0.002
        assert float(se2.distance(sheet, state.T_desk_sheet)[0]) < 0.001
    feed.clock = WorldClock(before)
    with pytest.raises(RunStopped) as stop:
        feed.poll()
    text = str(stop.value)
    assert "/dev/video7" in text
    assert ("device unplugged" in text) if error else ("stream ended" in text)
    cam.close()
    assert source.closed


def test_a_camera_delay_out_of_range_is_refused() -> None:
    from mobipulator.errors import InvalidValueError
    from mobipulator.hardware.robot_camera import TrackerCamera

    with pytest.raises(InvalidValueError, match="delay_s"):
        TrackerCamera(RenderedStream([]), None, ClockedSensor(0.001, 0.01), "x", -0.1)  # type: ignore[arg-type]


def test_the_executors_estimate_picks_the_outlines_half_turn_candidate() -> None:
    """A plain sheet (no tags) turned 2.9 rad: alone, the tracker reports its twin (heading in
    (-pi/2, pi/2], and then the previous frame's); with the feed's prior (the executor's
    estimate, asked on the polling thread only) the true heading."""
    require_module("cv2")
    from mobipulator.control.rendered_camera import scenario_camera, scenario_layout
    from mobipulator.hardware.robot_camera import TrackerCamera
    from mobipulator.perception.render import SyntheticCamera
    from mobipulator.perception.tracker import Tracker

    sc = scenario("a4-corner")
    camera = scenario_camera(sc)
    layout = scenario_layout(sc, sheet="plain").with_camera(camera.intrinsics)
    assert layout.sheet == ()  # tracked by its outline
    start = start_of(sc)
    sheet = start.T_desk_sheet.copy()
    sheet[2] = 2.9
    state = State(se2.compose(sheet, start.T_sheet_robot), start.T_sheet_robot)
    image = SyntheticCamera(layout, camera).render(state, np.random.default_rng(5))

    def headings(feed: ClockedSensor) -> list[float]:
        cam = TrackerCamera(RenderedStream([image, image]), Tracker(layout), feed, "cam").start()
        wait_for(feed)
        cam.close()
        frames = feed.take_raw()
        assert len(frames) == 2
        out = []
        for _, _, s in frames:
            assert s is not None
            assert float(np.hypot(*(s[:2] - sheet[:2]))) < 0.001
            out.append(float(s[2]))
        return out

    assert headings(ClockedSensor(0.0005, 0.005)) == pytest.approx([2.9 - np.pi] * 2, abs=0.005)
    asked_on: list[threading.Thread] = []

    def estimate() -> np.ndarray:
        asked_on.append(threading.current_thread())
        return sheet + np.array([0.004, -0.003, -0.6])  # 0.6 rad off: still the right one

    feed = ClockedSensor(0.0005, 0.005)
    feed.set_sheet_prior(estimate)
    assert headings(feed) == pytest.approx([2.9] * 2, abs=0.005)
    assert asked_on == [threading.main_thread()]  # never on the camera's thread
    # the console's robot mode shows how the sheet was seen
    from mobipulator.console.robot import RobotWorld

    assert feed.sheet_look == ("outline", "half-turn")
    health = RobotWorld(object(), None, feed).health()  # type: ignore[arg-type]
    assert health["sheet"] == {"source": "outline", "symmetry": "half-turn"}


def test_the_sheet_prior_is_asked_at_each_poll_copied_and_expires() -> None:
    from mobipulator.console.robot import _TappedFeed
    from mobipulator.errors import InvalidValueError

    feed = ClockedSensor(0.0005, 0.005, prior_max_age_s=0.2)
    assert feed.sheet_prior() is None
    pose = np.array([0.3, 0.2, 1.0])
    seen: list[object] = []
    # the console's robot mode hands the executor its tapped feed: the prior reaches the feed
    tapped = _TappedFeed(feed, seen.append)
    tapped.set_sheet_prior(lambda: pose)
    first = feed.sheet_prior()
    assert first is not None and first.tolist() == [0.3, 0.2, 1.0]
    pose[2] = 1.5  # the estimate moves in place: the camera's copy does not
    assert first[2] == 1.0 and feed.sheet_prior()[2] == 1.0  # type: ignore[index]
    assert tapped.poll() == []
    assert feed.sheet_prior()[2] == 1.5  # type: ignore[index]
    tapped.set_sheet_prior(lambda: None)  # no estimate: no prior
    assert feed.sheet_prior() is None
    tapped.set_sheet_prior(lambda: pose)
    time.sleep(0.25)  # no poll since (the run ended): the tracker falls back on its own
    assert feed.sheet_prior() is None
    with pytest.raises(InvalidValueError, match="prior_max_age_s"):
        ClockedSensor(0.001, 0.01, prior_max_age_s=float("nan"))
