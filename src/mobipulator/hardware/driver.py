"""Drive the robot through a plan: wheel speeds to pulse widths, a window of queued segments.

``run_plan`` is the host sequence of docs/PROTOCOL.md:

1. Convert every segment's wheel speeds (rad/s) to pulse widths (us) with the servo calibration,
   and the durations to whole milliseconds from the rounded cumulative times (so rounding never
   accumulates); a speed beyond the calibrated range is refused before anything moves.
2. ``STOP`` (a known state), ``SET_STOP_PULSES`` from the calibration, ``SET_WATCHDOG``.
3. Queue up to ``window`` segments, ``START``; then every ``status_interval_s`` ask ``STATUS``
   (which also feeds the board's link watchdog), report progress, and top the queue up. A ``NACK
   QUEUE_FULL`` (busy) just waits for the next status.
4. When the last segment has run, or on Ctrl-C, or on any error: ``SET_STOP_PULSES`` (again: a
   board that reset has forgotten them), ``STOP``, and confirm with ``STATUS`` (idle, every output
   at its stop pulse). If even that fails, the board's link watchdog stops the servos
   ``watchdog_ms`` after the last frame it received.

A reset of the board during the run (``READY``, board time going back: see ``link``) ends the run
at the request that notices it, naming the reset, its cause and how many segments had started.

Stop pulses outside the stop-pulse band (``RunSettings.stop_band_us``, default 1300..1700 us, and
the band the firmware reports in ``HELLO_REPLY``) are refused before anything is sent.

The segments are timed by the board, not by this loop: the host only has to keep the queue from
running dry, which a window of a few segments does with seconds to spare.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mobipulator.errors import HardwareError, InvalidValueError, MobipulatorError, PlanFormatError
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import Calibration, wheel_speeds_to_pulses
from mobipulator.hardware.link import BoardResetError, Link
from mobipulator.schedule import Plan

SEQ_MODULUS = 0xFFFF  # seq runs 0..0xFFFE: 0xFFFF (NO_SEQ) means "no segment ran yet"
DEFAULT_STOP_BAND_US = (p.STOP_MIN_US, p.STOP_MAX_US)


def check_stop_band(band: Sequence[int], field: str = "stop_band_us") -> tuple[int, int]:
    """A stop-pulse band (lowest, highest) us within the protocol's pulse range."""
    values = tuple(band)
    if (
        len(values) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in values)
        or not p.PULSE_MIN_US <= values[0] < values[1] <= p.PULSE_MAX_US
    ):
        raise InvalidValueError(
            field,
            band,
            f"two integers LOW,HIGH with {p.PULSE_MIN_US} <= LOW < HIGH <= {p.PULSE_MAX_US} us",
        )
    return values[0], values[1]


def check_stop_pulses(
    stop_pulses_us: Sequence[int],
    band: Sequence[int] = DEFAULT_STOP_BAND_US,
    hello: p.HelloReply | None = None,
    source: str | None = None,
) -> tuple[int, int, int, int]:
    """The four stop pulses, if each lies in ``band`` and in the board's band (``hello``).

    Raises:
        InvalidValueError: names the wheel (``wheel.N.stop_pulse_us``), its value and the band.
    """
    lo, hi = check_stop_band(band)
    what = "the stop-pulse band"
    if hello is not None and (hello.stop_min_us > lo or hello.stop_max_us < hi):
        lo, hi = max(lo, hello.stop_min_us), min(hi, hello.stop_max_us)
        what = (
            f"the stop-pulse band, narrowed by the board's {hello.stop_min_us}..{hello.stop_max_us}"
        )
    values = tuple(int(x) for x in stop_pulses_us)
    if len(values) != p.CHANNELS:
        raise InvalidValueError("stop_pulses_us", values, "four pulse widths, wheels 1..4")
    for wheel, value in enumerate(values, start=1):
        if not lo <= value <= hi:
            raise InvalidValueError(
                f"wheel.{wheel}.stop_pulse_us",
                value,
                f"{lo}..{hi} us ({what}; a stop pulse outside it would spin the wheel)",
                source,
            )
    return values  # type: ignore[return-value]


