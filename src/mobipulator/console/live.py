"""The world as the console runs it: any Physics, paced to the wall clock, stoppable, watched.

:class:`LivePhysics` wraps the Physics the executor drives (the ideal or the friction model of
:func:`mobipulator.sim.physics_for`). It changes nothing in the motion: each ``step`` is the inner
model's step. Around it, it

- refuses the next step once Stop was asked for, by raising
  :class:`~mobipulator.control.executor.RunStopped` (the executor's own way for a world to end a
  run: it then leaves the wheels still and reports the stop). The world therefore moves at most
  the control step that was under way when Stop arrived;
- sleeps so that world time runs ``speed`` times as fast as the wall clock (``inf``: no pacing);
- hands the new state to ``publish`` (the console's live view) after every step.

:class:`SensorTap` passes a Sensor's measurements through unchanged and shows each to the live
view (the camera's poses, drawn over the true ones).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.control.executor import RunStopped
from mobipulator.control.sensor import Measurement, Sensor
from mobipulator.geometry import inside_box, inside_desk
from mobipulator.physics import Physics, StepSlip
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: The reason a run stopped from the console gives.
STOP_REASON = "stopped from the console"


def wheel_surfaces(
    robot: Robot, state: State, sheet_size: ArrayLike, desk_size: ArrayLike
) -> list[str]:
    """What each wheel's contact point (wheels 1..4) stands on: "sheet", "desk" or "off" (beyond
    the desk's edge)."""
    wheels = robot.wheel_positions()
    on_sheet = inside_box(se2.apply(state.T_sheet_robot, wheels), 0.5 * np.asarray(sheet_size))
    on_desk = inside_desk(se2.apply(state.T_desk_robot, wheels), desk_size)
    return [
        "sheet" if s >= 0 else ("desk" if d >= 0 else "off")
        for s, d in zip(on_sheet.tolist(), on_desk.tolist(), strict=True)
    ]


class LivePhysics:
    """``inner`` paced at ``speed`` x real time, stopped by ``stop``, shown through ``publish``
    (module docstring). ``publish(time_s, state, wheel_speeds, slip)`` is called from the
    thread that steps the world."""

    def __init__(
        self,
        inner: Physics,
        *,
        speed: float,
        stop: threading.Event,
        publish: Callable[[float, State, FloatArray, StepSlip | None], None],
    ) -> None:
        self.inner = inner
        self.speed = speed
        self.stop = stop
        self.publish = publish
        self._wall0: float | None = None
        self._world0 = inner.time
        #: [s] world time at which Stop was seen (None before).
        self.stopped_at: float | None = None

    @property
    def model(self) -> str | None:
        """The inner model's name (the executor predicts slip for the friction model)."""
        model = getattr(self.inner, "model", None)
        return model if isinstance(model, str) else None

    @property
    def state(self) -> State:
        return self.inner.state

    @property
    def time(self) -> float:
        return self.inner.time

    def reset(self, state: State) -> None:
        self.inner.reset(state)
        self._wall0 = None
        self._world0 = self.inner.time

    def slip(self) -> StepSlip:
        return self.inner.slip()

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        if dt > 0 and self.stop.is_set():
            if self.stopped_at is None:
                self.stopped_at = self.inner.time
            raise RunStopped(STOP_REASON)
        state = self.inner.step(wheel_speeds, dt)
        if dt > 0:
            self._pace()
            slip = self.inner.slip() if hasattr(self.inner, "slip") else None
            self.publish(self.inner.time, state, np.asarray(wheel_speeds, dtype=float), slip)
        return state

    def _pace(self) -> None:
        if not math.isfinite(self.speed):
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now - (self.inner.time - self._world0) / self.speed
            return
        due = self._wall0 + (self.inner.time - self._world0) / self.speed
        # Sleep in short pieces so that a Stop is acted on at once even at low speeds.
        while (left := due - time.monotonic()) > 0 and not self.stop.is_set():
            time.sleep(min(left, 0.01))
        if time.monotonic() - due > 0.5:
            # The host fell behind (a replan, a loaded machine): resume from now, do not rush.
            self._wall0 = time.monotonic() - (self.inner.time - self._world0) / self.speed


class SensorTap:
    """``inner``'s measurements, unchanged, each also given to ``seen``."""

    def __init__(self, inner: Sensor, seen: Callable[[Measurement], None]) -> None:
        self.inner = inner
        self.seen = seen

    def poll(self) -> list[Measurement]:
        out = self.inner.poll()
        for m in out:
            self.seen(m)
        return out

    def __getattr__(self, name: str) -> Any:
        # The executor's trace reads the camera's counters (frames lost, their times).
        return getattr(self.inner, name)
