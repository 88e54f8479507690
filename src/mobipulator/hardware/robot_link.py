"""The robot as a Physics: wheel speeds go out over the serial link in short timed windows.

:class:`RobotLinkPhysics` is the executor's world when it drives the real robot (or the simulated
Uno). The executor's loop is the same as in simulation; only its clock is the wall clock:

- ``step(w, dt)`` converts ``w`` to pulse widths with the servo calibration (the inverse of
  its speed curves, as :func:`~mobipulator.hardware.calibration.wheel_speeds_to_pulses`, by
  table) and queues ONE segment of ``dt`` (a *window*; the executor's control step, 0.1 s by
  default here) behind the running one; it returns when the board STARTS it (``STATUS`` shows its
  ``seq``). The executor then computes the next command while that window runs, from the estimate
  predicted to the window's end, which is when the next command takes effect: a correction acts
  within one window, and the windows follow each other without a gap, timed by the board
  (docs/PROTOCOL.md). Nothing more is queued, so if the host does not come back in time (it was
  planning, or the machine stalled) the queue runs empty and the board puts every output at its
  stop pulse by itself: the pulses of a command last one window, which is also the safety bound.
  The next step then starts the queue again (``START``).
- A host that is *late* (a loaded machine, slow round trips: from the start of the window it
  waited for to its next ``QUEUE_SEGMENT`` reaching the board took more than ``LATE_SHARE`` of
  a window, on the board's clock) keeps two windows queued for the next ``DEEP_WINDOWS``
  (``WindowOptions.queue_ahead="auto"``): a step then returns when the window *before* its own
  starts, so the host has two windows to come back in; the price is a command acting one
  window later, and a host that says nothing more has the wheels stopped two windows after its
  last step returned instead of one (0.2 s with the default windows, still within the link
  watchdog's 250 ms if the host is gone altogether). The estimator predicts through both
  windows (it knows every command queued), so nothing else changes.
- ``time`` is the *world clock*: it advances by ``dt`` at each step, never while the host is away
  (planning), so the estimator predicts exactly the windows the wheels turned for.
  :class:`WorldClock` maps the monotonic time of a camera frame into it: a frame taken during a
  window maps into that window (as far into it as the board's clock went, from STATUS), one
  taken between windows (the wheels stood) to the end of the previous one.
- ``state`` is the best truth there is: on the real robot the camera's last poses (a callable
  given by the caller); with the simulated Uno, the simulated world's true state.
- Every request checks for a board reset (the link's detection: ``READY`` or the board time going
  back) and ``STATUS`` (one per window) for the link watchdog having stopped the servos. Either,
  and any link failure, raises :class:`~mobipulator.control.executor.RunStopped`: the executor
  ends the run with that reason. ``step(w, 0)`` (the executor's "leave the wheels still")
  sends ``STOP`` at once.

:func:`run_robot_closed_loop` runs the executor over it and confirms ``STOP``
(:func:`~mobipulator.hardware.driver.stop_and_confirm`) on every exit path: the end of the run, a
safe stop, an error, Ctrl-C. The link's heartbeat (``Link.keepalive``) runs meanwhile, so a reset
while the host plans is noticed too.
"""

from __future__ import annotations

import bisect
import contextvars
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.control.executor import ExecutorOptions, RunStopped, run_closed_loop
from mobipulator.control.observer import RunObserver
from mobipulator.control.result import RunResult
from mobipulator.control.sensor import Measurement
from mobipulator.control.tracking import PlanReference
from mobipulator.errors import HardwareError, InvalidValueError, MobipulatorError, is_finite_number
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import (
    Calibration,
    saturated_wheels,
)
from mobipulator.hardware.driver import (
    DEFAULT_STOP_BAND_US,
    SEQ_MODULUS,
    check_stop_pulses,
    stop_and_confirm,
)
from mobipulator.hardware.link import BoardResetError, Link
from mobipulator.physics import StepSlip, no_slip
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.sim.kinematic_physics import check_step_args
from mobipulator.state import State

#: One servo frame of the firmware [s]: START begins at the next one.
SERVO_FRAME_S = 0.020
#: [s] a STATUS_REPLY on the wire (34 bytes at 115200 baud): the board made it this much before
#: it was read.
STATUS_WIRE_S = 0.003
#: [s] a window the board has not started this long after the last one should have ended is a
#: failure of the link (generous: the simulated Uno runs slower than the wall clock under load).
START_TIMEOUT_S = 2.0
#: A host is late when its cycle (from the start of the window its last step waited for to its
#: next QUEUE_SEGMENT reaching the board, on the board's clock) is more than this share of a
#: window: one window queued ahead leaves it too little to spare.
LATE_SHARE = 0.6
#: A cycle longer than this many windows is an absence (the host planned), not lateness: two
#: windows queued ahead would not have bridged it either.
ABSENT_WINDOWS = 2.0
#: ``queue_ahead="auto"``: windows kept two deep after the host was last late.
DEEP_WINDOWS = 200