@dataclass(frozen=True)
class WireSegment:
    """One ``QUEUE_SEGMENT`` as sent: ``index`` is the plan segment it comes from.

    Attributes:
        index: index of the plan segment (a long plan segment may become several wire segments).
        start_ms: commanded start, ms after ``START`` (cumulative, rounded once).
        duration_ms: duration in whole ms (1..600000).
        pulse_us: the four pulse widths, us.
        label: the plan segment's label.
    """

    index: int
    start_ms: int
    duration_ms: int
    pulse_us: tuple[int, int, int, int]
    label: str


def plan_to_wire_segments(plan: Plan, calibration: Calibration) -> list[WireSegment]:
    """The wire segments of ``plan``; zero-length segments (after rounding) are left out.

    Raises:
        PlanFormatError: a wheel speed exceeds the calibrated range (names segment and wheel).
    """
    speeds = plan.wheel_speed_array()
    if speeds.shape[0] == 0:
        return []
    try:
        pulses = wheel_speeds_to_pulses(calibration, speeds)
    except InvalidValueError as exc:
        raise PlanFormatError(
            exc.field.replace("wheel_speeds[", "segments[", 1).replace("][", "].wheel_speeds[", 1),
            exc.value,
            exc.accepted + " (calibration: " + (calibration.source or "given") + ")",
        ) from exc
    bounds = np.round(1000.0 * np.concatenate([[0.0], np.cumsum(plan.durations())])).astype(int)
    out = []
    for i, seg in enumerate(plan.segments):
        start, end = int(bounds[i]), int(bounds[i + 1])
        pulse = tuple(int(x) for x in pulses[i])
        while end - start > 0:
            d = min(end - start, p.DURATION_MAX_MS)
            out.append(WireSegment(i, start, d, pulse, seg.label))  # type: ignore[arg-type]
            start += d
    return out


@dataclass(frozen=True)
class RunSettings:
    """How the plan is streamed.

    Attributes:
        window: segments kept queued on the board ahead of the running one (<= its capacity).
        status_interval_s: period of STATUS requests (also the heartbeat; <= 0.1 s by protocol).
        watchdog_ms: link watchdog timeout set on the board.
        stop_confirm_timeout_s: how long to wait for STATUS to show the stop after STOP.
        end_margin_s: how long past the plan's duration the run may take before it is an error,
            on the board's clock (its STATUS ``time_ms``: a simulated board that runs slower
            than the wall clock under load is not late); the wall clock is only an outer cap
            at ``WALL_CAP_FACTOR`` times that.
        stop_band_us: stop pulses accepted (lowest, highest), us.
    """

    window: int = 8
    status_interval_s: float = 0.03
    watchdog_ms: int = 250
    stop_confirm_timeout_s: float = 1.0
    end_margin_s: float = 3.0
    stop_band_us: tuple[int, int] = DEFAULT_STOP_BAND_US

    def __post_init__(self) -> None:
        if not 1 <= self.window <= 255:
            raise InvalidValueError("window", self.window, "1..255 segments")
        if not 0.005 <= self.status_interval_s <= 0.1:
            raise InvalidValueError("status_interval_s", self.status_interval_s, "0.005..0.1 s")
        if not p.WATCHDOG_MIN_MS <= self.watchdog_ms <= p.WATCHDOG_MAX_MS:
            raise InvalidValueError(
                "watchdog_ms", self.watchdog_ms, f"{p.WATCHDOG_MIN_MS}..{p.WATCHDOG_MAX_MS} ms"
            )
        check_stop_band(self.stop_band_us)


@dataclass(frozen=True)
class RunProgress:
    """Where the run is: passed to the progress callback after every status.

    Attributes:
        fraction: 0..1 of the plan's duration done (board time).
        segment: index of the running plan segment (-1 before the first starts).
        segments: number of plan segments.
        label: label of the running segment.
        elapsed_s, total_s: board time into the plan and the plan's duration, s.
    """

    fraction: float
    segment: int
    segments: int
    label: str
    elapsed_s: float
    total_s: float


