"""What the console's pages see live: the world's latest state, and the sockets' wake-ups.

:class:`LiveView` holds the latest state of the world a page draws (world time, poses, wheel
speeds, slip, the surfaces under the wheels, the camera's latest poses, the executor's
estimate, an open-loop drive's progress) and the camera's latest frame, counts its changes
(``version``: a socket sends the state when it moved) and wakes the pages' sockets after a
change (of the live state or of the console's status). It writes under the console's lock,
handed in, so that a status message and the state it describes are read together.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.console.camera_view import CameraView
from mobipulator.console.live import wheel_surfaces
from mobipulator.control.sensor import Measurement
from mobipulator.physics import StepSlip
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.state import State


@dataclass
class LiveState:
    """The latest state of the world the page shows."""

    time_s: float = 0.0
    state: State | None = None
    wheel_speeds: list[float] = field(default_factory=lambda: [0.0] * 4)
    slip: list[float] | None = None
    surfaces: list[str] = field(default_factory=list)
    seen: dict[str, Any] | None = None
    estimate: dict[str, Any] | None = None  # the executor's, closed loop (time, poses, ellipse)
    drive: dict[str, Any] | None = None  # open loop on the robot: the plan's progress, STATUS
    server_time: float = 0.0


def pose_list(T: Any) -> list[float]:
    """A pose (x [m], y [m], theta [rad], theta wrapped) as the page's JSON list."""
    return [float(v) for v in se2.wrap_pose(np.asarray(T, dtype=float))]


class LiveView:
    """The live state of the console's pages and their wake-ups (module docstring).

    Args:
        lock: the console's lock (every write here holds it).
    """

    def __init__(self, lock: threading.RLock) -> None:
        self.lock = lock
        self.state = LiveState()
        self.version = 0
        #: Called (from any thread) after the live state changed: the sockets' wake-ups.
        self.watchers: set[Callable[[], None]] = set()
        #: The camera's latest frame (a closed-loop camera that renders or reads images: the
        #: robot's, or the simulated ``render`` camera).
        self.camera = CameraView(changed=self._camera_changed)

    def show_state(
        self, t: float, state: State, w: FloatArray, slip: StepSlip | None, sc: Scenario | None
    ) -> None:
        """The world at world time ``t`` [s]: ``state``, wheel speeds ``w`` [rad/s], the step's
        slip (or None) and the surfaces under the wheels (on the desk of ``sc``, if any)."""
        surfaces = (
            wheel_surfaces(sc.robot, state, sc.world.sheet_size, sc.world.desk_size)
            if sc is not None
            else []
        )
        with self.lock:
            lv = self.state
            lv.time_s, lv.state, lv.server_time = float(t), state, time.time()
            lv.wheel_speeds = [float(v) for v in w]
            lv.slip = None if slip is None else [float(v) for v in slip.wheel_slip_speed]
            lv.surfaces = surfaces
            self.version += 1
        self.wake()

    def show_measurement(self, m: Measurement) -> None:
        """The camera's latest poses (sent with the next state)."""
        with self.lock:
            self.state.seen = {
                "time": m.time,
                "robot": None if m.robot is None else pose_list(m.robot),
                "sheet": None if m.sheet is None else pose_list(m.sheet),
            }

    def show_estimate(self, estimate: dict[str, Any] | None) -> None:
        """The executor's latest estimate (sent with the next state)."""
        with self.lock:
            self.state.estimate = estimate

    def show_drive(self, drive: dict[str, Any] | None) -> None:
        """An open-loop robot run's progress (sent with the next state)."""
        with self.lock:
            self.state.drive = drive

    def show_wheel_speeds(self, w: FloatArray) -> None:
        """The commanded wheel speeds [rad/s] alone (the poses were shown as the camera saw
        them)."""
        with self.lock:
            self.state.wheel_speeds = [float(v) for v in w]
            self.version += 1
        self.wake()

    def _camera_changed(self) -> None:
        with self.lock:
            self.version += 1
        self.wake()

    def wake(self) -> None:
        """Tell the sockets that the status or the live state changed (from any thread)."""
        with self.lock:
            watchers = list(self.watchers)
        for wake in watchers:
            wake()

    def to_dict(self) -> dict[str, Any]:
        """The live state message (``type`` "state")."""
        camera = self.camera.summary()
        with self.lock:
            lv = self.state
            st = lv.state
            return {
                "type": "state",
                "version": self.version,
                "t_world": lv.time_s,
                "t_server": lv.server_time,
                "robot": None if st is None else pose_list(st.T_desk_robot),
                "sheet": None if st is None else pose_list(st.T_desk_sheet),
                "wheel_speeds": lv.wheel_speeds,
                "slip": lv.slip,
                "surfaces": lv.surfaces,
                "seen": lv.seen,
                "estimate": lv.estimate,
                "drive": lv.drive,
                "camera": camera,
            }