@dataclass(frozen=True)
class WindowOptions:
    """How the robot link streams the executor's commands (SI units).

    Attributes:
        control_step_s: [s] one window: the executor's control step on the robot, the length of
            every queued segment (a whole number of ms, at least one servo frame).
        poll_s: [s] period of STATUS near the end of a window (the host watches the board
            start the next window; the board, not the host, times the windows).
        watchdog_ms: the board's link watchdog timeout.
        stop_confirm_timeout_s: [s] how long to wait for STATUS to show the stop.
        stop_band_us: stop pulses accepted (lowest, highest), us.
        heartbeat_s: [s] period of the link's heartbeat thread.
        queue_ahead: how many windows a step leaves queued on the board when it returns: 1
            (a command acts one window after the call, and a host that says nothing more has
            the wheels stopped one window after its last step returned), 2 (a window later
            each, but the host has two windows instead of one to come back in), or "auto":
            1, and 2 for the next ``DEEP_WINDOWS`` windows whenever the host was late (see
            :class:`RobotLinkPhysics`).
    """

    control_step_s: float = 0.1
    poll_s: float = 0.01
    watchdog_ms: int = 250
    stop_confirm_timeout_s: float = 1.0
    stop_band_us: tuple[int, int] = DEFAULT_STOP_BAND_US
    heartbeat_s: float = 0.1
    queue_ahead: int | str = "auto"

    def __post_init__(self) -> None:
        s = self.control_step_s
        if not is_finite_number(s) or not SERVO_FRAME_S <= s <= 1.0:
            raise InvalidValueError("control_step_s", s, f"{SERVO_FRAME_S:g}..1 s")
        poll = self.poll_s
        if not is_finite_number(poll) or not 0.002 <= poll <= s / 4:
            raise InvalidValueError("poll_s", poll, f"0.002 s .. a quarter window ({s / 4:g} s)")
        if not p.WATCHDOG_MIN_MS <= self.watchdog_ms <= p.WATCHDOG_MAX_MS:
            raise InvalidValueError(
                "watchdog_ms", self.watchdog_ms, f"{p.WATCHDOG_MIN_MS}..{p.WATCHDOG_MAX_MS} ms"
            )
        if self.watchdog_ms / 1000.0 <= s:
            raise InvalidValueError(
                "watchdog_ms",
                self.watchdog_ms,
                f"more than one window ({s * 1000:.0f} ms): one frame per window feeds it",
            )
        h = self.heartbeat_s
        if not is_finite_number(h) or not 0.01 <= h <= 0.1:
            raise InvalidValueError("heartbeat_s", h, "0.01..0.1 s")
        if self.queue_ahead not in ("auto", 1, 2) or isinstance(self.queue_ahead, bool):
            raise InvalidValueError("queue_ahead", self.queue_ahead, '1, 2 or "auto"')


class WorldClock:
    """The world clock of the robot link and the monotonic time of each window.

    Window ``k`` ran on the board from monotonic time ``wall[k]`` for ``length[k]`` s and is world
    time ``world[k]`` .. ``world[k] + length[k]``. Windows of the last ``keep_s`` are kept.

    The board times the windows, so time inside a window is the board's: :meth:`sync` is given
    (monotonic time, board time) pairs (each STATUS), and a moment ``t`` s of monotonic time into
    a window is as far into it as the board's clock went meanwhile, interpolated between the
    pairs (without pairs, or past the last one, one second is one second). A real board keeps
    the wall's pace and nothing changes; a simulated one on a loaded machine may run at a
    quarter of it, and a frame taken mid-window is then mid-window, not at its end.
    """

    def __init__(self, origin: float, keep_s: float = 10.0) -> None:
        self.origin = origin
        self.keep_s = keep_s
        self._wall: list[float] = []
        self._world: list[float] = []
        self._length: list[float] = []
        self._sync_wall: list[float] = []
        self._sync_board: list[float] = []
        self._lock = threading.Lock()

    def add(self, wall: float, world: float, length: float) -> None:
        with self._lock:
            self._wall.append(wall)
            self._world.append(world)
            self._length.append(length)
            while len(self._wall) > 2 and self._wall[0] < wall - self.keep_s:
                del self._wall[0], self._world[0], self._length[0]

    def sync(self, wall: float, board_s: float) -> None:
        """The board's clock read ``board_s`` [s] at monotonic time ``wall`` [s]."""
        with self._lock:
            if self._sync_wall and (wall <= self._sync_wall[-1] or board_s < self._sync_board[-1]):
                if board_s < self._sync_board[-1]:  # the board reset: its clock began again
                    self._sync_wall.clear()
                    self._sync_board.clear()
                else:
                    return
            self._sync_wall.append(wall)
            self._sync_board.append(board_s)
            while len(self._sync_wall) > 2 and self._sync_wall[0] < wall - self.keep_s:
                del self._sync_wall[0], self._sync_board[0]

    def _board(self, wall: float) -> float:
        """The board's time at monotonic ``wall`` (lock held): interpolated between the sync
        pairs, a second a second outside them."""
        return _paced(self._sync_wall, self._sync_board, wall)

    def board_time(self, wall: float) -> float:
        """[s] the board's clock at monotonic ``wall`` [s] (as far as the STATUS pairs tell)."""
        with self._lock:
            return self._board(wall)

    def wall_time(self, board_s: float) -> float:
        """[s] the monotonic time the board's clock reads ``board_s`` [s]: the inverse of
        :meth:`board_time` (a second a second outside the pairs)."""
        with self._lock:
            return _paced(self._sync_board, self._sync_wall, board_s)

    def world_of(self, wall: float) -> float:
        """World time of the monotonic time ``wall``: inside a window, its point (on the
        board's clock); between windows (the wheels stood), the end of the one before; before
        the first, 0."""
        with self._lock:
            k = bisect.bisect_right(self._wall, wall) - 1
            if k < 0:
                return self._world[0] if self._world else 0.0
            into = self._board(wall) - self._board(self._wall[k])
            return self._world[k] + min(max(into, 0.0), self._length[k])


def _paced(xs: list[float], ys: list[float], x: float) -> float:
    """``y`` at ``x`` from the pairs ``(xs, ys)`` (both non-decreasing, ``xs`` strictly):
    interpolated between them, a second a second outside them (or without any)."""
    if not xs:
        return x
    i = bisect.bisect_right(xs, x)
    if i == 0:
        return ys[0] - (xs[0] - x)
    if i == len(xs):
        return ys[-1] + (x - xs[-1])
    f = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
    return ys[i - 1] + f * (ys[i] - ys[i - 1])


class RunLog:
    """A JSON-lines log of a run (``--log``): one object per line, flushed as written.

    Every line has ``kind`` and ``t`` (world time [s]); ``wall`` [s] since the log opened.
    Kinds: ``command`` (wheel speeds [rad/s], pulses [us], the window's start), ``measurement``
    (camera poses), ``estimate``, ``event``, ``plan``, ``result``, ``note``.
    """

    def __init__(self, stream: IO[str], close: bool = False) -> None:
        self._stream = stream
        self._close = close
        self._t0 = time.monotonic()
        self._lock = threading.Lock()

    @classmethod
    def open(cls, path: str | Path) -> RunLog:
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        return cls(target.open("w", encoding="utf-8"), close=True)

    def write(self, kind: str, t: float, **fields: Any) -> None:
        line = {
            "kind": kind,
            "t": round(float(t), 6),
            "wall": round(time.monotonic() - self._t0, 6),
        }
        line.update(fields)
        text = json.dumps(line, default=_jsonable)
        with self._lock:
            self._stream.write(text + "\n")
            self._stream.flush()

    def close(self) -> None:
        if self._close:
            self._stream.close()


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [float(v) for v in value.ravel()]
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def _pose(v: Any) -> list[float] | None:
    return None if v is None else [round(float(x), 6) for x in v]