class DriveStatus(enum.StrEnum):
    """How ``run_plan`` ended (a StrEnum: ``DriveStatus.COMPLETED == "completed"``)."""

    COMPLETED = "completed"
    INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class RunResult:
    """Outcome of ``run_plan``.

    Attributes:
        status: :class:`DriveStatus`: COMPLETED (every segment ran) or INTERRUPTED (Ctrl-C;
            stopped and confirmed); a string "completed"/"interrupted" given here is converted.
        wire_segments: how many QUEUE_SEGMENTs the plan needed.
        started: how many of them the board started.
        final_status: the STATUS_REPLY that confirmed the stop.
        firmware_version: as reported by HELLO.
    """

    status: DriveStatus
    wire_segments: int
    started: int
    final_status: p.Status
    firmware_version: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", DriveStatus(self.status))


def stop_and_confirm(link: Link, stop_pulses_us: Sequence[int], timeout_s: float = 1.0) -> p.Status:
    """Send SET_STOP_PULSES and STOP, then ask STATUS until the board is idle with every output
    at its stop pulse. The stop pulses go first because a board that reset has forgotten them
    (its outputs are then off, or at the stop pulses in its EEPROM).

    Raises:
        HardwareError: STOP not acknowledged, or not visible in STATUS within ``timeout_s``.
    """
    want = tuple(int(x) for x in stop_pulses_us)
    link.ack(p.SetStopPulses(want))  # type: ignore[arg-type]
    link.ack(p.Stop())
    deadline = time.monotonic() + timeout_s
    while True:
        st = link.status()
        if st.state == p.State.IDLE and tuple(st.pulse_us) == want:
            return st
        if time.monotonic() > deadline:
            raise HardwareError(
                f"STOP acknowledged but STATUS shows state {st.state} and pulses {st.pulse_us} "
                f"after {timeout_s:g} s; expected idle at {want}"
            )
        time.sleep(0.01)


class _Stream:
    """State of one run: what was queued, what the board has started."""

    def __init__(self, link: Link, segments: list[WireSegment], base_seq: int) -> None:
        self.link = link
        self.segments = segments
        self.base = base_seq
        self.queued = 0  # wire segments the board accepted
        self.started = 0  # wire segments the board started (the running one included)
        self.first_seen_ms: dict[int, int] = {}

    def seq(self, k: int) -> int:
        return (self.base + k) % SEQ_MODULUS

    def started_from(self, st: p.Status) -> int:
        """Number of our wire segments the board has started, from a status."""
        if st.seq == p.NO_SEQ or self.queued == 0:
            return 0
        hint = self.queued - 1
        idx = hint - (self.seq(hint) - st.seq) % SEQ_MODULUS
        return max(idx + 1, 0)

    def queue_next(self) -> bool:
        """Send the next segment; False if the board is busy (queue full)."""
        k = self.queued
        seg = self.segments[k]

        def verify() -> p.Status | None:
            st = self.link.status()
            board_has = self.started_from(st) + st.queue_depth
            return st if board_has >= k + 1 else None

        # started_from must count the segment being verified as possibly queued.
        self.queued = k + 1
        reply = self.link.ack(
            p.QueueSegment(self.seq(k), seg.duration_ms, seg.pulse_us),
            verify=verify,
            allow_nack=frozenset({p.ErrorCode.QUEUE_FULL}),
        )
        if isinstance(reply, p.Nack):
            self.queued = k
            return False
        return True

    def top_up(self, window: int) -> None:
        while self.queued < len(self.segments) and self.queued - self.started < window:
            if not self.queue_next():
                return


class _StopRequested(Exception):
    """``run_plan``'s caller asked for the stop (its ``stop_requested``)."""


#: The wall clock's outer cap on a run: this many times the board-time allowance.
WALL_CAP_FACTOR = 3.0


