"""Known servo models for the calibration tests: the truth that fitted curves must recover."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobipulator.hardware.calibration import Calibration
from mobipulator.hardware.calibration_fit import Measurement


@dataclass(frozen=True)
class TrueServo:
    """A servo whose speed (rad/s) is ``vmax * tanh((|d| - deadband) / k)`` past its dead band."""

    wheel: int
    stop_pulse_us: float
    deadband_us: float
    vmax_up: float
    k_up: float
    vmax_down: float
    k_down: float
    mounting_sign: int

    def servo_speed(self, pulse_us: float | np.ndarray) -> np.ndarray:
        d = np.asarray(pulse_us, dtype=float) - self.stop_pulse_us
        up = self.vmax_up * np.tanh(np.maximum(d - self.deadband_us, 0.0) / self.k_up)
        down = self.vmax_down * np.tanh(np.maximum(-d - self.deadband_us, 0.0) / self.k_down)
        return np.where(d >= 0, up, -down)

    def wheel_speed(self, pulse_us: float | np.ndarray) -> np.ndarray:
        return self.mounting_sign * self.servo_speed(pulse_us)

    def speed_magnitude(self, branch: str, offset_us: np.ndarray) -> np.ndarray:
        side = 1.0 if branch == "above_stop" else -1.0
        return np.abs(self.servo_speed(self.stop_pulse_us + side * offset_us))


TRUE_SERVOS = (
    TrueServo(1, 1487.3, 6.0, 4.6, 90.0, 4.3, 70.0, 1),
    TrueServo(2, 1512.8, 4.0, 4.1, 60.0, 4.4, 80.0, -1),
    TrueServo(3, 1500.4, 8.0, 4.8, 110.0, 4.5, 100.0, 1),
    TrueServo(4, 1494.6, 5.0, 4.2, 75.0, 4.0, 65.0, -1),
)

OFFSETS_US = (14, 20, 30, 45, 60, 80, 100, 130, 170, 220)
ANGLES_DEG = (30.0, 45.0, 60.0, 90.0, 180.0, 360.0)
# A person's keystroke lags the mark by ~0.2 s with a spread of a few hundredths of a second.
REACTION_MEAN_S = 0.2
REACTION_SD_S = 0.03

# Curves fitted to timings with that keystroke noise must match the true wheel speed over the whole
# calibrated pulse range to these tolerances (rad/s; top speeds are about 4.5 rad/s), and the stop
# pulse to STOP_TOL_US.
NOISY_MAX_ERR_RAD_S = 0.4
NOISY_RMS_ERR_RAD_S = 0.13
STOP_TOL_US = 1.0


def curve_errors(cal: Calibration, truth: tuple[TrueServo, ...]) -> list[tuple[float, float]]:
    """Largest and RMS error (rad/s) of each fitted wheel speed over the calibrated range."""
    out = []
    for s in truth:
        servo = cal.servo(s.wheel)
        lo, hi = servo.pulse_range_us
        p = np.linspace(lo, hi, 2001)
        e = servo.wheel_speed(p) - s.wheel_speed(p)
        out.append((float(np.max(np.abs(e))), float(np.sqrt(np.mean(e**2)))))
    return out


def synthetic_measurements(
    rng: np.random.Generator,
    *,
    with_still: bool = True,
    servos: tuple[TrueServo, ...] = TRUE_SERVOS,
) -> list[Measurement]:
    """Timed rotations of every servo at every offset and angle, both sides, keystroke noise."""
    out: list[Measurement] = []
    for s in servos:
        if with_still:
            lo = math.floor(s.stop_pulse_us - s.deadband_us) + 1
            hi = math.ceil(s.stop_pulse_us + s.deadband_us) - 1
            for p in (lo, round(s.stop_pulse_us), hi):
                out.append(Measurement(s.wheel, float(p), "still", 0.0, 5.0))
        for offset in OFFSETS_US:
            for side in (1, -1):
                pulse = round(s.stop_pulse_us + side * offset)
                w = float(s.wheel_speed(pulse))
                direction = "forward" if w > 0 else "backward"
                for angle in ANGLES_DEG:
                    true_t = math.radians(angle) / abs(w)
                    r0, r1 = rng.normal(REACTION_MEAN_S, REACTION_SD_S, size=2)
                    out.append(
                        Measurement(
                            s.wheel, float(pulse), direction, angle, max(true_t + r1 - r0, 0.01)
                        )
                    )
    return out
