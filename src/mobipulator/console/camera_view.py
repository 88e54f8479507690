"""The camera's latest frame for the page: throttled, rectified onto the desk, as JPEG.

A camera of the closed loop (the robot's :class:`~mobipulator.hardware.robot_camera.
TrackerCamera` through its feed, or the simulated :class:`~mobipulator.control.rendered_camera.
RenderedCamera`) hands each tracked frame to its ``on_tracked`` hook; :meth:`CameraView.offer`
is that hook. It only keeps a reference (the camera's thread, the control loop's in simulation,
never waits for a picture), and at most :data:`MAX_FPS` frames a wall-clock second: a frame
arriving sooner after the last one kept is counted (frame rate, latency) and dropped.

The page asks for the frame it was told of (``GET /api/camera/frame.jpg``); the first request
rectifies it onto the desk (:func:`mobipulator.perception.desk_view.rectify_to_desk`, at most
:data:`MAX_PX` pixels on the desk's longer side) and encodes it, off the event loop; later
requests of the same frame get the same bytes. What the tracker found is sent as desk
coordinates with the live state (:meth:`CameraView.summary`): each detected tag's corners (the
rays through its corners met with the plane of its host: the desk, the sheet, or the robot's
plate at its tag's height) and the edge points the sheet's outline was fitted to.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from mobipulator.perception.tracker import TrackedFrame

#: Frames kept (and served) a wall-clock second at most.
MAX_FPS = 5.0
#: Pixels of the served image along the desk's longer side.
MAX_PX = 640
#: Frames over which the frame rate and the latency are averaged.
WINDOW = 30
#: Outline edge points sent at most (every k-th).
MAX_EDGE_POINTS = 200


def _round(points: Any) -> list[list[float]]:
    return [[round(float(x), 5), round(float(y), 5)] for x, y in np.asarray(points).reshape(-1, 2)]


class CameraView:
    """The latest camera frame, kept at most ``max_fps`` times a wall second (module docstring).

    Args:
        max_fps: frames kept a wall-clock second at most.
        max_px: [px] the served image's longer side.
        changed: called (from the camera's thread) after a frame was kept: the page's wake-up.
        clock: the wall clock [s] the throttle reads (monotonic).
    """

    def __init__(
        self,
        max_fps: float = MAX_FPS,
        max_px: int = MAX_PX,
        changed: Callable[[], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.period_s = 1.0 / max_fps
        self.max_px = max_px
        self.changed = changed
        self.clock = clock
        self._lock = threading.Lock()
        self._frame: TrackedFrame | None = None
        self._kept_at = -float("inf")
        self._times: deque[float] = deque(maxlen=WINDOW)  # the frames' own times (fps)
        self._latencies: deque[float] = deque(maxlen=WINDOW)
        #: Number of the frame kept last (0: none yet); frames offered, kept.
        self.frame_id = 0
        self.offered = 0
        self._jpeg: tuple[int, tuple[float, float], bytes] | None = None
        self._summary: tuple[int, dict[str, Any]] | None = None

    def offer(self, frame: TrackedFrame) -> None:
        """The cameras' ``on_tracked`` hook: count ``frame``; keep it unless one was kept less
        than ``1 / max_fps`` wall seconds ago."""
        with self._lock:
            self.offered += 1
            if self._times and frame.time < self._times[-1]:
                self._times.clear()  # a new run: the world's clock began again
            self._times.append(float(frame.time))
            self._latencies.append(float(frame.latency_s))
            now = self.clock()
            if now - self._kept_at < self.period_s:
                return
            self._kept_at = now
            self._frame = frame
            self.frame_id += 1
        if self.changed is not None:
            self.changed()

    def rates(self) -> tuple[float | None, float | None]:
        """(frames per second of the camera's clock, mean latency [s]) over the last frames."""
        with self._lock:
            times = list(self._times)
            lat = list(self._latencies)
        fps = None
        if len(times) >= 2 and times[-1] > times[0]:
            fps = (len(times) - 1) / (times[-1] - times[0])
        return fps, (sum(lat) / len(lat) if lat else None)

    def summary(self) -> dict[str, Any] | None:
        """What the page draws of the frame kept last (None before the first): ``frame`` (its
        number: ``GET /api/camera/frame.jpg?frame=N``), ``time`` [s, the camera's clock],
        ``fps``, ``latency_s``, ``tags`` ({id, role, corners [m]}), ``outline`` (edge points
        [m]), ``reprojection_px``, ``reason`` (why a pose is missing), ``offered`` (frames
        the camera gave)."""
        with self._lock:
            frame, n, offered = self._frame, self.frame_id, self.offered
            cached = self._summary
        if frame is None:
            return None
        if cached is None or cached[0] != n:
            cached = (n, self._describe(frame, n))
            with self._lock:
                self._summary = cached
        fps, latency = self.rates()
        return {**cached[1], "fps": fps, "latency_s": latency, "offered": offered}

    def _describe(self, frame: TrackedFrame, n: int) -> dict[str, Any]:
        from mobipulator.perception.desk_view import image_to_desk

        r = frame.result
        tags: list[dict[str, Any]] = []
        outline: list[list[float]] = []
        if r.camera_pose is not None and r.intrinsics is not None:
            roles = {i: role for role, ids in r.seen.items() for i in ids}
            robot_height = frame.layout.robot.height
            for m in r.markers:
                role = roles.get(m.id)
                if role is None:
                    continue  # a tag the layout does not know
                height = robot_height if role == "robot" else 0.0
                corners = image_to_desk(r.intrinsics, r.camera_pose, m.corners_px, height)
                if np.all(np.isfinite(corners)):
                    tags.append({"id": int(m.id), "role": role, "corners": _round(corners)})
            if r.sheet_outline is not None and len(r.sheet_outline.edge_points):
                pts = r.sheet_outline.edge_points
                k = max(1, len(pts) // MAX_EDGE_POINTS)
                outline = _round(pts[::k])
        return {
            "frame": n,
            "time": float(frame.time),
            "tags": tags,
            "outline": outline,
            "placed": r.camera_pose is not None and r.intrinsics is not None,
            "reprojection_px": r.reprojection_px,
            "reason": r.reason,
        }

    def jpeg(self, desk_size: tuple[float, float]) -> tuple[int, float, bytes] | None:
        """(frame number, its time [s], the JPEG) of the frame kept last, rectified onto the
        desk of ``desk_size`` [m]; None before the first frame, or when the tracker could not
        place the camera in it (no pose: the frame cannot be put on the desk)."""
        from mobipulator.perception.desk_view import DeskRaster, encode_jpeg, rectify_to_desk

        with self._lock:
            frame, n, cached = self._frame, self.frame_id, self._jpeg
        if frame is None:
            return None
        desk = (float(desk_size[0]), float(desk_size[1]))
        if cached is not None and cached[0] == n and cached[1] == desk:
            return n, float(frame.time), cached[2]
        r = frame.result
        if r.camera_pose is None or r.intrinsics is None:
            return None
        raster = DeskRaster.fit(desk, self.max_px)
        image = rectify_to_desk(frame.image, r.intrinsics, r.camera_pose, raster, background=40)
        data = encode_jpeg(image)
        with self._lock:
            if self.frame_id == n:
                self._jpeg = (n, desk, data)
        return n, float(frame.time), data