def run_plan(
    link: Link,
    plan: Plan,
    calibration: Calibration,
    *,
    settings: RunSettings = RunSettings(),
    progress: Callable[[RunProgress], None] | None = None,
    on_segment: Callable[[WireSegment | None, float], None] | None = None,
    stop_requested: Callable[[], bool] | None = None,
) -> RunResult:
    """Run ``plan`` on the robot behind ``link`` (already connected) and stop it at the end.

    ``stop_requested()`` (a caller that stops the run from another thread, as the console's
    Stop does: it sends STOP itself) is asked after every STATUS: once true the run ends
    INTERRUPTED (STOP confirmed as for Ctrl-C), and whatever the stream met after the request
    (a window the caller refused, the board idle at its STOP) is the stop's doing, not a fault.

    ``on_segment(segment, t_s)`` (a run log's hook) is told of each wire segment once a STATUS
    shows the board started it, with the host's ``time.monotonic()`` [s] it was commanded to
    start at (when START was sent, plus its ``start_ms``); at the plan's end ``(None, t_s)``
    with the time the last segment ended.

    Raises:
        PlanFormatError: a wheel speed is beyond the calibration (nothing was sent).
        HardwareError: the link failed, the board refused a command, its watchdog fired, or the
            run overran; STOP was sent and the message says whether it was confirmed.
    """
    segments = plan_to_wire_segments(plan, calibration)
    hello = link.hello or link.query_hello()
    stop_pulses = list(
        check_stop_pulses(
            [int(x) for x in calibration.stop_pulses_us],
            settings.stop_band_us,
            hello,
            calibration.source or None,
        )
    )
    resets_before = len(link.resets)
    window = max(1, min(settings.window, hello.queue_capacity))
    total_ms = segments[-1].start_ms + segments[-1].duration_ms if segments else 0
    outcome = DriveStatus.COMPLETED
    failure: BaseException | None = None
    stream: _Stream | None = None
    try:
        link.ack(p.Stop())
        link.ack(p.SetStopPulses(tuple(stop_pulses)))  # type: ignore[arg-type]
        link.ack(p.SetWatchdog(settings.watchdog_ms))
        st = link.status()
        stream = _Stream(link, segments, 0 if st.seq == p.NO_SEQ else (st.seq + 1) % SEQ_MODULUS)
        if segments:
            _stream_segments(
                link, stream, plan, window, total_ms, settings, progress, on_segment, stop_requested
            )
    except KeyboardInterrupt:
        outcome = DriveStatus.INTERRUPTED
    except Exception as exc:
        if stop_requested is not None and stop_requested():
            outcome = DriveStatus.INTERRUPTED  # the caller's STOP (docstring)
        else:
            failure = _failure(link, stream, segments, exc)
    try:
        final = stop_and_confirm(link, stop_pulses, settings.stop_confirm_timeout_s)
    except (MobipulatorError, OSError) as stop_exc:
        what = (
            f"{failure}; "
            if failure is not None
            else ("interrupted; " if outcome is not DriveStatus.COMPLETED else "")
        )
        raise HardwareError(
            f"{what}STOP could not be confirmed ({stop_exc}); the board's link watchdog stops "
            f"every servo {settings.watchdog_ms} ms after the last frame it received"
        ) from (failure or stop_exc)
    if failure is None and len(link.resets) > resets_before:
        failure = HardwareError(f"{link.resets[-1].describe()} during the run")
    if failure is not None:
        raise HardwareError(f"{failure}; stop pulses re-sent, STOP confirmed") from failure
    started = stream.started if stream is not None else 0
    if outcome is DriveStatus.COMPLETED and started < len(segments):
        raise HardwareError(f"run ended after {started} of {len(segments)} segments")
    return RunResult(outcome, len(segments), started, final, hello.firmware_version)


