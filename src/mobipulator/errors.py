"""The exception hierarchy: one root, specific subclasses that carry the offending values."""

from __future__ import annotations

import math
from typing import Any, TypeGuard


class MobipulatorError(Exception):
    """Root of every error mobipulator raises on purpose."""


def is_finite_number(value: Any) -> TypeGuard[int | float]:
    """True for a finite int or float (not a bool, which Python counts as an int).

    An integer too large for a float (a 400-digit TOML integer) is not finite here: every
    number read is used as a float.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


#: Longest shown value in an error message; longer ones are cut with "...".
MAX_SHOWN = 120


def format_value(value: Any) -> str:
    """A value for an error message, short: floats to 6 significant digits (repr when shorter),
    huge integers by their size, long strings and lists cut at :data:`MAX_SHOWN` characters."""
    text = _format(value, depth=0)
    return text if len(text) <= MAX_SHOWN else text[: MAX_SHOWN - 3] + "..."


def _format(value: Any, depth: int) -> str:
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, int):
        digits = len(str(abs(value))) if value.bit_length() < 4000 else None
        if digits is not None and digits <= 15:
            return repr(value)
        if digits is None:
            return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
        return f"{float(value):.6g}" if value.bit_length() <= 1024 else f"a {digits}-digit integer"
    if isinstance(value, float):
        r = repr(value)
        return r if len(r) <= 12 else f"{value:.6g}"
    if isinstance(value, str):
        return repr(value if len(value) <= MAX_SHOWN else value[:MAX_SHOWN] + "...")
    if isinstance(value, (list, tuple)):
        if depth >= 3:
            return "[...]"
        parts = []
        size = 0
        for x in value:
            parts.append(_format(x, depth + 1))
            size += len(parts[-1]) + 2
            if size > MAX_SHOWN:
                parts.append("...")
                break
        return "[" + ", ".join(parts) + "]"
    if isinstance(value, dict):
        return "{...}" if depth >= 1 else _format_dict(value)
    return repr(value)[:MAX_SHOWN]


def _format_dict(value: dict[Any, Any]) -> str:
    text = "{" + ", ".join(f"{k!r}: {_format(v, 1)}" for k, v in list(value.items())[:8]) + "}"
    return text


class InvalidValueError(MobipulatorError, ValueError):
    """A value given by the user is outside what is accepted.

    Attributes:
        field: dotted name of the offending field (``robot.half_length``).
        value: the value that was given.
        accepted: human-readable description of what is accepted.
    """

    def __init__(self, field: str, value: Any, accepted: str, source: str | None = None) -> None:
        self.field = field
        self.value = value
        self.accepted = accepted
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field} = {format_value(value)}: expected {accepted}")


class InvalidTypeError(InvalidValueError, TypeError):
    """An argument of a public function has the wrong type (``simulate(scenario, None)``).

    A TypeError as Python's own, and an InvalidValueError naming the argument and what is
    accepted, so that the command line answers it like any bad input.
    """


class ScenarioError(InvalidValueError):
    """A scenario file is malformed or describes an impossible start or goal."""


class PlanFormatError(InvalidValueError):
    """A plan file is malformed."""


class ProtocolError(MobipulatorError):
    """A serial frame could not be decoded or was refused by the robot."""


class HardwareError(MobipulatorError):
    """The robot or its serial link did not behave as required."""


class MissingDependencyError(MobipulatorError):
    """An optional extra a feature needs is not installed (``pip install 'mobipulator[X]'``)."""
