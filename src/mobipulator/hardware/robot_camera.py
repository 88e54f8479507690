"""The real camera in the closed loop: the tracker on a live stream, in its own thread.

:class:`TrackerCamera` reads frames from a :class:`~mobipulator.perception.sources.FrameSource`
(a V4L2 device, as ``mobipulator track --device``), tracks each with the layout's
:class:`~mobipulator.perception.tracker.Tracker` and hands the poses to a
:class:`~mobipulator.hardware.robot_link.ClockedSensor`, stamped with the monotonic time the frame
was read less the camera's own delay (taken) and the time its poses were ready (available):
the executor fuses them at the first and sees them at the second, as with the simulated
camera's latency. Each tracked frame (image, fitted camera pose, latency) then goes to the
feed's ``on_tracked`` hook, when one is set (the console draws it under the desk). The sheet's
prior for its outline's half-turn choice is the feed's
:meth:`~mobipulator.hardware.robot_link.ClockedSensor.sheet_prior` (the executor's estimate).

A stream that ends or fails makes the sensor raise :class:`~mobipulator.control.executor.
RunStopped` at its next poll (the run stops, naming it); a camera that keeps running but stops
delivering frames is the executor's own "camera lost" (predict only, stop past the uncertainty
bound).
"""

from __future__ import annotations

import threading
import time

from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.hardware.robot_link import ClockedSensor
from mobipulator.perception.sources import FrameSource
from mobipulator.perception.tracker import TrackedFrame, Tracker


class TrackerCamera:
    """The tracker over ``source`` in a background thread, feeding ``feed``.

    Args:
        source: an open frame source (a device).
        tracker: the layout's tracker.
        feed: where the poses go.
        name: how the camera is named in a message ("/dev/video0").
        delay_s: [s] from the exposure to the moment the driver hands the frame over (a USB
            webcam's own latency, tens of ms): subtracted from the time it was read.
    """

    def __init__(
        self,
        source: FrameSource,
        tracker: Tracker,
        feed: ClockedSensor,
        name: str,
        delay_s: float = 0.0,
    ) -> None:
        if not is_finite_number(delay_s) or not 0 <= delay_s <= 1:
            raise InvalidValueError("delay_s", delay_s, "0..1 s")
        self.delay_s = float(delay_s)
        self.source = source
        self.tracker = tracker
        self.feed = feed
        self.name = name
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> TrackerCamera:
        self._thread = threading.Thread(target=self._run, name="mobipulator-camera", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            for frame in self.source:
                taken = time.monotonic() - self.delay_s
                if self._stop.is_set():
                    return
                if self.feed.on_image is not None:
                    self.feed.on_image(taken, frame.image)
                # The closed loop's estimate (when a run polls the feed) picks the outline's
                # half-turn candidate; else the tracker uses its previous frame.
                prior = self.feed.sheet_prior()
                result = self.tracker.track(frame.image, frame.time, sheet_prior=prior)
                source = result.sheet_source
                look = None if source is None else (source, result.sheet_symmetry or "none")
                ready = time.monotonic()
                self.feed.push(taken, ready, result.robot, result.sheet, result.reason, look)
                hook = self.feed.on_tracked
                if hook is not None:  # after the poses: a view never delays the loop's poses
                    layout = self.tracker.layout
                    hook(TrackedFrame(taken, frame.image, result, layout, ready - taken))
        except Exception as exc:  # the device went away, a frame of the wrong size, ...
            if not self._stop.is_set():
                self.feed.fail(f"the camera {self.name} failed: {exc}")
            return
        if not self._stop.is_set():
            self.feed.fail(f"the camera {self.name} stopped delivering frames (its stream ended)")

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.source.close()
