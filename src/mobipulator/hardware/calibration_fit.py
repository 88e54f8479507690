"""Fit a servo calibration from timed rotations (the seed paper's Section V procedure, as numbers).

A measurement is one timed rotation: wheel ``wheel`` driven at ``pulse_us`` turned ``angle_deg``
degrees in ``time_s`` seconds in ``direction`` "forward" (w > 0, the top of the wheel moves towards
the robot's front) or "backward"; or, with direction "still", the wheel did not move at ``pulse_us``
(``angle_deg`` 0, ``time_s`` how long it was watched).

The fit, per servo:

1. Stop pulse: the centre of the pulses reported still; without "still" rows, the midpoint of the
   zero crossings of straight lines through the slowest moving pulses on each side.
2. Per side of the stop pulse: the speed at each distinct pulse width from its timings
   (``rate_from_timings``: least squares of time against angle, robust to a bad keystroke), made
   non-decreasing in the offset by weighted isotonic regression (pool adjacent
   violators), with a dead band of zero speed up to the widest still offset.
3. A monotone cubic (PCHIP) through those knots: ``calibration.SpeedCurve``.

Residuals are measured minus fitted wheel speed (rad/s) for every moving measurement.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mobipulator.atomic import atomic_path
from mobipulator.errors import InvalidValueError
from mobipulator.hardware.calibration import (
    DEFAULT_MOUNTING_SIGNS,
    PULSE_MAX_US,
    PULSE_MIN_US,
    WHEELS,
    Calibration,
    FloatArray,
    ServoCalibration,
    SpeedCurve,
)
from mobipulator.inputs import read_text

DIRECTIONS = ("forward", "backward", "still")
CSV_COLUMNS = ("wheel", "pulse_us", "direction", "angle_deg", "time_s")


@dataclass(frozen=True)
class Measurement:
    """One timed rotation of one wheel at a constant pulse width.

    Attributes:
        wheel: 1..4.
        pulse_us: the pulse width sent, in us.
        direction: "forward", "backward" (kinematic sense of the wheel) or "still".
        angle_deg: rotation observed, in degrees (0 for "still").
        time_s: time the rotation took (or the wheel was watched, for "still"), in seconds.
    """

    wheel: int
    pulse_us: float
    direction: str
    angle_deg: float
    time_s: float

    def __post_init__(self) -> None:
        if self.wheel not in WHEELS:
            raise InvalidValueError("wheel", self.wheel, "one of 1, 2, 3, 4")
        if not (PULSE_MIN_US <= self.pulse_us <= PULSE_MAX_US):
            raise InvalidValueError(
                "pulse_us", self.pulse_us, f"{PULSE_MIN_US:g} <= pulse_us <= {PULSE_MAX_US:g}"
            )
        if self.direction not in DIRECTIONS:
            raise InvalidValueError("direction", self.direction, "one of " + ", ".join(DIRECTIONS))
        if not (math.isfinite(self.time_s) and self.time_s > 0.0):
            raise InvalidValueError("time_s", self.time_s, "a time > 0 s")
        if self.direction == "still":
            if self.angle_deg != 0.0:
                raise InvalidValueError("angle_deg", self.angle_deg, "0 for direction 'still'")
        elif not (math.isfinite(self.angle_deg) and 0.0 < self.angle_deg <= 3600.0):
            raise InvalidValueError("angle_deg", self.angle_deg, "0 < angle_deg <= 3600")

    @property
    def wheel_speed_rad_s(self) -> float:
        """Signed kinematic wheel speed in rad/s (0 for "still")."""
        sign = {"forward": 1.0, "backward": -1.0, "still": 0.0}[self.direction]
        return sign * math.radians(self.angle_deg) / self.time_s


@dataclass(frozen=True)
class Residual:
    """Fit residual of one moving measurement.

    Attributes:
        measurement: the measurement.
        branch: "above_stop" or "below_stop".
        fitted_rad_s: wheel speed of the fitted calibration at the measurement's pulse, rad/s.
        residual_rad_s: measured minus fitted wheel speed, rad/s.
    """

    measurement: Measurement
    branch: str
    fitted_rad_s: float
    residual_rad_s: float


@dataclass(frozen=True)
class CalibrationFit:
    """Result of ``fit_calibration``: the calibration and its residuals.

    Attributes:
        calibration: the fitted calibration.
        residuals: one per moving measurement, in input order.
    """

    calibration: Calibration
    residuals: tuple[Residual, ...]

    def rms_rad_s(self) -> dict[tuple[int, str], float]:
        """RMS residual (rad/s) per (wheel, branch)."""
        out: dict[tuple[int, str], float] = {}
        for wheel in WHEELS:
            for branch in ("above_stop", "below_stop"):
                r = [
                    x.residual_rad_s
                    for x in self.residuals
                    if x.measurement.wheel == wheel and x.branch == branch
                ]
                if r:
                    out[(wheel, branch)] = float(np.sqrt(np.mean(np.square(r))))
        return out

    def report(self) -> str:
        """A table of stop pulses, top speeds and RMS residuals per servo and side."""
        rms = self.rms_rad_s()
        lines = [
            "wheel  stop_us  side        dead_us  max_off_us  max_rad_s  n   rms_rad_s  rms_%max"
            "  med_abs_rad_s",
        ]
        for servo in self.calibration.servos:
            for branch in ("above_stop", "below_stop"):
                curve = servo.curve(branch)
                n = sum(
                    1
                    for x in self.residuals
                    if x.measurement.wheel == servo.wheel and x.branch == branch
                )
                r = rms.get((servo.wheel, branch), float("nan"))
                res = [
                    abs(x.residual_rad_s)
                    for x in self.residuals
                    if x.measurement.wheel == servo.wheel and x.branch == branch
                ]
                med = float(np.median(res)) if res else float("nan")
                lines.append(
                    f"{servo.wheel:5d}  {servo.stop_pulse_us:7.1f}  {branch:10s}  "
                    f"{curve.deadband_us:7.1f}  {curve.max_offset_us:10.1f}  "
                    f"{curve.max_speed_rad_s:9.3f}  {n:2d}  {r:9.4f}  "
                    f"{100.0 * r / curve.max_speed_rad_s:8.2f}  {med:13.4f}"
                )
        return "\n".join(lines)


# --------------------------------------------------------------------------- CSV


def read_measurements_csv(path: str | Path) -> list[Measurement]:
    """Read measurements from a CSV with the header ``wheel,pulse_us,direction,angle_deg,time_s``.

    Lines starting with ``#`` are comments. Raises InvalidValueError naming file, line and column.
    """
    p = Path(path)
    text = read_text(
        p, f"a UTF-8 CSV with the header {','.join(CSV_COLUMNS)}", kind="measurements file"
    )
    rows = [
        (i, line)
        for i, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows:
        raise InvalidValueError("measurements file", str(p), "a CSV header and at least one row")
    reader = csv.reader([line for _, line in rows])
    header = [h.strip() for h in next(reader)]
    if tuple(header) != CSV_COLUMNS:
        raise InvalidValueError("header", ",".join(header), ",".join(CSV_COLUMNS), source=str(p))
    out = []
    for (lineno, _), cells in zip(rows[1:], reader, strict=True):
        where = f"{p}:{lineno}"
        if len(cells) != len(CSV_COLUMNS):
            raise InvalidValueError("row", ",".join(cells), f"{len(CSV_COLUMNS)} columns", where)
        values = dict(zip(CSV_COLUMNS, (c.strip() for c in cells), strict=True))
        try:
            wheel = int(values["wheel"])
        except ValueError:
            raise InvalidValueError("wheel", values["wheel"], "one of 1, 2, 3, 4", where) from None
        nums = {}
        for key in ("pulse_us", "angle_deg", "time_s"):
            try:
                nums[key] = float(values[key])
            except ValueError:
                raise InvalidValueError(key, values[key], "a number", where) from None
        try:
            out.append(
                Measurement(
                    wheel, nums["pulse_us"], values["direction"], nums["angle_deg"], nums["time_s"]
                )
            )
        except InvalidValueError as exc:
            raise InvalidValueError(exc.field, exc.value, exc.accepted, where) from None
    return out


def write_measurements_csv(measurements: Iterable[Measurement], path: str | Path) -> None:
    """Write measurements in the CSV format ``read_measurements_csv`` reads."""
    with atomic_path(path) as tmp, tmp.open("w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(CSV_COLUMNS)
        for m in measurements:
            writer.writerow(
                [m.wheel, f"{m.pulse_us:g}", m.direction, f"{m.angle_deg:g}", f"{m.time_s:.4f}"]
            )


# --------------------------------------------------------------------------- fitting


def isotonic_increasing(y: FloatArray, weights: FloatArray) -> FloatArray:
    """Weighted least-squares non-decreasing fit of ``y`` (pool adjacent violators)."""
    blocks: list[list[float]] = []  # [mean, weight, count]
    for v, w in zip(y, weights, strict=True):
        blocks.append([float(v), float(w), 1.0])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            m2, w2, n2 = blocks.pop()
            m1, w1, n1 = blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2, n1 + n2])
    return np.concatenate([np.full(int(n), m) for m, _, n in blocks])


def _servo_sign(m: Measurement, mounting_sign: int) -> float:
    """Sign of the servo's own rotation (+ = the way a pulse above stop turns it)."""
    return mounting_sign * (1.0 if m.direction == "forward" else -1.0)