class PulseTable:
    """:func:`~mobipulator.hardware.calibration.wheel_speeds_to_pulses` by table lookup, for a
    command every window: every integer pulse width of each servo's calibrated range with its
    wheel speed; a speed takes the pulse whose speed is nearest (the one nearest the stop pulse
    among equals, as the calibration's own inverse does). Speeds beyond the range take its end.
    """

    def __init__(self, calibration: Calibration) -> None:
        self._pulses: list[np.ndarray] = []
        self._speeds: list[np.ndarray] = []
        self._dist: list[np.ndarray] = []
        for servo in calibration.servos:
            lo, hi = servo.pulse_range_us
            pulses = np.arange(lo, hi + 1)
            self._pulses.append(pulses)
            self._speeds.append(np.asarray(servo.wheel_speed(pulses), dtype=float))
            self._dist.append(np.abs(pulses - servo.stop_pulse_us))

    def pulses(self, w: ArrayLike) -> tuple[int, int, int, int]:
        """The four integer pulse widths [us] of wheel speeds ``w`` (4,) [rad/s]."""
        out = []
        for i, wi in enumerate(np.asarray(w, dtype=float)):
            err = np.abs(self._speeds[i] - wi)
            best = np.flatnonzero(err <= err.min() + 1e-12)
            out.append(int(self._pulses[i][best[np.argmin(self._dist[i][best])]]))
        return out[0], out[1], out[2], out[3]


