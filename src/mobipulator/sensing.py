"""The scenario's ``[sensing]`` table: the overhead camera the closed loop sees the desk through.

It lives at the bottom of the layers, beside the scenario that carries it, so that the scenario
reader validates it where it enters and the simulated camera (``mobipulator.control``) only
reads it. Every field is SI (docs/scenario-format.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from mobipulator.errors import InvalidValueError, is_finite_number

#: The keys of ``[sensing]`` and what each accepts (the message of the error when it does not).
SENSING_RULES: dict[str, str] = {
    "rate_hz": "a finite number in (0, 1000] [Hz]",
    "latency_s": "a finite number in [0, 5] [s]",
    "position_noise_m": "a finite number in [0, 0.05] [m]",
    "angle_noise_rad": "a finite number in [0, 0.5] [rad]",
    "dropout": "a finite number in [0, 1) (fraction of frames lost)",
    "seed": "an integer >= 0",
    "sheet": "one of 'tags', 'plain', 'text', 'drawing'",
}

#: What the rendered camera (``run --camera render``) shows on the sheet: ``"tags"`` four tags
#: near its corners (tracked by them), or no tags and a blank page, a printed letter or a
#: drawing (tracked by its outline).
SHEET_LOOKS = ("tags", "plain", "text", "drawing")


@dataclass(frozen=True)
class SensingConfig:
    """The simulated pose camera: how often, how late and how noisily it sees robot and sheet.

    Attributes:
        rate_hz: [Hz] frames per second.
        latency_s: [s] from the moment a frame is taken to the moment its poses are delivered.
        position_noise_m: [m] standard deviation of the measured x and y of each pose.
        angle_noise_rad: [rad] standard deviation of the measured heading of each pose.
        dropout: fraction of frames lost (each frame independently).
        seed: seed of the camera's noise and dropout.
        sheet: what the rendered camera shows on the sheet (:data:`SHEET_LOOKS`); the
            simulated camera, which adds noise to the true poses, does not look at it.
    """

    rate_hz: float = 10.0
    latency_s: float = 0.08
    position_noise_m: float = 0.0005
    angle_noise_rad: float = 0.005
    dropout: float = 0.0
    seed: int = 0
    sheet: str = "tags"

    def __post_init__(self) -> None:
        check_sensing_value("rate_hz", self.rate_hz)
        check_sensing_value("latency_s", self.latency_s)
        check_sensing_value("position_noise_m", self.position_noise_m)
        check_sensing_value("angle_noise_rad", self.angle_noise_rad)
        check_sensing_value("dropout", self.dropout)
        check_sensing_value("seed", self.seed)
        check_sensing_value("sheet", self.sheet)
        for f in fields(self):
            if f.name not in ("seed", "sheet"):
                object.__setattr__(self, f.name, float(getattr(self, f.name)))

    @property
    def period_s(self) -> float:
        """[s] between two frames."""
        return 1.0 / self.rate_hz

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def check_sensing_value(key: str, value: Any) -> None:
    """Raise :class:`InvalidValueError` naming ``sensing.<key>`` when ``value`` is out of range."""
    rule = SENSING_RULES[key]
    if key == "seed":
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
    elif key == "sheet":
        ok = isinstance(value, str) and value in SHEET_LOOKS
    elif not is_finite_number(value):
        ok = False
    elif key == "rate_hz":
        ok = 0 < value <= 1000
    elif key == "latency_s":
        ok = 0 <= value <= 5
    elif key == "position_noise_m":
        ok = 0 <= value <= 0.05
    elif key == "angle_noise_rad":
        ok = 0 <= value <= 0.5
    else:  # dropout
        ok = 0 <= value < 1
    if not ok:
        raise InvalidValueError(f"sensing.{key}", value, rule)


def sensing_from_table(table: Mapping[str, Any]) -> SensingConfig:
    """Build the config from a parsed ``[sensing]`` table; unknown keys and bad values refused.

    Raises :class:`InvalidValueError` naming the dotted key ``sensing.<key>``.
    """
    unknown = sorted(set(table) - set(SENSING_RULES))
    if unknown:
        raise InvalidValueError(
            f"sensing.{unknown[0]}", table[unknown[0]], f"one of the keys {sorted(SENSING_RULES)}"
        )
    return SensingConfig(**dict(table))