def rate_from_timings(angles_rad: FloatArray, times_s: FloatArray) -> float:
    """Speed (rad/s) of rotations of ``angles_rad`` timed as ``times_s``, robust to a bad keystroke.

    Keystroke errors add to the time, whatever the angle, so the model is ``t = angle / v + e`` and
    ``1/v`` is the least-squares slope through the origin, ``sum(angle t) / sum(angle^2)``; this
    weights long rotations most, as it should. Timings further than 4 robust standard deviations
    (1.4826 MAD, at least 0.05 s) from the line are dropped once and the slope is refitted.
    """
    a = np.asarray(angles_rad, dtype=float)
    t = np.asarray(times_s, dtype=float)
    u = float(np.dot(a, t) / np.dot(a, a))
    r = t - a * u
    scale = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 0.05)
    keep = np.abs(r) <= 4.0 * scale
    if keep.sum() >= 1 and not keep.all():
        u = float(np.dot(a[keep], t[keep]) / np.dot(a[keep], a[keep]))
    return 1.0 / u


def _pulse_speeds(rows: Sequence[Measurement]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Distinct pulse widths (us), the speed magnitude at each (rad/s) and the number of timings."""
    pulses = np.array([m.pulse_us for m in rows])
    angles = np.radians([m.angle_deg for m in rows])
    times = np.array([m.time_s for m in rows])
    uniq = np.unique(pulses)
    speed = np.array([rate_from_timings(angles[pulses == p], times[pulses == p]) for p in uniq])
    count = np.array([np.sum(pulses == p) for p in uniq], dtype=float)
    return uniq, speed, count


def estimate_stop_pulse(
    measurements: Sequence[Measurement], mounting_sign: int
) -> tuple[float, float]:
    """Stop pulse (us) and dead-band half width (us) of one servo from its measurements.

    "still" rows, if any, decide: centre and half width of their pulse range. Otherwise each side's
    two or three slowest pulse widths give a straight line of servo speed against pulse, and the
    stop is the midpoint of the two zero crossings (half their distance is the dead band).
    """
    still = [m.pulse_us for m in measurements if m.direction == "still"]
    if still:
        return 0.5 * (min(still) + max(still)), 0.5 * (max(still) - min(still))
    crossings = []
    for side in (1.0, -1.0):
        rows = [
            m
            for m in measurements
            if m.direction != "still" and _servo_sign(m, mounting_sign) == side
        ]
        uniq, med, _ = _pulse_speeds(rows) if rows else (np.zeros(0),) * 3
        if uniq.size < 2:
            raise InvalidValueError(
                f"measurements of wheel {measurements[0].wheel}",
                f"{uniq.size} distinct pulse widths turning the servo {'+-'[side < 0]}",
                "'still' rows, or at least 2 distinct pulse widths in each direction",
            )
        order = np.argsort(med)[:3]
        slope, intercept = np.polyfit(uniq[order], med[order], 1)
        if slope * side <= 0.0:
            # Slowest speeds not ordered with the pulse: fall back to the slowest pulse itself.
            crossings.append(float(uniq[order[0]]))
        else:
            crossings.append(float(-intercept / slope))
    up, down = crossings
    if down <= up:
        return 0.5 * (up + down), 0.5 * (up - down)
    return 0.5 * (up + down), 0.0


def _fit_branch(
    rows: Sequence[Measurement], side: float, stop_pulse_us: float, deadband_us: float
) -> SpeedCurve:
    pulses, speed, count = _pulse_speeds(rows)
    offsets = side * (pulses - stop_pulse_us)
    order = np.argsort(offsets)
    uniq, speed, count = offsets[order], speed[order], count[order]
    iso = np.maximum(isotonic_increasing(speed, count), 0.0)
    knots_x = [0.0]
    knots_y = [0.0]
    if deadband_us > 0.0 and deadband_us < uniq[0]:
        knots_x.append(deadband_us)
        knots_y.append(0.0)
    for x, y in zip(uniq, iso, strict=True):
        knots_x.append(float(x))
        knots_y.append(float(y))
    return SpeedCurve(tuple(knots_x), tuple(knots_y))


def fit_calibration(
    measurements: Sequence[Measurement],
    *,
    mounting_signs: Mapping[int, int] = DEFAULT_MOUNTING_SIGNS,
    source: str = "",
) -> CalibrationFit:
    """Fit stop pulses and monotone speed curves of all four servos to ``measurements``.

    Args:
        measurements: rows for each of the wheels 1..4 (see ``Measurement``).
        mounting_signs: wheel -> +1 or -1 (default: right side, wheels 2 and 4, mirrored).
        source: text stored in the calibration's ``source``.

    Raises:
        InvalidValueError: a wheel has no measurements, a side has none, or a row turns the wheel
            the way the fitted stop pulse says it cannot (the row is named).
    """
    servos = []
    for wheel in WHEELS:
        rows = [m for m in measurements if m.wheel == wheel]
        if not rows:
            raise InvalidValueError(
                "measurements", f"none for wheel {wheel}", "rows for each of the wheels 1, 2, 3, 4"
            )
        sign = mounting_signs[wheel]
        stop, deadband = estimate_stop_pulse(rows, sign)
        curves = {}
        for branch, side in (("above_stop", 1.0), ("below_stop", -1.0)):
            moving = [m for m in rows if m.direction != "still" and _servo_sign(m, sign) == side]
            if not moving:
                raise InvalidValueError(
                    f"measurements of wheel {wheel}",
                    f"none {branch.replace('_', ' ')}",
                    "timed rotations on both sides of the stop pulse",
                )
            offsets = np.array([side * (m.pulse_us - stop) for m in moving])
            bad = np.flatnonzero(offsets <= 0.0)
            if bad.size:
                m = moving[int(bad[0])]
                raise InvalidValueError(
                    f"measurement (wheel {wheel}, pulse_us {m.pulse_us:g})",
                    m.direction,
                    f"a direction consistent with the stop pulse {stop:.1f} us and mounting sign "
                    f"{sign:+d} (a pulse {'above' if side < 0 else 'below'} the stop turns the "
                    f"wheel {'forward' if (side < 0) != (sign < 0) else 'backward'})",
                )
            curves[branch] = _fit_branch(moving, side, stop, deadband)
        servos.append(
            ServoCalibration(wheel, stop, sign, curves["above_stop"], curves["below_stop"])
        )
    calibration = Calibration(servos=tuple(servos), source=source)  # type: ignore[arg-type]
    residuals = []
    for m in measurements:
        if m.direction == "still":
            continue
        servo = calibration.servo(m.wheel)
        fitted = float(servo.wheel_speed(m.pulse_us))
        branch = "above_stop" if m.pulse_us > servo.stop_pulse_us else "below_stop"
        residuals.append(Residual(m, branch, fitted, m.wheel_speed_rad_s - fitted))
    return CalibrationFit(calibration, tuple(residuals))