def _failure(
    link: Link, stream: _Stream | None, segments: list[WireSegment], exc: Exception
) -> BaseException:
    """What a run that ``exc`` ended reports (any exception: a crash in the loop must still
    stop the robot, which the caller does next)."""
    if not isinstance(exc, BoardResetError):
        return exc
    started = stream.started if stream is not None else 0
    reset = exc.reset
    if reset.reset_cause is None:  # noticed from the board time: ask the board why
        try:
            reset = dataclasses.replace(reset, reset_cause=link.query_hello().reset_cause)
        except MobipulatorError:
            pass
    failure = HardwareError(
        f"{reset.describe()} during the run: {started} of {len(segments)} segments had "
        "started (the last one cut short)"
    )
    failure.__cause__ = exc
    return failure


def _stream_segments(
    link: Link,
    stream: _Stream,
    plan: Plan,
    window: int,
    total_ms: int,
    settings: RunSettings,
    progress: Callable[[RunProgress], None] | None,
    on_segment: Callable[[WireSegment | None, float], None] | None = None,
    stop_requested: Callable[[], bool] | None = None,
) -> None:
    segments = stream.segments
    stream.top_up(window)
    # The log's clock starts when START is sent: the board starts on receiving it, so a stamp
    # of START + an offset is never later than the board's own moment (the acknowledgement's
    # return trip would put every stamp that much in the future).
    t_sent = time.monotonic()
    link.ack(p.Start())
    t_start = time.monotonic()
    allowed_s = total_ms / 1000.0 + settings.end_margin_s
    wall_deadline = t_start + WALL_CAP_FACTOR * allowed_s
    board_start_ms: int | None = None
    resets = len(link.resets)
    while True:
        st = link.status()
        if stop_requested is not None and stop_requested():
            raise _StopRequested  # run_plan: INTERRUPTED, STOP confirmed
        if board_start_ms is None:
            board_start_ms = st.time_ms
        if len(link.resets) > resets:  # noticed outside a request (Link.poll)
            raise BoardResetError(link.resets[-1], "STATUS")
        started = stream.started_from(st)
        if on_segment is not None:
            for k in range(stream.started, started):
                on_segment(segments[k], t_sent + segments[k].start_ms / 1000.0)
        stream.started = started
        if st.watchdog_tripped:
            raise HardwareError(
                f"the board's link watchdog stopped the servos during segment {started - 1}"
            )
        running = started - 1
        if running >= 0:
            stream.first_seen_ms.setdefault(running, st.time_ms)
        done = started == len(segments) and st.queue_depth == 0 and st.state == p.State.IDLE
        if st.state == p.State.IDLE and not done and started > 0:
            raise HardwareError(
                f"the board went idle after {started} of {len(segments)} segments "
                f"(queue ran empty: the host fell behind)"
            )
        if progress is not None:
            progress(_progress(stream, plan, running, st, total_ms, done))
        if done:
            if on_segment is not None:
                on_segment(None, t_sent + total_ms / 1000.0)
            return
        board_s = ((st.time_ms - board_start_ms) & 0xFFFFFFFF) / 1000.0
        if board_s > allowed_s or time.monotonic() > wall_deadline:
            raise HardwareError(
                f"the plan ({total_ms / 1000:g} s) has not finished after "
                f"{board_s:.1f} s of board time ({time.monotonic() - t_start:.1f} s wall): "
                f"segment {running + 1} of {len(segments)}"
            )
        stream.top_up(window)
        time.sleep(settings.status_interval_s)


def _progress(
    stream: _Stream, plan: Plan, running: int, st: p.Status, total_ms: int, done: bool
) -> RunProgress:
    segs = stream.segments
    if done:
        elapsed = total_ms
    elif running < 0:
        elapsed = 0
    else:
        seg = segs[running]
        into = st.time_ms - stream.first_seen_ms[running]
        elapsed = seg.start_ms + min(max(into, 0), seg.duration_ms)
    index = segs[max(running, 0)].index
    return RunProgress(
        fraction=elapsed / total_ms if total_ms else 1.0,
        segment=index if running >= 0 else -1,
        segments=len(plan.segments),
        label=segs[max(running, 0)].label,
        elapsed_s=elapsed / 1000.0,
        total_s=total_ms / 1000.0,
    )


