"""The robot as the console's world: ``robot run-closed``'s loop, with a Stop that acts at once.

:class:`RobotWorld` runs :func:`~mobipulator.hardware.robot_link.run_robot_closed_loop` (the
executor over the robot link, seen through the camera's clocked feed) on a connected
:class:`~mobipulator.hardware.link.Link`, exactly as ``mobipulator robot run-closed`` does, with
two additions that a page needs:

- **Stop acts now.** The executor only looks at the world between two windows (0.1 s on the
  robot), and by then it may have queued the next one. :class:`GuardedLink` sits between the
  executor and the link: once the console's stop event is set it refuses every QUEUE_SEGMENT,
  START and SET_PULSES (the executor gets :class:`~mobipulator.control.executor.RunStopped`,
  its own safe-stop path), and the thread that received the Stop writes STOP itself at once
  (:meth:`~mobipulator.hardware.link.Link.send_now`: not after the reply another thread's
  request waits for, nor at the drive's next poll), then a thread of its own confirms it from
  STATUS (:func:`~mobipulator.hardware.driver.stop_and_confirm`). The refusal is the link's
  write gate, under the lock every frame is written with, so no frame that starts the wheels
  can follow the STOP on the wire in that run. The time from the request to the confirmation
  is shown on the page.
- **Live poses.** The camera's measurements are shown as the executor receives them.

Open loop (``--open-loop``), :meth:`RobotWorld.run_open` streams the page's plan through
:func:`~mobipulator.hardware.driver.run_plan` (``robot run``'s driver) over the same
:class:`GuardedLink`, told of the Stop (``stop_requested``) so that the refused window or the
board idle at the STOP ends the run INTERRUPTED, STOP confirmed. The page sees the plan's
progress and each STATUS (board time, pulses, queue); the camera is optional: with one its
poses are shown as they arrive, without one the planned poses along the plan, marked as such.

The link (the board's watchdog stops the servos 250 ms after the last frame) and the run's own
STOP confirmation on every exit path are the robot link's, unchanged.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

from mobipulator.console.live import STOP_REASON
from mobipulator.control.executor import RunStopped
from mobipulator.control.sensor import Measurement
from mobipulator.hardware import protocol as p
from mobipulator.hardware.driver import stop_and_confirm
from mobipulator.hardware.link import Link

if TYPE_CHECKING:
    from mobipulator.console.session import Console
    from mobipulator.hardware.calibration import Calibration
    from mobipulator.hardware.driver import RunProgress, RunResult, RunSettings
    from mobipulator.hardware.robot_link import (
        ClockedSensor,
        RobotRunOutcome,
        RunLog,
        WindowOptions,
    )
    from mobipulator.logs.plan_run import PlanRunLog
    from mobipulator.scenario import Scenario
    from mobipulator.state import State


#: The frames that set wheels turning: refused once Stop was asked for (by type code:
#: SET_STOP_PULSES is a subclass of SET_PULSES's message, and it must pass).
WHEEL_STARTERS = frozenset({p.MsgType.QUEUE_SEGMENT, p.MsgType.START, p.MsgType.SET_PULSES})


class GuardedLink:
    """``link`` for one run, refusing to start wheels once ``stop`` is set (module docstring).

    The refusal is installed as the link's write gate until :meth:`close`: it holds for every
    thread that writes on the link, and is decided under the lock the STOP is written with.
    """

    def __init__(self, link: Link, stop: threading.Event) -> None:
        self._link = link
        self._stop = stop
        link.gate = self._gate
        #: The board's latest STATUS (asked by whoever drives: shown on the page).
        self.last_status: p.Status | None = None

    @property
    def stopped(self) -> bool:
        """Stop was asked for: no window starts any more."""
        return self._stop.is_set()

    def _gate(self, message: p.Message) -> None:
        if message.TYPE in WHEEL_STARTERS and self._stop.is_set():
            raise RunStopped(STOP_REASON)

    def status(self, **kw: Any) -> p.Status:
        st: p.Status = self._link.status(**kw)
        self.last_status = st
        return st

    def halt(self) -> int:
        """STOP on the wire now, from the calling thread, whatever request another thread waits
        for (the stop event is set already); its tag. Unconfirmed: see :meth:`confirm`."""
        return self._link.send_now(p.Stop())

    def confirm(self, stop_pulses_us: tuple[int, ...], timeout_s: float) -> p.Status:
        """Stop pulses, STOP again (the first could be lost), and the STATUS that shows them."""
        return stop_and_confirm(self._link, stop_pulses_us, timeout_s)

    def close(self) -> None:
        """The run is over: the link's gate is taken away."""
        if self._link.gate == self._gate:
            self._link.gate = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._link, name)