class RobotLinkPhysics:
    """The robot behind ``link`` as a :class:`~mobipulator.physics.Physics` (module docstring).

    Args:
        link: connected (``Link.connect``).
        calibration: the servo calibration (wheel speeds to pulse widths).
        start: the state assumed at the start (the camera's first poses).
        options: see :class:`WindowOptions`.
        truth: the true state when it is known (a simulated world); default: the last poses
            :meth:`observe` was given, else ``start``.
        log: the run log (commands are written to it).
    """

    def __init__(
        self,
        link: Link,
        calibration: Calibration,
        start: State,
        options: WindowOptions | None = None,
        truth: Callable[[], State] | None = None,
        log: RunLog | None = None,
    ) -> None:
        self.link = link
        self.calibration = calibration
        self.table = PulseTable(calibration)
        self.o = options or WindowOptions()
        self.truth = truth
        self.log = log
        self._seen = start
        self._world = 0.0
        self.clock = WorldClock(time.monotonic())
        self._running_until: float | None = None  # monotonic end of the last window seen started
        self._running_end_board = 0.0  # [s] its end on the board's clock
        # Windows queued whose start no STATUS has shown yet: (seq, world start [s], length [s]).
        self._pending: list[tuple[int, float, float]] = []
        self._waited_start: float | None = None  # monotonic start of the last window waited for
        # Monotonic times the last STATUS and the one before it were made (a window first seen
        # running in the last one started between the two).
        self._status_before = 0.0
        self._status_made = 0.0
        self._deep_until = 0  # ``queue_ahead="auto"``: two deep while ``windows`` is below
        self._seq = 0
        self._resets = 0
        self.stop_pulses: tuple[int, int, int, int] = (1500, 1500, 1500, 1500)
        #: Windows the host queued too late (the queue had run empty: the wheels stood between).
        self.restarts = 0
        #: Windows whose speeds the calibration could not give (scaled down to its range).
        self.saturated = 0
        self.windows = 0
        #: Steps that found the host late (``LATE_SHARE``), and windows sent two deep.
        self.late_steps = 0
        #: Host cycles longer than ``ABSENT_WINDOWS`` (planning, or a stalled machine): no queue
        #: depth bridges those, so each may restart the queue whatever ``queue_ahead`` is.
        self.absences = 0
        #: The window whose cycle first found the host late (None: never): ``auto`` keeps the
        #: windows two deep from there on.
        self.first_late_window: int | None = None
        self.deep_windows = 0
        self.heartbeat_check: Callable[[], None] = lambda: None
        # Why the run was called off (the real-time limit, Ctrl-C), or None; once set, no
        # window is queued or started any more. ``_gate`` is held while one is, so a STOP sent
        # under it comes after every window the run sent.
        self._cancelled: str | None = None
        self._gate = threading.Lock()

    # -- the Physics protocol -----------------------------------------------------------------

    @property
    def state(self) -> State:
        return self.truth() if self.truth is not None else self._seen

    @property
    def time(self) -> float:
        return self._world

    def reset(self, state: State) -> None:
        """Take ``state`` as the robot's (software cannot move it) and set the clock to 0."""
        self._seen = state
        self._world = 0.0
        self.clock = WorldClock(time.monotonic())

    def slip(self) -> StepSlip:
        return no_slip()

    def observe(self, robot: FloatArray | None, sheet: FloatArray | None) -> None:
        """The camera's latest poses: the state reported without a ``truth``."""
        T = self._seen.T_desk_robot if robot is None else np.asarray(robot, dtype=float)
        P = self._seen.T_desk_sheet if sheet is None else np.asarray(sheet, dtype=float)
        self._seen = State(T, se2.relative(P, T))

    # -- start and stop -----------------------------------------------------------------------

    def begin(self) -> None:
        """STOP (a known state), the calibration's stop pulses, the watchdog; reset the clock.

        Raises:
            InvalidValueError: a stop pulse outside the stop band (nothing sent).
            HardwareError, ProtocolError: the board did not answer or refused.
        """
        hello = self.link.hello or self.link.query_hello()
        self.stop_pulses = check_stop_pulses(
            [int(x) for x in self.calibration.stop_pulses_us],
            self.o.stop_band_us,
            hello,
            self.calibration.source or None,
        )
        self._resets = len(self.link.resets)
        self.link.ack(p.Stop())
        self.link.ack(p.SetStopPulses(self.stop_pulses))
        self.link.ack(p.SetWatchdog(self.o.watchdog_ms))
        st = self.link.status()
        self._seq = 0 if st.seq == p.NO_SEQ else (st.seq + 1) % SEQ_MODULUS
        self._forget_windows()
        self._world = 0.0
        self.clock = WorldClock(time.monotonic())

    def halt(self) -> None:
        """STOP now (errors are left to the caller's confirmation)."""
        self._forget_windows()
        try:
            self.link.ack(p.Stop())
        except (MobipulatorError, OSError):
            pass

    def confirm_stop(self) -> p.Status:
        """SET_STOP_PULSES, STOP and STATUS until the board shows the stop."""
        self._forget_windows()
        return stop_and_confirm(self.link, self.stop_pulses, self.o.stop_confirm_timeout_s)

    def _forget_windows(self) -> None:
        """The board's queue is dropped (STOP) or new: no window runs or waits."""
        self._running_until = None
        self._waited_start = None
        self._pending = []

    @property
    def cancelled(self) -> str | None:
        """Why the run was called off (:meth:`cancel`), or None."""
        return self._cancelled

    def cancel(self, reason: str) -> None:
        """Call the run off from any thread: from now on every request of the run raises
        :class:`RunStopped` with ``reason`` and no window is queued or started."""
        if self._cancelled is None:
            self._cancelled = reason

    def stop_from_outside(self, wait_s: float) -> p.Status:
        """:meth:`confirm_stop` from a thread other than the run's, after :meth:`cancel`: it
        waits up to ``wait_s`` for a window being sent to be sent (so the STOP comes after it),
        then stops anyway."""
        got = self._gate.acquire(timeout=wait_s)
        try:
            return self.confirm_stop()
        finally:
            if got:
                self._gate.release()

    # -- one window ---------------------------------------------------------------------------

    def _fail(self, exc: BaseException) -> RunStopped:
        if isinstance(exc, BoardResetError):
            reset = exc.reset
            return RunStopped(f"{reset.describe()} during the run, after {self.windows} windows")
        return RunStopped(f"the robot link failed: {exc}")

    def _check(self) -> None:
        if self._cancelled is not None:
            raise RunStopped(self._cancelled)
        if len(self.link.resets) > self._resets:
            reset = self.link.resets[-1]
            raise RunStopped(f"{reset.describe()} during the run, after {self.windows} windows")
        try:
            self.heartbeat_check()
        except HardwareError as exc:
            raise self._fail(exc) from exc

    def pulses_for(self, w: FloatArray) -> tuple[FloatArray, tuple[int, int, int, int]]:
        """The speeds sent (all four scaled down together into the calibration's range, so the
        motion keeps its direction) and their pulse widths."""
        if np.any(saturated_wheels(self.calibration, w)):
            vmax = self.calibration.max_wheel_speeds_rad_s()
            limit = np.where(w >= 0, vmax[0], vmax[1])
            ratio = np.where(np.abs(w) > 0, limit / np.maximum(np.abs(w), 1e-12), 1.0)
            w = w * min(float(np.min(ratio)), 1.0)
            self.saturated += 1
        return w, self.table.pulses(w)

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        w = check_step_args(wheel_speeds, dt)
        if dt == 0:
            if not np.any(w):
                self.halt()
            return self.state
        ms = round(dt * 1000.0)
        if ms < 1:
            raise InvalidValueError("dt", dt, "at least 1 ms on the robot")
        self._check()
        sent, pulses = self.pulses_for(w)
        with self._gate:
            self._check()  # called off while this thread waited for the gate
            seq = self._seq
            self._seq = (seq + 1) % SEQ_MODULUS
            try:
                self._send(seq, ms, pulses)
            except RunStopped:
                raise
            except (MobipulatorError, OSError) as exc:
                raise self._fail(exc) from exc
        length = ms / 1000.0
        if self.log is not None:
            self.log.write(
                "command",
                self._world,
                wheel_speeds=[float(v) for v in w],
                sent=[float(v) for v in sent],
                pulse_us=list(pulses),
                window_s=length,
            )
        self._world += length
        self.windows += 1
        return self.state

    def _status(self) -> tuple[p.Status, float]:
        """STATUS, checked for a reset and the watchdog; with the monotonic time the board
        made it (its reply takes about 3 ms on the wire)."""
        st = self.link.status()
        made = time.monotonic() - STATUS_WIRE_S
        self._status_before, self._status_made = self._status_made, made
        self.clock.sync(made, st.time_ms / 1000.0)
        self._check()
        if st.watchdog_tripped:
            raise RunStopped(
                f"the board's link watchdog stopped the servos (window {self.windows})"
            )
        return st, made

    def queue_ahead(self) -> int:
        """Windows a step leaves queued when it returns (``WindowOptions.queue_ahead``)."""
        ahead = self.o.queue_ahead
        if ahead == "auto":
            return 2 if self.windows < self._deep_until else 1
        return int(ahead)

    def _send(self, seq: int, ms: int, pulses: tuple[int, int, int, int]) -> None:
        """Queue the window ``seq`` behind the running one (or START it when nothing runs), then
        wait until the window :meth:`queue_ahead` - 1 before it started: ``seq`` itself, or with
        two queued ahead the one before (the host then has two windows to come back in)."""
        link = self.link
        ahead_of_it = [s for s, _, _ in self._pending]

        def queued() -> p.Status | None:
            # QUEUE_SEGMENT is not idempotent: a re-send after a lost ACK (line noise eats
            # replies) would run the window twice, a move nobody planned. The board's queue
            # holds, besides this window, only the windows sent before it that have not
            # started: one more than those, or ``seq`` running (or done), is this window.
            st = link.status()
            waiting = sum(not _started(s, st.seq) for s in ahead_of_it)
            return st if st.queue_depth > waiting or st.seq == seq else None

        sent = time.monotonic()
        link.ack(p.QueueSegment(seq, ms, pulses), verify=queued)
        self._note_lateness(0.5 * (sent + time.monotonic()))
        self._pending.append((seq, self._world, ms / 1000.0))
        st, _ = self._status()
        self._see(st)
        target = seq
        if st.state == p.State.IDLE and not _started(seq, st.seq):
            # Nothing runs: the first window, or the host came back after the queue ran empty
            # (it was planning, or late): the board stood meanwhile. Wait for this one.
            self._start_queue()
        elif self.queue_ahead() == 2:
            # The window before this one (if it has started already: at once).
            target = (seq - 1) % SEQ_MODULUS
            self.deep_windows += 1
        self._wait_started(target, ms / 1000.0)

    def _note_lateness(self, queued: float) -> None:
        """Judge the host's cycle that ended with a QUEUE_SEGMENT reaching the board at about
        monotonic ``queued`` [s] (``LATE_SHARE``, ``ABSENT_WINDOWS``)."""
        if self._waited_start is None:
            return
        board = self.clock.board_time
        cycle = board(queued) - board(self._waited_start)
        window = self.o.control_step_s
        if LATE_SHARE * window < cycle <= ABSENT_WINDOWS * window:
            self.late_steps += 1
            self._deep_until = self.windows + DEEP_WINDOWS
            if self.first_late_window is None:
                self.first_late_window = self.windows
        elif cycle > ABSENT_WINDOWS * window:
            self.absences += 1

    def _start_queue(self) -> None:
        """START the board's queue (it had run empty, or nothing ran yet): its first window
        begins at the board's next servo frame after START arrives, so START's ACK is its start
        (within half a round trip and half a frame; a STATUS more would cost a round trip)."""
        sent = time.monotonic()
        self.link.ack(p.Start())
        start = 0.5 * (sent + time.monotonic()) + 0.5 * SERVO_FRAME_S
        if self._running_until is not None:
            self.restarts += 1
        self._record_start(start)

    def _record_start(self, start: float) -> None:
        """The oldest queued window started at monotonic ``start`` [s]: into the world clock."""
        _, world, length = self._pending.pop(0)
        self.clock.add(start, world, length)
        self._running_until = start + length
        self._running_end_board = self.clock.board_time(start) + length
        self._waited_start = start

    def _see(self, st: p.Status) -> None:
        """Take the windows the last STATUS ``st`` shows started into the world clock."""
        while self._pending and _started(self._pending[0][0], st.seq):
            # It started between the STATUS before and this one; queued behind the window
            # before, it began at that one's end on the board's clock (the board times them).
            before, made = self._status_before, self._status_made
            if self._running_until is None:
                self._record_start(0.5 * (before + made))
            else:
                chained = self.clock.wall_time(self._running_end_board)
                self._record_start(min(max(chained, before), made))

    def _wait_started(self, target: int, length: float) -> None:
        """Poll STATUS until the window ``target`` has started (restarting a queue that ran
        empty meanwhile)."""
        if not any(s == target for s, _, _ in self._pending):
            return
        if self._running_until is not None:
            # Sleep through most of the running window, then watch for the next one to start.
            wake = self._running_until - 2.0 * self.o.poll_s
            while (left := wake - time.monotonic()) > 0:
                time.sleep(min(left, 0.05))
        deadline = time.monotonic() + length + START_TIMEOUT_S
        while True:
            st, made = self._status()
            self._see(st)
            if not any(s == target for s, _, _ in self._pending):
                return
            if st.state == p.State.IDLE and st.queue_depth == 0:
                raise RunStopped(
                    f"the board dropped window {self.windows} (idle, nothing queued, seq {st.seq})"
                )
            if st.state == p.State.IDLE:
                self._start_queue()  # the queue ran empty between our QUEUE and its STATUS
                if not any(s == target for s, _, _ in self._pending):
                    return
            if made > deadline:
                raise RunStopped(
                    f"the board did not start window {self.windows} within "
                    f"{START_TIMEOUT_S:g} s of the last one's end"
                )
            time.sleep(self.o.poll_s)


