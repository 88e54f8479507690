"""Servo calibration: stop pulse, speed curves and mounting of the four continuous-rotation servos.

The seed paper (Section V) drove four Futaba S3004 servos modified for continuous rotation. With
the feedback potentiometer replaced by two equal resistors, a servo turns at a speed that depends on
how far its pulse width is from its own *stop pulse*; each servo's stop pulse and speed curve
differ, which made calibration the paper's hardest practical problem. This module holds the result.

Model, per servo (wheels 1..4, numbered as in KINEMATICS.md):

- ``stop_pulse_us``: the pulse width at which the servo stands still, in microseconds (may be
  fractional; the centre of the measured dead band).
- two monotone speed curves, one per side of the stop pulse: ``above_stop`` maps the offset
  ``d = pulse_us - stop_pulse_us > 0`` and ``below_stop`` maps ``d = stop_pulse_us - pulse_us > 0``
  to the *magnitude* of the servo's shaft speed in rad/s. Each curve is a monotone cubic (PCHIP,
  Fritsch-Carlson) through knots ``(offset_us, speed_rad_s)`` that start at ``(0, 0)``; a dead band
  is a run of knots at speed 0. Beyond its last knot a curve is not extrapolated: the last knot is
  the fastest *measured* speed and the widest measured offset.
- ``mounting_sign``: +1 if a pulse above the stop pulse turns the wheel forward (w > 0 in the
  kinematic convention: the wheel centre moves along +r1 relative to the surface), -1 if the servo
  is mounted mirrored. The right-side servos (wheels 2 and 4) are mirrored by default.

So the kinematic wheel speed is ``w = mounting_sign * s`` with the servo speed
``s = +above_stop(pulse - stop)`` above the stop pulse, ``s = -below_stop(stop - pulse)`` below.

The file format (TOML) is documented in docs/calibration.md.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobipulator.atomic import atomic_write_text
from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.hardware import protocol
from mobipulator.inputs import load_toml
from mobipulator.robot import WHEELS
from mobipulator.se2 import FloatArray

FORMAT_NAME = "mobipulator-servo-calibration"
FORMAT_VERSION = 1

# Left side (wheels 1, 3) direct, right side (2, 4) mirrored: the servos face outwards both sides.
DEFAULT_MOUNTING_SIGNS: Mapping[int, int] = {1: 1, 2: -1, 3: 1, 4: -1}

# Pulse widths a hobby servo (and the firmware) accepts, from the protocol's one definition;
# calibrations outside them are refused.
PULSE_MIN_US = float(protocol.PULSE_MIN_US)
PULSE_MAX_US = float(protocol.PULSE_MAX_US)

BRANCHES = ("above_stop", "below_stop")

IntArray = NDArray[np.int64]


# --------------------------------------------------------------------------- monotone cubic (PCHIP)


def pchip_slopes(x: FloatArray, y: FloatArray) -> FloatArray:
    """Knot derivatives of the shape-preserving piecewise cubic (Fritsch & Carlson 1980).

    Interior slopes are the weighted harmonic mean of the neighbouring secants (zero where the data
    has a flat piece or an extremum); end slopes use the non-centred three-point formula, clipped so
    that the interpolant stays monotone (the rule of Moler, *Numerical Computing with MATLAB*, 3.6,
    which SciPy's ``PchipInterpolator`` also follows).
    """
    n = x.size
    h = np.diff(x)
    delta = np.diff(y) / h
    d = np.zeros(n)
    if n == 2:
        d[:] = delta[0]
        return d
    for k in range(1, n - 1):
        if delta[k - 1] * delta[k] > 0.0:
            w1 = 2.0 * h[k] + h[k - 1]
            w2 = h[k] + 2.0 * h[k - 1]
            # (w1 + w2) / (w1/delta0 + w2/delta1), written without dividing by a tiny secant.
            d[k] = (w1 + w2) * delta[k - 1] * delta[k] / (w1 * delta[k] + w2 * delta[k - 1])
    d[0] = _end_slope(h[0], h[1], delta[0], delta[1])
    d[-1] = _end_slope(h[-1], h[-2], delta[-1], delta[-2])
    return d


def _end_slope(h0: float, h1: float, m0: float, m1: float) -> float:
    d = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    if np.sign(d) != np.sign(m0):
        return 0.0
    if np.sign(m0) != np.sign(m1) and abs(d) > abs(3.0 * m0):
        return 3.0 * m0
    return float(d)


def pchip_eval(x: FloatArray, y: FloatArray, slopes: FloatArray, xq: FloatArray) -> FloatArray:
    """Evaluate the cubic Hermite interpolant at ``xq``; constant outside ``[x[0], x[-1]]``."""
    xq = np.clip(xq, x[0], x[-1])
    k = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, x.size - 2)
    h = x[k + 1] - x[k]
    t = (xq - x[k]) / h
    t2 = t * t
    t3 = t2 * t
    h00 = 2.0 * t3 - 3.0 * t2 + 1.0
    h10 = t3 - 2.0 * t2 + t
    h01 = -2.0 * t3 + 3.0 * t2
    h11 = t3 - t2
    out: FloatArray = h00 * y[k] + h10 * h * slopes[k] + h01 * y[k + 1] + h11 * h * slopes[k + 1]
    return out


@dataclass(frozen=True)
class SpeedCurve:
    """Servo shaft speed magnitude (rad/s), a monotone function of the pulse offset from stop (us).

    Attributes:
        offset_us: knot offsets from the stop pulse in microseconds; strictly increasing, first 0.
        speed_rad_s: speed magnitude at each knot in rad/s; non-decreasing, first 0, last > 0.
    """

    offset_us: tuple[float, ...]
    speed_rad_s: tuple[float, ...]

    def __post_init__(self) -> None:
        _check_curve(self.offset_us, self.speed_rad_s, "curve")

    @property
    def max_offset_us(self) -> float:
        """The widest measured offset from the stop pulse, in us."""
        return self.offset_us[-1]

    @property
    def max_speed_rad_s(self) -> float:
        """The fastest measured speed on this side of the stop pulse, in rad/s."""
        return self.speed_rad_s[-1]

    @property
    def deadband_us(self) -> float:
        """The largest offset (us) at which the curve still gives speed 0."""
        ys = self.speed_rad_s
        last_zero = max(i for i, v in enumerate(ys) if v == 0.0)
        return self.offset_us[last_zero]

    @functools.cached_property
    def _arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        # Cached in the instance __dict__ (allowed on a frozen dataclass); not a field.
        x = np.asarray(self.offset_us, dtype=float)
        y = np.asarray(self.speed_rad_s, dtype=float)
        return x, y, pchip_slopes(x, y)

    def speed(self, offset_us: ArrayLike) -> FloatArray:
        """Speed magnitude (rad/s) at offsets ``offset_us`` >= 0 (constant past the last knot)."""
        x, y, m = self._arrays
        return pchip_eval(x, y, m, np.maximum(np.asarray(offset_us, dtype=float), 0.0))

    def offset_for_speed(self, speed_rad_s: ArrayLike) -> FloatArray:
        """The smallest offset (us) at which the curve reaches ``speed_rad_s``.

        Speeds <= 0 give offset 0 (the stop pulse, not the edge of the dead band); speeds above the
        fastest measured speed give the widest measured offset (callers check saturation first).
        """
        x, y, m = self._arrays
        v = np.clip(np.asarray(speed_rad_s, dtype=float), 0.0, y[-1])
        # Segment whose end first reaches v; the cubic is monotone inside it: bisection converges.
        k = np.clip(np.searchsorted(y, v, side="left") - 1, 0, x.size - 2)
        lo = x[k].copy()
        hi = x[k + 1].copy()
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            below = pchip_eval(x, y, m, mid) < v
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        out: FloatArray = np.where(v <= 0.0, 0.0, hi)
        return out


@dataclass(frozen=True)
class ServoCalibration:
    """Calibration of one servo.

    Attributes:
        wheel: wheel number 1..4 (KINEMATICS.md numbering).
        stop_pulse_us: pulse width in us at which the servo stands still.
        mounting_sign: +1 if a pulse above the stop turns the wheel forward (w > 0), -1 if mirrored.
        above_stop: speed curve for pulses above the stop pulse.
        below_stop: speed curve for pulses below the stop pulse.
    """

    wheel: int
    stop_pulse_us: float
    mounting_sign: int
    above_stop: SpeedCurve
    below_stop: SpeedCurve

    def __post_init__(self) -> None:
        where = f"wheel.{self.wheel}"
        if self.wheel not in WHEELS:
            raise InvalidValueError("wheel", self.wheel, "one of 1, 2, 3, 4")
        if self.mounting_sign not in (1, -1):
            raise InvalidValueError(f"{where}.mounting_sign", self.mounting_sign, "1 or -1")
        lo = self.stop_pulse_us - self.below_stop.max_offset_us
        hi = self.stop_pulse_us + self.above_stop.max_offset_us
        if not (PULSE_MIN_US <= lo and hi <= PULSE_MAX_US):
            raise InvalidValueError(
                f"{where}.stop_pulse_us",
                self.stop_pulse_us,
                f"a stop pulse whose calibrated range [{lo:g}, {hi:g}] us lies within "
                f"[{PULSE_MIN_US:g}, {PULSE_MAX_US:g}] us",
            )

    @property
    def pulse_range_us(self) -> tuple[int, int]:
        """The widest integer pulse widths (us) inside the measured range: (lowest, highest)."""
        lo = math.ceil(self.stop_pulse_us - self.below_stop.max_offset_us - 1e-9)
        hi = math.floor(self.stop_pulse_us + self.above_stop.max_offset_us + 1e-9)
        return lo, hi

    def curve(self, branch: str) -> SpeedCurve:
        """The curve of ``branch`` ("above_stop" or "below_stop")."""
        if branch == "above_stop":
            return self.above_stop
        if branch == "below_stop":
            return self.below_stop
        raise InvalidValueError("branch", branch, "'above_stop' or 'below_stop'")

    def max_wheel_speed_rad_s(self, forward: bool) -> float:
        """The fastest measured wheel speed magnitude (rad/s) forward (w > 0) or backward."""
        servo_positive = (self.mounting_sign > 0) == forward
        return (self.above_stop if servo_positive else self.below_stop).max_speed_rad_s

    def wheel_speed(self, pulse_us: ArrayLike) -> FloatArray:
        """Kinematic wheel speed (rad/s) produced by pulse widths ``pulse_us``."""
        p = np.asarray(pulse_us, dtype=float)
        d = p - self.stop_pulse_us
        s = np.where(d >= 0.0, self.above_stop.speed(d), -self.below_stop.speed(-d))
        out: FloatArray = self.mounting_sign * s
        return out

    def pulse_for_speed(self, wheel_speed_rad_s: ArrayLike) -> FloatArray:
        """Continuous pulse width (us) giving wheel speed ``wheel_speed_rad_s`` (clamped)."""
        w = np.asarray(wheel_speed_rad_s, dtype=float)
        s = self.mounting_sign * w
        up = self.stop_pulse_us + self.above_stop.offset_for_speed(s)
        down = self.stop_pulse_us - self.below_stop.offset_for_speed(-s)
        out: FloatArray = np.where(s > 0.0, up, np.where(s < 0.0, down, self.stop_pulse_us))
        return out

    def integer_pulse_for_speed(self, wheel_speed_rad_s: ArrayLike) -> IntArray:
        """Integer pulse width (us) whose speed is nearest to ``wheel_speed_rad_s``, in range.

        The curve is monotone, so the best integer is one of the two around the continuous inverse.
        A zero speed gives the integer nearest the stop pulse.
        """
        w = np.asarray(wheel_speed_rad_s, dtype=float)
        lo, hi = self.pulse_range_us
        p = self.pulse_for_speed(w)
        a = np.clip(np.floor(p), lo, hi)
        b = np.clip(np.ceil(p), lo, hi)
        err_a = np.abs(self.wheel_speed(a) - w)
        err_b = np.abs(self.wheel_speed(b) - w)
        # Among equal errors (dead band, flat pieces) prefer the pulse nearer the stop pulse.
        near_a = np.abs(a - self.stop_pulse_us) <= np.abs(b - self.stop_pulse_us)
        choose_a = (err_a < err_b) | ((err_a == err_b) & near_a)
        return np.where(choose_a, a, b).astype(np.int64)


@dataclass(frozen=True)
class Calibration:
    """The four servo calibrations, wheels 1..4 in order, and where they came from.

    Attributes:
        servos: calibrations of wheels 1, 2, 3, 4 (in that order).
        source: free text: how this calibration was obtained.
    """

    servos: tuple[ServoCalibration, ServoCalibration, ServoCalibration, ServoCalibration]
    source: str = ""

    def __post_init__(self) -> None:
        wheels = tuple(s.wheel for s in self.servos)
        if wheels != WHEELS:
            raise InvalidValueError("wheel", wheels, "servos for wheels (1, 2, 3, 4) in order")

    def servo(self, wheel: int) -> ServoCalibration:
        """The calibration of wheel ``wheel`` (1..4)."""
        if wheel not in WHEELS:
            raise InvalidValueError("wheel", wheel, "one of 1, 2, 3, 4")
        return self.servos[wheel - 1]

    @property
    def stop_pulses_us(self) -> IntArray:
        """Integer stop pulses (us) of wheels 1..4, shape (4,): what 'stop' sends."""
        return np.array([round(s.stop_pulse_us) for s in self.servos], dtype=np.int64)

    def max_wheel_speeds_rad_s(self) -> FloatArray:
        """Fastest measured wheel speeds (rad/s), shape (2, 4): row 0 forward, row 1 backward."""
        return np.array(
            [[s.max_wheel_speed_rad_s(forward) for s in self.servos] for forward in (True, False)]
        )


# --------------------------------------------------------------------------- conversions


def _as_wheel_array(values: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise InvalidValueError(name, values, "an array of shape (4,) or (N, 4)")
    if not np.all(np.isfinite(arr)):
        raise InvalidValueError(name, values, "finite numbers")
    return arr


def saturated_wheels(calibration: Calibration, wheel_speeds_rad_s: ArrayLike) -> NDArray[np.bool_]:
    """True where a commanded wheel speed (rad/s) exceeds the fastest measured speed that way.

    Shape as ``wheel_speeds_rad_s``: (4,) or (N, 4).
    """
    w = _as_wheel_array(wheel_speeds_rad_s, "wheel_speeds")
    vmax = calibration.max_wheel_speeds_rad_s()
    limit = np.where(w >= 0.0, vmax[0], vmax[1])
    out: NDArray[np.bool_] = np.abs(w) > limit * (1.0 + 1e-9)
    return out


def wheel_speeds_to_pulses(
    calibration: Calibration, wheel_speeds_rad_s: ArrayLike, *, clamp: bool = False
) -> IntArray:
    """Integer pulse widths (us) that give wheel speeds ``wheel_speeds_rad_s`` (rad/s, w1..w4).

    Each speed goes through its servo's mounting sign and the inverse of the speed curve on the
    matching side of the stop pulse; the pulse is the integer whose calibrated speed is nearest.

    Args:
        calibration: the four servo calibrations.
        wheel_speeds_rad_s: shape (4,) or (N, 4), kinematic convention (KINEMATICS.md §1).
        clamp: if False (default) a speed faster than the fastest measured one raises; if True it
            is clamped to the end of the measured range (use ``saturated_wheels`` to know where).

    Returns:
        int64 array with the shape of ``wheel_speeds_rad_s``.

    Raises:
        InvalidValueError: a speed exceeds the calibrated range and ``clamp`` is False.
    """
    w = _as_wheel_array(wheel_speeds_rad_s, "wheel_speeds")
    if not clamp:
        sat = saturated_wheels(calibration, w)
        if np.any(sat):
            idx = tuple(int(i) for i in np.argwhere(sat)[0])
            wheel = idx[-1] + 1
            value = float(w[idx])
            vmax = calibration.servo(wheel).max_wheel_speed_rad_s(forward=value >= 0.0)
            where = "" if w.ndim == 1 else f"[{idx[0]}]"
            raise InvalidValueError(
                f"wheel_speeds{where}[{wheel - 1}] (wheel {wheel})",
                value,
                f"|speed| <= {vmax:.4g} rad/s, the fastest calibrated "
                f"{'forward' if value >= 0 else 'backward'} speed of wheel {wheel}",
            )
    out = np.empty(w.shape, dtype=np.int64)
    for i, servo in enumerate(calibration.servos):
        out[..., i] = servo.integer_pulse_for_speed(w[..., i])
    return out


def pulses_to_wheel_speeds(calibration: Calibration, pulse_us: ArrayLike) -> FloatArray:
    """Wheel speeds (rad/s, kinematic convention) from pulse widths (us), shape (4,) or (N, 4)."""
    p = _as_wheel_array(pulse_us, "pulse_us")
    out = np.empty(p.shape)
    for i, servo in enumerate(calibration.servos):
        out[..., i] = servo.wheel_speed(p[..., i])
    return out


# --------------------------------------------------------------------------- nominal calibration

# Futaba S3004 datasheet: operating speed 0.23 s/60 deg at 4.8 V (0.19 s/60 deg at 6.0 V), no load.
# At the Uno's 5 V the modified servo's top speed is taken as the 4.8 V figure: pi/3 / 0.23 s.
NOMINAL_MAX_SPEED_RAD_S = (math.pi / 3.0) / 0.23
# Shape of the curve: a modified analog servo's drive is proportional to the pulse error inside its
# proportional band and saturates beyond it; +-200 us to full speed and a +-5 us dead band are the
# usual figures for converted standard servos (e.g. Parallax's continuous-rotation servo, which is a
# converted Futaba S148: full speed at 1.3/1.7 ms). The curve is linear from the dead band to
# 150 us, then bends into saturation. It is a stand-in until a measured calibration is given.
NOMINAL_OFFSETS_US = (0.0, 5.0, 50.0, 100.0, 150.0, 200.0)
NOMINAL_SPEED_FRACTIONS = (0.0, 0.0, 0.279, 0.590, 0.9, 1.0)
NOMINAL_STOP_PULSE_US = 1500.0


def nominal_calibration() -> Calibration:
    """The calibration used when none is given: four identical nominal modified Futaba S3004 servos.

    Stop pulse 1500 us, dead band +-5 us, top speed 4.55 rad/s at +-200 us (see the constants above
    and docs/calibration.md for where the numbers come from); right side mirrored.
    """
    curve = SpeedCurve(
        offset_us=NOMINAL_OFFSETS_US,
        speed_rad_s=tuple(f * NOMINAL_MAX_SPEED_RAD_S for f in NOMINAL_SPEED_FRACTIONS),
    )
    servos = tuple(
        ServoCalibration(
            wheel=wheel,
            stop_pulse_us=NOMINAL_STOP_PULSE_US,
            mounting_sign=DEFAULT_MOUNTING_SIGNS[wheel],
            above_stop=curve,
            below_stop=curve,
        )
        for wheel in WHEELS
    )
    return Calibration(
        servos=servos,  # type: ignore[arg-type]
        source="nominal modified Futaba S3004 (datasheet speed at 4.8 V), not measured",
    )


# --------------------------------------------------------------------------- TOML


def _check_curve(offsets: Sequence[float], speeds: Sequence[float], where: str) -> None:
    if len(offsets) < 2 or len(offsets) != len(speeds):
        raise InvalidValueError(
            f"{where}.offset_us",
            list(offsets),
            f"at least 2 knots and as many as {where}.speed_rad_s ({len(speeds)})",
        )
    if not all(is_finite_number(v) for v in [*offsets, *speeds]):
        raise InvalidValueError(f"{where}", list(offsets), "finite numbers")
    if offsets[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(offsets)):
        raise InvalidValueError(
            f"{where}.offset_us", list(offsets), "strictly increasing offsets starting at 0"
        )
    if speeds[0] != 0.0 or any(b < a for a, b in itertools.pairwise(speeds)):
        raise InvalidValueError(
            f"{where}.speed_rad_s", list(speeds), "non-decreasing speeds starting at 0"
        )
    if speeds[-1] <= 0.0:
        raise InvalidValueError(f"{where}.speed_rad_s", list(speeds), "a last speed > 0")


def _toml_str(text: str) -> str:
    # JSON's escapes are a subset of TOML basic-string escapes; TOML also forbids a raw DEL.
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_float(value: float) -> str:
    if not math.isfinite(value):
        raise InvalidValueError("value", value, "a finite number")
    return repr(float(value))


def _toml_floats(values: Sequence[float]) -> str:
    return "[" + ", ".join(_toml_float(v) for v in values) + "]"


def calibration_to_toml(calibration: Calibration) -> str:
    """The calibration as TOML text (docs/calibration.md); floats round-trip exactly."""
    lines = [
        "# mobipulator servo calibration; format: docs/calibration.md",
        f"format = {_toml_str(FORMAT_NAME)}",
        f"version = {FORMAT_VERSION}",
        f"source = {_toml_str(calibration.source)}",
    ]
    for servo in calibration.servos:
        lines += [
            "",
            f"[wheel.{servo.wheel}]",
            f"stop_pulse_us = {_toml_float(servo.stop_pulse_us)}",
            f"mounting_sign = {servo.mounting_sign}",
        ]
        for branch in BRANCHES:
            curve = servo.curve(branch)
            lines += [
                f"[wheel.{servo.wheel}.{branch}]",
                f"offset_us = {_toml_floats(curve.offset_us)}",
                f"speed_rad_s = {_toml_floats(curve.speed_rad_s)}",
            ]
    return "\n".join(lines) + "\n"


def save_calibration(calibration: Calibration, path: str | Path) -> None:
    """Write ``calibration`` as TOML to ``path``, atomically (creating parent folders)."""
    atomic_write_text(path, calibration_to_toml(calibration))


def _number(table: Mapping[str, Any], key: str, where: str) -> float:
    if key not in table:
        raise InvalidValueError(f"{where}.{key}", None, "a number (the key is missing)")
    value = table[key]
    if not is_finite_number(value):
        raise InvalidValueError(f"{where}.{key}", value, "a finite number")
    return float(value)


def _numbers(table: Mapping[str, Any], key: str, where: str) -> tuple[float, ...]:
    if key not in table:
        raise InvalidValueError(f"{where}.{key}", None, "an array of numbers (the key is missing)")
    value = table[key]
    if not isinstance(value, list) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    ):
        raise InvalidValueError(f"{where}.{key}", value, "an array of numbers")
    return tuple(float(v) for v in value)


def _unknown_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        name = f"{where}.{extra[0]}" if where else extra[0]
        raise InvalidValueError(name, table[extra[0]], f"only the keys {sorted(allowed)}")


def calibration_from_dict(data: Mapping[str, Any], source: str | None = None) -> Calibration:
    """Build a calibration from the parsed TOML ``data``; ``source`` names the file in errors.

    Raises:
        InvalidValueError: a key is missing, unknown, or has a value outside what is accepted.
    """
    try:
        return _calibration_from_dict(data)
    except InvalidValueError as exc:
        if source is None or exc.source is not None:
            raise
        raise InvalidValueError(exc.field, exc.value, exc.accepted, source=source) from exc


def _calibration_from_dict(data: Mapping[str, Any]) -> Calibration:
    _unknown_keys(data, {"format", "version", "source", "wheel"}, "")
    if data.get("format") != FORMAT_NAME:
        raise InvalidValueError("format", data.get("format"), repr(FORMAT_NAME))
    # true == 1 in Python: insist on the TOML integer.
    if type(data.get("version")) is not int or data.get("version") != FORMAT_VERSION:
        raise InvalidValueError("version", data.get("version"), f"the integer {FORMAT_VERSION}")
    text = data.get("source", "")
    if not isinstance(text, str):
        raise InvalidValueError("source", text, "a string")
    wheels = data.get("wheel")
    if not isinstance(wheels, dict) or sorted(wheels) != ["1", "2", "3", "4"]:
        got = sorted(wheels) if isinstance(wheels, dict) else wheels
        raise InvalidValueError("wheel", got, "tables [wheel.1] .. [wheel.4], one per servo")
    servos = []
    for wheel in WHEELS:
        where = f"wheel.{wheel}"
        table = wheels[str(wheel)]
        _unknown_keys(table, {"stop_pulse_us", "mounting_sign", *BRANCHES}, where)
        stop = _number(table, "stop_pulse_us", where)
        sign = table.get("mounting_sign")
        if sign not in (1, -1) or isinstance(sign, bool):
            raise InvalidValueError(f"{where}.mounting_sign", sign, "1 or -1")
        curves = []
        for branch in BRANCHES:
            sub = table.get(branch)
            if not isinstance(sub, dict):
                raise InvalidValueError(
                    f"{where}.{branch}", sub, "a table with offset_us, speed_rad_s"
                )
            _unknown_keys(sub, {"offset_us", "speed_rad_s"}, f"{where}.{branch}")
            offsets = _numbers(sub, "offset_us", f"{where}.{branch}")
            speeds = _numbers(sub, "speed_rad_s", f"{where}.{branch}")
            _check_curve(offsets, speeds, f"{where}.{branch}")
            curves.append(SpeedCurve(offsets, speeds))
        servos.append(
            ServoCalibration(
                wheel=wheel,
                stop_pulse_us=stop,
                mounting_sign=int(sign),
                above_stop=curves[0],
                below_stop=curves[1],
            )
        )
    return Calibration(servos=tuple(servos), source=text)  # type: ignore[arg-type]


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration TOML file (docs/calibration.md).

    Raises:
        InvalidValueError: the file is not valid TOML or a value is outside what is accepted; the
            error names the file, the key, the value and what is accepted.
    """
    data = load_toml(
        path, "a UTF-8 TOML calibration (docs/calibration.md)", kind="calibration file"
    )
    return calibration_from_dict(data, source=str(path))