def store_stop_pulses(
    link: Link,
    stop_pulses_us: Sequence[int],
    band: Sequence[int] = DEFAULT_STOP_BAND_US,
    source: str | None = None,
) -> p.Status:
    """Make ``stop_pulses_us`` the board's stop pulses and keep them in its EEPROM, so that after
    any reset it outputs them from its first servo frame; then STOP and confirm.

    Raises:
        InvalidValueError: a stop pulse outside ``band`` or the board's band (nothing sent).
        HardwareError, ProtocolError: the board refused (it refuses while a plan runs) or the
            EEPROM did not read back.
    """
    stops = check_stop_pulses(stop_pulses_us, band, link.hello, source)
    link.ack(p.StoreStopPulses(stops))
    return stop_and_confirm(link, stops)


#: Longest jog: a wiring check, not a way to drive the robot.
JOG_MAX_S = 60.0


@dataclass(frozen=True)
class JogResult:
    """Outcome of ``jog_wheel``: the pulses sent and the STATUS that confirmed the stop."""

    wheel: int
    pulse_us: tuple[int, int, int, int]
    stop_pulses_us: tuple[int, int, int, int]
    interrupted: bool
    final_status: p.Status


def jog_wheel(
    link: Link,
    wheel: int,
    pulse_us: int,
    duration_s: float,
    stop_pulses_us: Sequence[int],
    *,
    band: Sequence[int] = DEFAULT_STOP_BAND_US,
    sleep: Callable[[float], None] = time.sleep,
) -> JogResult:
    """Turn one wheel (1..4) at ``pulse_us`` for ``duration_s`` of the board's clock, the others
    at their stop pulses, then STOP and confirm it (also on Ctrl-C or any error). The link's
    heartbeat keeps the board's watchdog fed meanwhile; a board reset ends the jog at once.

    Raises:
        InvalidValueError: wheel, pulse, duration or stop pulses out of range (nothing sent).
        HardwareError: the link failed or the board reset (STOP re-sent and confirmed).
    """
    if wheel not in (1, 2, 3, 4):
        raise InvalidValueError("--wheel", wheel, "1, 2, 3 or 4")
    if not (isinstance(pulse_us, int) and p.PULSE_MIN_US <= pulse_us <= p.PULSE_MAX_US):
        raise InvalidValueError("--pulse-us", pulse_us, f"{p.PULSE_MIN_US}..{p.PULSE_MAX_US} us")
    if not (isinstance(duration_s, int | float) and 0 < duration_s <= JOG_MAX_S):
        raise InvalidValueError("--for", duration_s, f"a time in (0, {JOG_MAX_S:g}] s")
    stops = check_stop_pulses(stop_pulses_us, band, link.hello)
    pulses = list(stops)
    pulses[wheel - 1] = pulse_us
    interrupted = False
    failure: BaseException | None = None
    try:
        link.ack(p.SetStopPulses(stops))
        with link.keepalive() as check:
            link.ack(p.SetPulses(tuple(pulses)))  # type: ignore[arg-type]
            # Timed on the board's clock (STATUS time_ms), as the wheel turns by it; the wall
            # clock only caps a board whose clock stopped.
            board_start_ms = link.status().time_ms
            wall_end = time.monotonic() + WALL_CAP_FACTOR * duration_s + 1.0
            while time.monotonic() < wall_end:
                sleep(0.02)
                check()
                if ((link.status().time_ms - board_start_ms) & 0xFFFFFFFF) >= duration_s * 1000:
                    break
    except KeyboardInterrupt:
        interrupted = True
    except MobipulatorError as exc:
        failure = exc
    try:
        final = stop_and_confirm(link, stops)
    except MobipulatorError as stop_exc:
        raise HardwareError(
            f"{failure or 'jog'}; STOP could not be confirmed ({stop_exc}); the board's link "
            "watchdog stops every servo within its timeout"
        ) from (failure or stop_exc)
    if failure is not None:
        raise HardwareError(f"{failure}; stop pulses re-sent, STOP confirmed") from failure
    return JogResult(wheel, tuple(pulses), stops, interrupted, final)  # type: ignore[arg-type]
