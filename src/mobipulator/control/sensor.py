"""The Sensor interface, the simulated pose camera, and the registry of sensors.

A Sensor is polled by the executor after every control step; it returns the measurements that
have *arrived* since the last poll, each stamped with the world-clock time the frame was *taken*
(so a camera's latency shows as ``arrival - time``). The simulated camera reads the true state of
a :class:`~mobipulator.physics.Physics` when a frame is due, adds seeded Gaussian noise, loses
frames at the configured rate and delivers each ``latency_s`` later: the estimator must fuse it at
its capture time and re-predict to now.

:data:`SENSORS` (declared in :mod:`mobipulator.control.registry`, re-exported here) names the
sensors of a simulated run (``mobipulator run --camera NAME``): each is a factory
``(scenario, physics) -> Sensor``. A new one is one module with its class and factory and one
``SENSORS.register`` call (docs/extending.md).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from mobipulator.control.registry import SENSORS as SENSORS
from mobipulator.physics import Physics
from mobipulator.se2 import FloatArray
from mobipulator.sensing import SensingConfig
from mobipulator.state import State

# Frames due within this of a poll are taken at it (clock rounding of repeated dt additions).
_CLOCK_EPS = 1e-9


@dataclass(frozen=True)
class Measurement:
    """Poses seen in one camera frame.

    Attributes:
        time: [s] world-clock time the frame was taken.
        robot: (3,) [m, m, rad] the robot's pose on the desk, or None when it was not seen.
        sheet: (3,) [m, m, rad] the sheet's pose on the desk, or None when it was not seen.
        position_std_m: [m] standard deviation of each measured x, y.
        angle_std_rad: [rad] standard deviation of each measured heading.
    """

    time: float
    robot: FloatArray | None
    sheet: FloatArray | None
    position_std_m: float
    angle_std_rad: float


@runtime_checkable
class Sensor(Protocol):
    """Anything that measures the world: the simulated camera, the tracker on real frames."""

    def poll(self) -> list[Measurement]:
        """The measurements that arrived since the last poll, oldest first."""
        ...


class SimulatedCamera:
    """A pose camera over a Physics world, per the scenario's ``[sensing]`` table.

    Frames are taken at ``k / rate_hz`` on the world's clock (at the first poll at or after that
    instant: the executor polls after every control step), lost with probability ``dropout``,
    and delivered ``latency_s`` after they were taken. ``blackout`` = (start, end) [s] loses
    every frame taken in that interval (a camera that stops delivering, for tests). The poses
    are the true ones plus Gaussian noise; :class:`~mobipulator.control.rendered_camera.
    RenderedCamera` overrides :meth:`measure` to render the frame and track it.
    """

    def __init__(
        self,
        physics: Physics,
        config: SensingConfig,
        blackout: tuple[float, float] | None = None,
    ) -> None:
        self.physics = physics
        self.config = config
        self.blackout = blackout
        self.rng = np.random.default_rng(config.seed)
        self._next_frame = 0.0
        self._pending: deque[tuple[float, Measurement]] = deque()
        self.frames_taken = 0
        self.frames_lost = 0
        #: [s] when each lost frame was taken (the executor's trace keeps them).
        self.lost_frame_times: list[float] = []

    def poll(self) -> list[Measurement]:
        now = self.physics.time
        cfg = self.config
        if now + _CLOCK_EPS >= self._next_frame:
            self._take(now)
            # One frame per poll: a poll later than a whole period skips the frames it missed.
            periods = np.floor((now + _CLOCK_EPS - self._next_frame) / cfg.period_s) + 1
            self._next_frame += float(periods) * cfg.period_s
        out: list[Measurement] = []
        while self._pending and self._pending[0][0] <= now + _CLOCK_EPS:
            out.append(self._pending.popleft()[1])
        return out

    def _take(self, now: float) -> None:
        cfg = self.config
        self.frames_taken += 1
        # Draw every number of the frame, lost or not, so the noise does not depend on dropout.
        lost = self.rng.random() < cfg.dropout
        noise = self.rng.standard_normal(6)
        b = self.blackout
        if lost or (b is not None and b[0] <= now < b[1]):
            self.frames_lost += 1
            self.lost_frame_times.append(now)
            return
        m = self.measure(now, self.physics.state, noise)
        if m is None:
            self.frames_lost += 1
            self.lost_frame_times.append(now)
            return
        self._pending.append((now + cfg.latency_s, m))

    def measure(self, now: float, state: State, noise: FloatArray) -> Measurement | None:
        """The frame taken at ``now`` of the world in ``state``; ``noise`` (6,) standard normal
        numbers drawn for it. None when nothing could be measured."""
        cfg = self.config
        scale = np.array([cfg.position_noise_m] * 2 + [cfg.angle_noise_rad])
        return Measurement(
            time=now,
            robot=np.asarray(state.T_desk_robot, dtype=float) + noise[:3] * scale,
            sheet=np.asarray(state.T_desk_sheet, dtype=float) + noise[3:] * scale,
            position_std_m=max(cfg.position_noise_m, 1e-5),
            angle_std_rad=max(cfg.angle_noise_rad, 1e-4),
        )


def simulated_camera(scenario: Any, physics: Physics) -> SimulatedCamera:
    """The ``sim`` sensor of :data:`SENSORS`: the scenario's ``[sensing]`` camera over
    ``physics``."""
    return SimulatedCamera(physics, scenario.sensing)