def _started(seq: int, running: int) -> bool:
    """Whether the window ``seq`` has started when STATUS shows ``running`` (the running or last
    segment; ``NO_SEQ`` before any): seq numbers count up modulo ``SEQ_MODULUS``."""
    if running == p.NO_SEQ:
        return False
    return (running - seq) % SEQ_MODULUS < SEQ_MODULUS // 2


class ClockedSensor:
    """Camera poses stamped with monotonic times, delivered on the robot link's world clock.

    A producer (the tracker's thread, the simulated world) calls :meth:`push` with the
    monotonic time the frame was taken and the time it became available; :meth:`poll` returns
    the frames available now with their times mapped through ``clock`` (or 0 before there is
    one). :meth:`fail` makes the next poll raise :class:`RunStopped` (the camera is gone), and
    so does a poll ``stall_s`` after the last frame arrived (a camera that stops delivering
    frames at all; frames in which the tracker misses a pose are the executor's business: it
    predicts and stops past its uncertainty bound). The silence is measured on :attr:`stall_clock`,
    the camera's own clock: the monotonic clock for a real camera; for a simulated camera that
    watches a simulated board's world, the board's clock (a board slowed by a loaded machine
    slows its camera with it: frames 1.6 s of wall time apart can be 0.4 s of its time apart).

    :meth:`set_sheet_prior` (the executor calls it with its estimate) is asked on the polling
    thread, when set and at each poll; the producer's thread reads the last answer with
    :meth:`sheet_prior` (the tracker's prior for the outline's half-turn choice), never the
    estimate itself. An answer older than ``prior_max_age_s`` (the run has ended) is no prior.
    """

    def __init__(
        self,
        position_std_m: float,
        angle_std_rad: float,
        stall_s: float = 1.5,
        prior_max_age_s: float = 0.5,
    ) -> None:
        self.position_std_m = max(float(position_std_m), 1e-5)
        self.angle_std_rad = max(float(angle_std_rad), 1e-4)
        if not is_finite_number(stall_s) or stall_s <= 0:
            raise InvalidValueError("stall_s", stall_s, "a finite number of seconds > 0")
        self.stall_s = float(stall_s)
        if not is_finite_number(prior_max_age_s) or prior_max_age_s <= 0:
            raise InvalidValueError(
                "prior_max_age_s", prior_max_age_s, "a finite number of seconds > 0"
            )
        self.prior_max_age_s = float(prior_max_age_s)
        self._prior_source: Callable[[], FloatArray | None] | None = None
        self._prior: tuple[float, FloatArray | None] | None = None  # (asked at, answer)
        self._last_push: float | None = None
        #: [s] the clock the camera's silence is measured on (``stall_s``); see the class doc.
        self.stall_clock: Callable[[], float] = time.monotonic
        self.clock: WorldClock | None = None
        self._lock = threading.Lock()
        self._pending: list[tuple[float, float, FloatArray | None, FloatArray | None]] = []
        self._failure: str | None = None
        self.log: RunLog | None = None
        self.on_pose: Callable[[FloatArray | None, FloatArray | None], None] | None = None
        #: Called by the camera's thread with (monotonic time taken [s], image) of every frame
        #: (a log's images, ``--log-images``).
        self.on_image: Callable[[float, Any], None] | None = None
        #: Called by the camera's thread with each tracked frame (a
        #: :class:`~mobipulator.perception.tracker.TrackedFrame`: image, camera pose, latency)
        #: after its poses were pushed (a live view of the camera: the console's).
        self.on_tracked: Callable[[Any], None] | None = None
        self.frames = 0
        self.last_reason: str | None = None
        self.sheet_look: tuple[str, str] | None = None

    def push(
        self,
        taken: float,
        available: float,
        robot: FloatArray | None,
        sheet: FloatArray | None,
        reason: str | None = None,
        sheet_look: tuple[str, str] | None = None,
    ) -> None:
        """``sheet_look``: how the sheet was seen (its source, "tags" or "outline", and its
        symmetry, as in the tracker's result), kept in :attr:`sheet_look` for display."""
        with self._lock:
            self._pending.append((available, taken, robot, sheet))
            self.sheet_look = sheet_look
            self._last_push = self.stall_clock()
            self.frames += 1
            if reason is not None:
                self.last_reason = reason

    def fail(self, reason: str) -> None:
        with self._lock:
            self._failure = reason

    def set_sheet_prior(self, source: Callable[[], FloatArray | None]) -> None:
        """Where the sheet probably is ((3,) [m, m, rad] on the desk, or None): the closed
        loop's estimate, asked now and at each :meth:`poll` (on the caller's thread)."""
        self._prior_source = source
        self._ask_prior()

    def _ask_prior(self) -> None:
        source = self._prior_source
        if source is None:
            return
        answer = source()
        # A copy: the producer's thread must not see the estimate change under it.
        pose = None if answer is None else np.array(answer, dtype=float)
        with self._lock:
            self._prior = (time.monotonic(), pose)

    def sheet_prior(self) -> FloatArray | None:
        """The last answer of the :meth:`set_sheet_prior` source, if asked within
        ``prior_max_age_s`` (safe from any thread; the caller must not modify it)."""
        with self._lock:
            prior = self._prior
        if prior is None or time.monotonic() - prior[0] > self.prior_max_age_s:
            return None
        return prior[1]

    def take_raw(self) -> list[tuple[float, FloatArray | None, FloatArray | None]]:
        """(taken, robot, sheet) of the frames available now (before the run: no clock)."""
        now = time.monotonic()
        with self._lock:
            ready = [x for x in self._pending if x[0] <= now]
            self._pending = [x for x in self._pending if x[0] > now]
        return [(taken, r, s) for _, taken, r, s in ready]

    def failure(self) -> str | None:
        """Why the camera is gone, or None."""
        with self._lock:
            return self._failure

    def poll(self) -> list[Measurement]:
        failure = self.failure()
        if failure is not None:
            raise RunStopped(failure)
        self._ask_prior()
        with self._lock:
            last = self._last_push
        silent = self.stall_clock() - last if last is not None else 0.0
        if silent > self.stall_s:
            raise RunStopped(
                f"the camera stopped delivering frames: none for {silent:.1f} s "
                f"(more than {self.stall_s:g} s)"
            )
        out = []
        for taken, r, s in self.take_raw():
            if r is None and s is None:
                continue
            t = self.clock.world_of(taken) if self.clock is not None else 0.0
            m = Measurement(t, r, s, self.position_std_m, self.angle_std_rad)
            out.append(m)
            if self.on_pose is not None:
                self.on_pose(r, s)
            if self.log is not None:
                self.log.write("measurement", t, robot=_pose(r), sheet=_pose(s))
        out.sort(key=lambda m: m.time)
        return out