class _TappedFeed:
    """The camera feed, each measurement also shown to ``seen``; every other attribute (the
    clock, the log, ``on_pose`` the robot link sets) is the feed's own."""

    def __init__(self, inner: ClockedSensor, seen: Callable[[Measurement], None]) -> None:
        object.__setattr__(self, "_inner", inner)
        object.__setattr__(self, "_seen", seen)

    def poll(self) -> list[Measurement]:
        out = self._inner.poll()
        for m in out:
            self._seen(m)
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self._inner, name, value)


class RobotWorld:
    """The robot behind ``link`` (connected), seen through ``sensor``.

    Args:
        link: the connected link (kept open for the console's life).
        calibration: the servo calibration.
        sensor: the camera's clocked feed (the tracker's, or a virtual world's); None: no
            camera (open loop only).
        port: the port's name (shown on the page).
        window: the robot link's windows.
        truth: the true state when known (the virtual world); else the camera's last poses.
        camera_timeout_s: [s] how long to wait for the first frame showing robot and sheet.
        stop_timeout_s: [s] how long Stop waits for STATUS to show the stop.
        drive: how an open-loop run streams the plan (``robot run``'s settings).
    """

    def __init__(
        self,
        link: Link,
        calibration: Calibration,
        sensor: ClockedSensor | None,
        *,
        port: str = "",
        window: WindowOptions | None = None,
        truth: Callable[[], State] | None = None,
        camera_timeout_s: float = 3.0,
        stop_timeout_s: float = 1.0,
        drive: RunSettings | None = None,
    ) -> None:
        self.link = link
        self.calibration = calibration
        self.sensor = sensor
        self.port = port
        self.window = window
        self.truth = truth
        self.camera_timeout_s = camera_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.drive = drive
        self.guard: GuardedLink | None = None
        self._frames: list[float] = []  # monotonic arrival of the last frames
        self._lock = threading.Lock()
        self.last_error = ""

    def attach_camera(self, hook: Callable[[Any], None]) -> None:
        """Hand every tracked frame of the camera (its feed's ``on_tracked``: image, camera
        pose, latency), between runs too, to ``hook``; a feed without images (the virtual
        world's poses), and without a camera there is none."""
        if self.sensor is not None and hasattr(self.sensor, "on_tracked"):
            self.sensor.on_tracked = hook

    def run(
        self, console: Console, scenario: Scenario, plan: Any, log: RunLog | None = None
    ) -> RobotRunOutcome:
        """One closed-loop run of ``scenario`` (tracking ``plan`` first when given), written
        to ``log``."""
        from mobipulator.errors import InvalidValueError
        from mobipulator.hardware.robot_link import run_robot_closed_loop

        if self.sensor is None:
            raise InvalidValueError("--layout", None, "a camera for a closed-loop run")
        guard = self._guard(console)
        feed = _TappedFeed(self.sensor, lambda m: self._show(console, scenario, m))
        try:
            return run_robot_closed_loop(
                scenario,
                cast(Link, guard),
                self.calibration,
                cast("ClockedSensor", feed),
                window=self.window,
                options=console.executor_options(),
                plan=plan,
                truth=self.truth,
                camera_timeout_s=self.camera_timeout_s,
                log=log,
                observer=console.live_observer(scenario, plan is not None),
            )
        except Exception as exc:
            self.last_error = str(exc)
            raise
        finally:
            self._unguard(guard)

    def _guard(self, console: Console) -> GuardedLink:
        """The guarded link of the run that begins (a Stop asked for before it is kept)."""
        guard = GuardedLink(self.link, console.stop_event)
        self.guard = guard
        return guard

    def _unguard(self, guard: GuardedLink) -> None:
        guard.close()
        if self.guard is guard:
            self.guard = None

    def run_open(
        self,
        console: Console,
        plan: Any,
        show: Callable[[RunProgress, p.Status | None, bool], None],
        log: RunLog | None = None,
        record: PlanRunLog | None = None,
    ) -> RunResult:
        """Stream ``plan`` open loop (``robot run``'s :func:`run_plan`) over a guarded link;
        ``show(progress, status, measured)`` after every STATUS, with the camera's new poses
        shown first when there is a camera (``measured``); the link's frames and the segments
        also to ``record`` (``robot run --log FILE.mcap``'s log) when given."""
        from mobipulator.hardware.driver import RunSettings, run_plan

        guard = self._guard(console)
        sc = console.scenario
        sensor = self.sensor

        def progress(pr: RunProgress) -> None:
            if sensor is not None and sc is not None:
                for _taken, robot, sheet in sensor.take_raw():
                    m = Measurement(
                        pr.elapsed_s, robot, sheet, sensor.position_std_m, sensor.angle_std_rad
                    )
                    self._show(console, sc, m)
                    if log is not None:
                        log.write("measurement", pr.elapsed_s, robot=robot, sheet=sheet)
            show(pr, guard.last_status, sensor is not None)

        def on_segment(seg: Any, t_s: float) -> None:
            if record is not None:
                record.on_segment(seg, t_s)
            if log is not None:
                log.write(
                    "command",
                    t_s - t0,
                    segment=None if seg is None else seg.index,
                    pulse_us=None if seg is None else list(seg.pulse_us),
                )

        if sensor is not None:
            sensor.take_raw()  # frames from before this run (nobody polls between runs)
        t0 = time.monotonic()
        link_log = getattr(self.link, "log", None)
        if record is not None:  # the run's frames to its MCAP log, as robot run's link does
            self.link.log = record.frames
        try:
            return run_plan(
                cast(Link, guard),
                plan,
                self.calibration,
                settings=self.drive or RunSettings(),
                progress=progress,
                on_segment=on_segment,
                stop_requested=lambda: guard.stopped,
            )
        except Exception as exc:
            self.last_error = str(exc)
            raise
        finally:
            self._unguard(guard)
            if record is not None:
                self.link.log = link_log

    def _show(self, console: Console, scenario: Scenario, m: Measurement) -> None:
        import numpy as np

        from mobipulator import se2
        from mobipulator.state import State

        now = time.monotonic()
        with self._lock:
            self._frames.append(now)
            del self._frames[:-20]
        console.show_measurement(m)
        if m.robot is not None and m.sheet is not None:
            robot = np.asarray(m.robot, dtype=float)
            state = State(robot, se2.relative(np.asarray(m.sheet, dtype=float), robot))
            console.show_state(m.time, state, np.zeros(4), None, scenario)

    def stop_now(self, console: Console) -> None:
        """Stop (from the thread that received the Stop, its stop event set): STOP is written
        before this returns, whatever another thread waits for on the link; a thread of its
        own confirms it (:meth:`_confirm`). Without a run under way there is nothing to stop
        (a run that begins sees the event: its first window is refused)."""
        guard = self.guard
        if guard is None:
            return
        t0 = time.monotonic()
        try:
            guard.halt()
        except Exception as exc:  # the port failed: the confirmation says how it ends
            with console.lock:
                console.note("stop", f"STOP could not be written ({exc}); confirming")
        threading.Thread(
            target=self._confirm, args=(console, guard, t0), name="console-stop", daemon=True
        ).start()

    def _confirm(self, console: Console, guard: GuardedLink, t0: float) -> None:
        """Confirm the STOP from STATUS (stop pulses and STOP again first); its time from the
        request (``t0``, monotonic [s]) and the pulses to the page."""
        stops = tuple(int(x) for x in self.calibration.stop_pulses_us)
        try:
            status = guard.confirm(stops, self.stop_timeout_s)
        except Exception as exc:  # the link is gone: the board's watchdog stops the servos
            with console.lock:
                console.stop_info = {**(console.stop_info or {}), "confirm_error": str(exc)}
                console.note("stop", f"STOP could not be confirmed ({exc}); the watchdog stops")
            return
        ms = 1000.0 * (time.monotonic() - t0)
        with console.lock:
            console.stop_info = {
                **(console.stop_info or {}),
                "confirmed_ms": ms,
                "stop_pulses_us": list(status.pulse_us),
            }
            console.note("stop", f"STOP confirmed in {ms:.0f} ms, pulses {list(status.pulse_us)}")

    def health(self) -> dict[str, Any]:
        """Link and camera health for the page."""
        with self._lock:
            frames = list(self._frames)
        now = time.monotonic()
        look = getattr(self.sensor, "sheet_look", None)
        fps = None
        if len(frames) >= 2 and now - frames[-1] < 2.0:
            fps = (len(frames) - 1) / max(frames[-1] - frames[0], 1e-6)
        return {
            "port": self.port,
            "camera": self.sensor is not None,
            "resets": len(getattr(self.link, "resets", [])),
            "camera_fps": fps,
            "camera_age_s": None if not frames else now - frames[-1],
            # how the camera saw the sheet in its last frame (tags or outline, symmetry)
            "sheet": None if look is None else {"source": look[0], "symmetry": look[1]},
            "error": self.last_error,
        }
