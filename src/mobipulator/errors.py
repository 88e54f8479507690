"""The exception hierarchy: one root, specific subclasses that carry the offending values."""

from __future__ import annotations

import math
from collections.abc import Iterable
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


def check_numbers(
    obj: object, names: Iterable[str], *, positive: bool = False, prefix: str = "", note: str = ""
) -> None:
    """The one option validator: each attribute ``names`` of ``obj`` (an options dataclass)
    must be a finite number ``>= 0`` (``> 0`` with ``positive``). Raises InvalidValueError
    naming ``prefix + name``, the value and what is accepted (``note`` appended, e.g.
    ``" (SI units)"``)."""
    rule = ("a finite number > 0" if positive else "a finite number >= 0") + note
    for name in names:
        v = getattr(obj, name)
        if not is_finite_number(v) or v < 0 or (positive and v == 0):
            raise InvalidValueError(prefix + name, v, rule)


def check_counts(obj: object, names: Iterable[str], *, low: int = 0, prefix: str = "") -> None:
    """Each attribute ``names`` of ``obj`` must be an integer ``>= low`` (not a bool)."""
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise InvalidValueError(prefix + name, v, f"an integer >= {low}")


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