def first_poses(
    sensor: ClockedSensor,
    timeout_s: float,
    cancelled: Callable[[], str | None] = lambda: None,
) -> tuple[FloatArray, FloatArray]:
    """The robot's and the sheet's poses from the first frame that shows both.

    ``cancelled``: asked while waiting; a reason ends the wait (:class:`RunStopped`).

    Raises:
        RunStopped: the run was called off meanwhile.
        HardwareError: none within ``timeout_s`` (names what the camera missed: the tracker's
            last reason, or that no frame came at all).
    """
    deadline = time.monotonic() + timeout_s
    seen = {"robot": False, "sheet": False}
    while True:
        for _, r, s in sensor.take_raw():
            seen["robot"] |= r is not None
            seen["sheet"] |= s is not None
            if r is not None and s is not None:
                return np.asarray(r, dtype=float), np.asarray(s, dtype=float)
        failure = sensor.failure()
        if failure is not None:
            raise HardwareError(f"the camera failed before the run: {failure}")
        why_off = cancelled()
        if why_off is not None:
            raise RunStopped(why_off)
        if time.monotonic() > deadline:
            if sensor.frames == 0:
                why = "no frame arrived"
            else:
                missing = [k for k, v in seen.items() if not v] or ["robot and the sheet together"]
                why = f"{sensor.frames} frames never showed the {' or the '.join(missing)}"
                if sensor.last_reason:
                    why += f" (tracker: {sensor.last_reason})"
            raise HardwareError(
                f"the camera did not see the robot and the sheet within {timeout_s:g} s: {why}; "
                "the wheels were not moved"
            )
        time.sleep(0.01)


