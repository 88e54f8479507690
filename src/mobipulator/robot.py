"""The robot's dimensions and wheel layout (KINEMATICS.md §1).

The default is the seed paper's build: an "I"-shaped chassis about 4 x 6 inch carrying four Futaba
S3004 servos with 1 inch wheels. We read the 6 inch dimension as the overall length and place the
axles 12 cm apart (a = 6 cm, leaving ~1.6 cm of chassis beyond each axle for the servo bodies); the
4 inch width gives a 9 cm track (b = 4.5 cm) between wheel mid-planes once the 8 mm wheel rims are
counted. A 1 inch wheel has radius c = 0.0127 m. The S3004 datasheet gives 0.23 s per 60 degrees at
4.8 V, i.e. 4.55 rad/s for a servo modified for continuous rotation on the Uno's 5 V supply;
``max_wheel_speed`` is 4.5 rad/s so that every plan stays inside the nominal calibration
(mobipulator.hardware.calibration.nominal_calibration).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.se2 import FloatArray

WHEELS = (1, 2, 3, 4)
WHEEL_NAMES = {
    1: "front-left hand",
    2: "front-right hand",
    3: "rear-left foot",
    4: "rear-right foot",
}


#: Accepted range (low, high) of each dimension, in its unit: wide enough for any tabletop robot
#: and for the reference values of KINEMATICS.md section 9 (a = 2, b = 1, c = 0.5), narrow
#: enough that a typo (1e308, 5e-324) is refused rather than overflowing the planner.
RANGES: dict[str, tuple[float, float, str]] = {
    "half_length": (1e-4, 10.0, "m"),
    "half_width": (1e-4, 10.0, "m"),
    "wheel_radius": (1e-4, 10.0, "m"),
    "wheel_width": (1e-4, 10.0, "m"),
    "max_wheel_speed": (1e-3, 1e4, "rad/s"),
}


def range_text(low: float, high: float, unit: str) -> str:
    """ "a finite number > 0 in [low, high] unit", the accepted text of a ranged quantity."""
    return f"a finite number > 0 in [{low:g}, {high:g}] {unit}"


@dataclass(frozen=True)
class Robot:
    """Dimensions of the robot, in metres and rad/s.

    Attributes:
        half_length: a, half the wheelbase: axles at x = +a (hands) and x = -a (feet) [m].
        half_width: b, half the track: wheels at y = +b (left) and y = -b (right) [m].
        wheel_radius: c [m].
        wheel_width: width of a wheel's contact patch across the rolling direction [m]; the
            hand/foot/desk clearances keep half of it away from edges.
        max_wheel_speed: largest wheel speed the servos reach [rad/s].
    """

    half_length: float = 0.06
    half_width: float = 0.045
    wheel_radius: float = 0.0127
    wheel_width: float = 0.008
    max_wheel_speed: float = 4.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            low, high, unit = RANGES[f.name]
            if not is_finite_number(value) or not low <= value <= high:
                raise InvalidValueError(f"robot.{f.name}", value, range_text(low, high, unit))
            object.__setattr__(self, f.name, float(value))

    @property
    def a(self) -> float:
        return self.half_length

    @property
    def b(self) -> float:
        return self.half_width

    @property
    def c(self) -> float:
        return self.wheel_radius

    def wheel_positions(self) -> FloatArray:
        """Wheel contact points in the robot frame, shape (4, 2), rows wheels 1..4."""
        a, b = self.half_length, self.half_width
        return np.array([[a, b], [a, -b], [-a, b], [-a, -b]], dtype=float)

    def footprint(self) -> FloatArray:
        """Corners (4, 2) of the rectangle that bounds chassis and wheels, robot frame, CCW.

        The wheels stick out by their radius beyond the axles and by half their width beyond the
        track; that rectangle is what must stay clear of obstacles.
        """
        hx = self.half_length + self.wheel_radius
        hy = self.half_width + 0.5 * self.wheel_width
        return np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]], dtype=float)

    def to_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str | None = None) -> Robot:
        """A robot from a mapping of its fields; unknown keys and bad values are refused."""
        if not isinstance(data, dict):
            raise InvalidValueError("robot", data, "a mapping of robot dimensions", source)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InvalidValueError(
                f"robot.{unknown[0]}", data[unknown[0]], f"one of {sorted(known)}", source
            )
        try:
            return cls(**data)
        except InvalidValueError as exc:
            raise InvalidValueError(exc.field, exc.value, exc.accepted, source) from None


DEFAULT_ROBOT = Robot()
