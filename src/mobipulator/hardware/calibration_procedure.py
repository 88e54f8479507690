"""The interactive calibration dialog: find each stop pulse, then time rotations by keystroke.

The person watches one wheel at a time (robot lifted, a mark on each wheel, a pointer fixed to the
chassis) and answers prompts; the procedure sets the pulse widths through a ``PulseOutput`` (the
serial link in use, a simulated servo in tests). Everything it needs from the outside world is
injected: ``ask`` (the prompt/answer function, ``input`` for a person), ``clock`` (seconds,
monotonic; ``time.monotonic`` for a person) and ``say`` (messages). Keystroke timing is the clock
read the moment ``ask`` returns.

1. Stop pulses, wheel by wheel, by bisection: the wheel is driven at both ends of the search range
   (this also reveals the mounting sign: the way a pulse above the stop turns the wheel), then the
   range is halved on each answer "forward"/"backward" until the wheel is "still"; from that still
   pulse two more bisections find the edges of the dead band. The stop pulse is the centre of the
   band. Each one found becomes the output's stop pulse (``PulseOutput.stop``).
2. Speed curves, wheel by wheel, once every stop pulse is known (so the other three wheels stand
   still meanwhile): at each offset from the stop pulse, both sides, the person presses Enter when
   the mark passes the pointer and again when it has turned the stated angle (30..360 degrees, as
   in the seed paper's Section V), ``repeats`` times.
3. The measurements are fitted by ``calibration_fit.fit_calibration``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from mobipulator.errors import InvalidValueError, MobipulatorError
from mobipulator.hardware.calibration import (
    NOMINAL_STOP_PULSE_US,
    PULSE_MAX_US,
    PULSE_MIN_US,
    WHEELS,
)
from mobipulator.hardware.calibration_fit import CalibrationFit, Measurement, fit_calibration

MOTION_PROMPT_SUFFIX = "[s]till / [f]orward / [b]ackward? "


class CalibrationAborted(MobipulatorError):
    """The person ended the calibration dialog (answered 'q')."""


class PulseOutput(Protocol):
    """Something that drives the four servos at given pulse widths until told otherwise."""

    def set_pulses(self, pulse_us: Sequence[int]) -> None:
        """Drive wheels 1..4 at ``pulse_us`` (four ints, us) from now on."""

    def stop(self, stop_pulse_us: Sequence[int]) -> None:
        """Hold wheels 1..4 still at ``stop_pulse_us`` (four ints, us) and make these the pulses
        the output itself falls back to (the board's STOP and link watchdog); return once done."""


@dataclass(frozen=True)
class ProcedureSettings:
    """Parameters of the calibration dialog.

    Attributes:
        wheels: the wheels to calibrate, in order (all four for a complete calibration file).
        search_low_us, search_high_us: pulse range (us) in which the stop pulse is sought; the
            wheel must turn at both ends.
        offsets_us: offsets from the stop pulse (us) at which rotations are timed, both sides.
        angles_deg: rotation angles timed at each offset (each repeated ``repeats`` times).
        repeats: timings per offset and angle.
    """

    wheels: tuple[int, ...] = WHEELS
    search_low_us: int = 1300
    search_high_us: int = 1700
    offsets_us: tuple[float, ...] = (15.0, 30.0, 50.0, 80.0, 120.0, 200.0)
    angles_deg: tuple[float, ...] = (360.0,)
    repeats: int = 2

    def __post_init__(self) -> None:
        if not self.wheels or any(w not in WHEELS for w in self.wheels):
            raise InvalidValueError("wheels", self.wheels, "wheel numbers from 1, 2, 3, 4")
        if not (PULSE_MIN_US <= self.search_low_us < self.search_high_us <= PULSE_MAX_US):
            raise InvalidValueError(
                "search range",
                (self.search_low_us, self.search_high_us),
                f"{PULSE_MIN_US:g} <= low < high <= {PULSE_MAX_US:g} us",
            )
        if not self.offsets_us or any(not 0.0 < o <= 1000.0 for o in self.offsets_us):
            raise InvalidValueError("offsets_us", self.offsets_us, "offsets in (0, 1000] us")
        if not self.angles_deg or any(not 0.0 < a <= 3600.0 for a in self.angles_deg):
            raise InvalidValueError("angles_deg", self.angles_deg, "angles in (0, 3600] degrees")
        if self.repeats < 1:
            raise InvalidValueError("repeats", self.repeats, "an integer >= 1")


@dataclass(frozen=True)
class StopSearch:
    """Result of the stop-pulse dialog of one wheel.

    Attributes:
        wheel: 1..4.
        stop_pulse_us: centre of the dead band, us.
        still_low_us, still_high_us: lowest and highest pulse (us) reported still (equal to the
            neighbouring moving pulses' midpoint if no pulse was still).
        mounting_sign: +1 if a pulse above the stop turned the wheel forward, else -1.
    """

    wheel: int
    stop_pulse_us: float
    still_low_us: float
    still_high_us: float
    mounting_sign: int


@dataclass(frozen=True)
class ProcedureResult:
    """Everything the dialog measured, and the fit.

    Attributes:
        stops: stop searches of the calibrated wheels, in order.
        measurements: all measurements (still observations and timed rotations).
        fit: the fitted calibration (all four wheels), or None if fewer were calibrated.
    """

    stops: tuple[StopSearch, ...]
    measurements: tuple[Measurement, ...]
    fit: CalibrationFit | None


@dataclass
class _Dialog:
    output: PulseOutput
    ask: Callable[[str], str]
    clock: Callable[[], float]
    say: Callable[[str], None]
    pulses: list[int] = field(default_factory=lambda: [round(NOMINAL_STOP_PULSE_US)] * 4)
    measurements: list[Measurement] = field(default_factory=list)

    def drive(self, wheel: int, pulse_us: int) -> None:
        self.pulses[wheel - 1] = int(pulse_us)
        self.output.set_pulses(list(self.pulses))

    def motion(self, wheel: int, pulse_us: int) -> str:
        """Drive ``wheel`` at ``pulse_us``, ask how it moves: 'still', 'forward' or 'backward'."""
        self.drive(wheel, pulse_us)
        t0 = self.clock()
        while True:
            answer = self.ask(f"wheel {wheel} at {pulse_us} us: {MOTION_PROMPT_SUFFIX}")
            word = answer.strip().lower()
            if word in ("q", "quit"):
                raise CalibrationAborted("calibration ended by the operator")
            for name in ("still", "forward", "backward"):
                if word and name.startswith(word):
                    if name == "still":
                        watched = max(self.clock() - t0, 1e-3)
                        self.measurements.append(
                            Measurement(wheel, pulse_us, "still", 0.0, watched)
                        )
                    return name
            self.say(f"answer s, f or b (or q to quit), not {answer!r}")

    def servo_sign(self, wheel: int, pulse_us: int, mounting_sign: int) -> int:
        """+1/-1/0: the servo's own rotation sense at ``pulse_us`` as the operator reports it."""
        answer = self.motion(wheel, pulse_us)
        if answer == "still":
            return 0
        return mounting_sign * (1 if answer == "forward" else -1)

    def find_stop(self, wheel: int, settings: ProcedureSettings) -> StopSearch:
        lo, hi = settings.search_low_us, settings.search_high_us
        self.say(f"wheel {wheel}: finding the stop pulse between {lo} and {hi} us")
        at_hi = self.motion(wheel, hi)
        at_lo = self.motion(wheel, lo)
        if "still" in (at_hi, at_lo) or at_hi == at_lo:
            raise InvalidValueError(
                f"search range of wheel {wheel}",
                (lo, hi),
                "a range whose ends turn the wheel in opposite directions (widen it)",
            )
        mounting = 1 if at_hi == "forward" else -1
        # Invariant: the servo turns negative at lo and positive at hi.
        still: int | None = None
        while hi - lo > 1:
            mid = (lo + hi) // 2
            s = self.servo_sign(wheel, mid, mounting)
            if s == 0:
                still = mid
                break
            if s < 0:
                lo = mid
            else:
                hi = mid
        if still is None:
            # No pulse width is still (a dead band under 1 us): rest at the nearer of the two.
            centre = 0.5 * (lo + hi)
            self.drive(wheel, round(centre))
            return StopSearch(wheel, centre, centre, centre, mounting)
        # Edges of the dead band: lowest still pulse in (lo, still], highest in [still, hi).
        low_still, a = still, lo
        while low_still - a > 1:
            mid = (a + low_still) // 2
            if self.servo_sign(wheel, mid, mounting) == 0:
                low_still = mid
            else:
                a = mid
        high_still, b = still, hi
        while b - high_still > 1:
            mid = (high_still + b + 1) // 2
            if self.servo_sign(wheel, mid, mounting) == 0:
                high_still = mid
            else:
                b = mid
        stop = 0.5 * (low_still + high_still)
        self.drive(wheel, round(stop))
        self.say(
            f"wheel {wheel}: still from {low_still} to {high_still} us, stop pulse {stop:g} us"
        )
        return StopSearch(wheel, stop, float(low_still), float(high_still), mounting)

    def time_rotations(self, stop: StopSearch, settings: ProcedureSettings) -> None:
        wheel = stop.wheel
        for offset in settings.offsets_us:
            for side in (1, -1):
                pulse = round(stop.stop_pulse_us + side * offset)
                pulse = int(min(max(pulse, PULSE_MIN_US), PULSE_MAX_US))
                direction = "forward" if side * stop.mounting_sign > 0 else "backward"
                self.drive(wheel, pulse)
                self.say(f"wheel {wheel} at {pulse} us should turn {direction}")
                for angle in settings.angles_deg:
                    for _ in range(settings.repeats):
                        if not self.time_one(wheel, pulse, direction, angle):
                            break
        self.drive(wheel, round(stop.stop_pulse_us))

    def time_one(self, wheel: int, pulse: int, direction: str, angle: float) -> bool:
        """One timed rotation; False if the operator reports the wheel still."""
        answer = self.ask(
            f"wheel {wheel} at {pulse} us: press Enter when the mark passes the pointer "
            "(s if the wheel stands still, q to quit) "
        )
        word = answer.strip().lower()
        if word in ("q", "quit"):
            raise CalibrationAborted("calibration ended by the operator")
        if word == "s":
            # Not recorded as 'still': the dead band is already measured by the bisection, and a
            # still row here would move the fitted stop pulse off the centre of that band.
            self.say(f"wheel {wheel} does not turn at {pulse} us; pulse skipped")
            return False
        t0 = self.clock()
        turns = f" ({angle / 360.0:g} turn{'s' if angle != 360.0 else ''})" if angle >= 360 else ""
        answer = self.ask(
            f"wheel {wheel}: press Enter when the mark has turned {angle:g} degrees{turns} "
        )
        t1 = self.clock()
        if answer.strip().lower() in ("q", "quit"):
            raise CalibrationAborted("calibration ended by the operator")
        if t1 - t0 <= 0.0:
            self.say("no time elapsed between the two presses; this timing is discarded")
            return True
        self.measurements.append(Measurement(wheel, pulse, direction, angle, t1 - t0))
        return True


def run_calibration_procedure(
    output: PulseOutput,
    settings: ProcedureSettings,
    *,
    ask: Callable[[str], str],
    clock: Callable[[], float],
    say: Callable[[str], None],
) -> ProcedureResult:
    """Run the dialog for ``settings.wheels`` and fit the result (see the module docstring).

    All wheels rest at the nominal stop pulse until their own stop pulse is found, and at the found
    one from then on; the rotations are timed once every stop pulse is known. The procedure ends
    with ``output.stop`` at the stop pulses found (nominal for wheels not reached), also when it
    ends by an error or an interrupt.

    Raises:
        CalibrationAborted: the operator answered 'q'.
        InvalidValueError: the search range does not bracket a stop pulse.
    """
    dialog = _Dialog(output, ask, clock, say)
    stops: list[StopSearch] = []
    rest = [round(NOMINAL_STOP_PULSE_US)] * 4
    try:
        for wheel in settings.wheels:
            stop = dialog.find_stop(wheel, settings)
            stops.append(stop)
            rest[wheel - 1] = round(stop.stop_pulse_us)
            output.stop(rest)
        dialog.pulses = list(rest)
        say("stop pulses found; now the speed curves (the other wheels stand still meanwhile)")
        for stop in stops:
            dialog.time_rotations(stop, settings)
    finally:
        output.stop(rest)
    fit = None
    if sorted(s.wheel for s in stops) == list(WHEELS):
        signs = {s.wheel: s.mounting_sign for s in stops}
        fit = fit_calibration(
            dialog.measurements,
            mounting_signs=signs,
            source=f"interactive calibration, {len(dialog.measurements)} measurements",
        )
    return ProcedureResult(tuple(stops), tuple(dialog.measurements), fit)