@dataclass(frozen=True)
class RobotRunOutcome:
    """A closed-loop run on the robot: the executor's result and how the robot was stopped.

    Attributes:
        result: the executor's result (``final``: the world's state as ``RobotLinkPhysics.state``
            reports it: the camera's last poses on the real robot).
        stop_status: the STATUS that confirmed the stop.
        windows: windows sent; restarts: of them, sent after the queue had run empty;
        saturated: windows scaled into the calibration's range; deep_windows: sent while two
        were kept queued (the host had been late: ``WindowOptions.queue_ahead``).
    """

    result: RunResult
    stop_status: p.Status
    windows: int
    restarts: int
    saturated: int
    deep_windows: int = 0


def robot_executor_options(
    window: WindowOptions, options: ExecutorOptions | None = None
) -> ExecutorOptions:
    """The executor's options with its control step set to the window's."""
    return replace(options or ExecutorOptions(), control_step_s=window.control_step_s)


def scenario_for_robot(scenario: Scenario, calibration: Calibration, start: State) -> Scenario:
    """``scenario`` from ``start`` (where the camera sees the robot and the sheet), its wheel
    speed limit lowered to what every calibrated servo gives both ways."""
    vmax = float(calibration.max_wheel_speeds_rad_s().min())
    robot = scenario.robot
    if vmax < robot.max_wheel_speed:
        robot = replace(robot, max_wheel_speed=vmax)
    return replace(
        scenario,
        robot=robot,
        robot_start=np.asarray(start.T_desk_robot, dtype=float),
        sheet_start=np.asarray(start.T_desk_sheet, dtype=float),
    )


def run_robot_closed_loop(
    scenario: Scenario,
    link: Link,
    calibration: Calibration,
    sensor: ClockedSensor,
    *,
    window: WindowOptions | None = None,
    options: ExecutorOptions | None = None,
    plan: Plan | None = None,
    truth: Callable[[], State] | None = None,
    camera_timeout_s: float = 3.0,
    log: RunLog | None = None,
    goal_from_plan: bool = False,
    observer: RunObserver | None = None,
    time_limit_s: float | None = None,
) -> RobotRunOutcome:
    """Run the closed loop on the robot behind ``link`` (connected), seen through ``sensor``.

    The start is where the camera first sees robot and sheet (within ``camera_timeout_s``, or
    nothing moves); ``scenario`` gives the desk, the goal and the tolerance. ``plan``: track it
    first instead of planning; with ``goal_from_plan`` the goal is where it takes the sheet from
    that start. ``STOP`` is sent and confirmed however the run ends; Ctrl-C is re-raised after it.
    ``observer`` is told the run as it happens (:mod:`mobipulator.control.observer`).

    The loop runs on its own thread while this one keeps the time: ``time_limit_s`` [s] of the
    wall clock from the call (default :func:`default_time_limit`) ends the run however it is
    spent (a slow board, a planner or an observer that does not come back, a link that keeps
    failing and retrying): the run is called off (its next request refuses, no window is queued
    after it), given ``CANCEL_GRACE_S`` to end by its own path, and STOP is confirmed from this
    thread, whether the loop came back or not. The loop's thread runs in a copy of the caller's
    context: a :func:`~mobipulator.planning.budget.cancellable` around the call reaches its
    plans (the run then stops safely at the plan's next budget check, with its result).

    Raises:
        HardwareError: the camera never showed both poses (nothing moved), the board refused the
            set-up, the real-time limit was reached (naming where the loop was if it did not come
            back), or STOP could not be confirmed (the message says so; the board's watchdog
            then stops the servos).
        InvalidValueError: ``time_limit_s`` is not a number of seconds > 0.
        KeyboardInterrupt: after STOP was confirmed (or could not be: see above).
    """
    w_opts = window or WindowOptions()
    limit = default_time_limit(options) if time_limit_s is None else time_limit_s
    if not is_finite_number(limit) or limit <= 0:
        raise InvalidValueError("time_limit_s", limit, "a finite number of seconds > 0")
    physics = RobotLinkPhysics(
        link, calibration, State(np.zeros(3), np.zeros(3)), w_opts, truth, log
    )
    loop = _LoopThread(
        lambda: _drive_closed_loop(
            physics,
            scenario,
            sensor,
            w_opts,
            options,
            plan,
            camera_timeout_s,
            log,
            goal_from_plan,
            observer,
        )
    )
    interrupted = loop.run(physics, limit)
    return _end_run(physics, loop, interrupted, log)


class _LoopThread:
    """The closed loop on its own thread, and what it left: its result or the exception that
    ended it (a crash in the loop must still stop the robot: the caller's thread does).

    The thread runs in a copy of the caller's context: plans it makes keep the caller's
    planning.budget.cancellable (the console's Stop ends them at a budget check).
    """

    def __init__(self, loop: Callable[[], RunResult]) -> None:
        self.result: RunResult | None = None
        self.failure: BaseException | None = None
        self._loop = loop
        context = contextvars.copy_context()
        self.thread = threading.Thread(
            target=context.run, args=(self._body,), name="mobipulator-closed-loop", daemon=True
        )

    def _body(self) -> None:
        try:
            self.result = self._loop()
        except BaseException as exc:  # a crash in the loop must still stop the robot
            self.failure = exc

    def run(self, physics: RobotLinkPhysics, limit: float) -> KeyboardInterrupt | None:
        """Start the loop and wait for it, at most ``limit`` [s] of the wall clock: past it the
        run is called off and given ``CANCEL_GRACE_S`` to end; so is it on Ctrl-C, which is
        returned (a second Ctrl-C stops waiting)."""
        deadline = time.monotonic() + limit
        self.thread.start()
        try:
            while self.thread.is_alive() and (left := deadline - time.monotonic()) > 0:
                self.thread.join(min(left, 0.5))
            if self.thread.is_alive():
                physics.cancel(
                    f"the run did not end within its real-time limit of {limit:g} s "
                    f"({physics.time:.1f} s of world time, {physics.windows} windows)"
                )
                self.thread.join(CANCEL_GRACE_S)
        except KeyboardInterrupt as exc:
            physics.cancel("interrupted")
            try:
                self.thread.join(CANCEL_GRACE_S)
            except KeyboardInterrupt:
                pass  # a second Ctrl-C: stop the robot now, without waiting for the loop
            return exc
        return None

    def stuck(self) -> str:
        """What to add to the message when the loop did not come back (else "")."""
        if not self.thread.is_alive():
            return ""
        return f"; the loop did not come back within {CANCEL_GRACE_S:g} s ({_where(self.thread)})"


