"""The tracker in its thread (`robot run-closed --device`): rendered frames from a stream in, timed
poses out; a stream that ends or fails makes the sensor stop the run, naming the camera."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from control_support import scenario, start_of
from test_rendered_camera import _require_opencv

from mobipulator import se2
from mobipulator.control.executor import RunStopped
from mobipulator.hardware.robot_link import ClockedSensor, WorldClock
from mobipulator.perception.sources import Frame, FrameSource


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
    _require_opencv()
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
    before = time.monotonic()
    delay = 0.05  # the camera's own exposure-to-frame delay
    cam = TrackerCamera(source, Tracker(layout), feed, "/dev/video7", delay).start()
    wait_for(feed)
    frames = feed.take_raw()
    assert len(frames) == 2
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