def _end_run(
    physics: RobotLinkPhysics,
    loop: _LoopThread,
    interrupted: KeyboardInterrupt | None,
    log: RunLog | None,
) -> RobotRunOutcome:
    """Confirm STOP from this thread however the loop ended, then its outcome, or the error
    (:func:`run_robot_closed_loop`'s)."""
    stuck = loop.stuck()
    failure = loop.failure
    if isinstance(failure, KeyboardInterrupt):
        interrupted, failure = failure, None
    overrun = physics.cancelled if physics.cancelled != "interrupted" else None
    try:
        final = physics.stop_from_outside(START_TIMEOUT_S)
    except (MobipulatorError, OSError) as stop_exc:
        what = overrun or (str(failure) if failure is not None else None)
        what = f"{what}{stuck}; " if what else ("interrupted; " if interrupted else "")
        raise HardwareError(
            f"{what}STOP could not be confirmed ({stop_exc}); the board's link watchdog stops "
            f"every servo {physics.o.watchdog_ms} ms after the last frame it received"
        ) from (failure or stop_exc)
    if log is not None:
        log.write("note", physics.time, text="STOP confirmed", pulse_us=list(final.pulse_us))
    if interrupted is not None:
        raise interrupted
    result = loop.result
    if result is not None and log is not None:
        write_result_log(log, result)
    if overrun is not None:
        raise HardwareError(f"{overrun}{stuck}; STOP confirmed") from failure
    if failure is not None:
        if isinstance(failure, MobipulatorError):
            raise HardwareError(f"{failure}; STOP confirmed") from failure
        raise failure
    if result is None:  # pragma: no cover - the loop either returns or raises
        raise HardwareError("the closed loop ended without a result; STOP confirmed")
    return RobotRunOutcome(
        result, final, physics.windows, physics.restarts, physics.saturated, physics.deep_windows
    )


#: [s] how long a run called off (real-time limit, Ctrl-C) has to end by its own path.
CANCEL_GRACE_S = 5.0
#: [s] the real-time limit of a closed-loop run on the robot unless said otherwise.
DEFAULT_TIME_LIMIT_S = 600.0
#: The real-time limit against a world-time limit (``ExecutorOptions.max_time_s``): a
#: simulated board runs up to about 3x slower than the wall clock under load, and the robot
#: stands while the host plans.
TIME_LIMIT_FACTOR = 3.0


def default_time_limit(options: ExecutorOptions | None = None) -> float:
    """[s] :data:`DEFAULT_TIME_LIMIT_S`, or more when the executor's world-time limit asks
    for longer (``TIME_LIMIT_FACTOR`` times it, plus a minute for planning)."""
    mt = options.max_time_s if options is not None else None
    return max(DEFAULT_TIME_LIMIT_S, TIME_LIMIT_FACTOR * mt + 60.0 if mt is not None else 0.0)


def _where(thread: threading.Thread) -> str:
    """Where ``thread`` is now: its innermost frame outside the standard library."""
    import sys
    import sysconfig
    import traceback

    frame = sys._current_frames().get(thread.ident or -1)
    if frame is None:
        return "its stack is not available"
    stdlib = sysconfig.get_paths()["stdlib"]
    stack = traceback.extract_stack(frame)
    ours = [f for f in stack if not f.filename.startswith(stdlib)] or stack
    f = ours[-1]
    return f"stuck in {Path(f.filename).name}:{f.lineno} {f.name}"


def _drive_closed_loop(
    physics: RobotLinkPhysics,
    scenario: Scenario,
    sensor: ClockedSensor,
    w_opts: WindowOptions,
    options: ExecutorOptions | None,
    plan: Plan | None,
    camera_timeout_s: float,
    log: RunLog | None,
    goal_from_plan: bool,
    observer: RunObserver | None,
) -> RunResult:
    """The run's thread: set-up, the camera's first poses, the executor (no STOP: the caller)."""
    physics.begin()
    link = physics.link
    with link.keepalive(w_opts.heartbeat_s, until=lambda: physics.cancelled is not None) as check:
        physics.heartbeat_check = check
        robot, sheet = first_poses(sensor, camera_timeout_s, lambda: physics.cancelled)
        start = State(robot, se2.relative(sheet, robot))
        physics.reset(start)
        sensor.clock = physics.clock
        sensor.log = log
        sensor.on_pose = physics.observe
        sc = scenario_for_robot(scenario, physics.calibration, start)
        if plan is not None and goal_from_plan:
            sc = sc.with_goal(PlanReference(plan, start).final.T_desk_sheet)
        if log is not None:
            log.write(
                "note",
                0.0,
                text="start from the camera",
                robot=_pose(robot),
                sheet=_pose(sheet),
            )
        return run_closed_loop(
            sc, physics, sensor, robot_executor_options(w_opts, options), plan, observer
        )


def write_result_log(log: RunLog, result: RunResult) -> None:
    """The estimates of the trace, the plans, the events and the result, after the run."""
    tr = result.trace
    for i, t in enumerate(tr.times):
        log.write(
            "estimate",
            float(t),
            robot=_pose(tr.est_robot[i]),
            sheet=_pose(tr.est_sheet[i]),
            std_m=math.sqrt(max(float(np.trace(tr.est_cov_sheet[i])) / 2.0, 0.0)),
        )
    for t, plan in result.plans:
        log.write("plan", t, duration_s=plan.duration, segments=len(plan.segments))
    for e in result.events:
        fields = e.to_dict()
        del fields["time"]
        fields["event"] = fields.pop("kind")
        log.write("event", e.time, **fields)
    log.write("result", result.time_s, **result.to_dict())
