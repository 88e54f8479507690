"""The exception hierarchy: one root, specific subclasses that carry the offending values."""

from __future__ import annotations

import math
from typing import Any, TypeGuard


class MobipulatorError(Exception):
    """Root of every error mobipulator raises on purpose."""


def is_finite_number(value: Any) -> TypeGuard[int | float]:
    """True for a finite int or float (not a bool, which Python counts as an int)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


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
        super().__init__(f"{where}{field} = {value!r}: expected {accepted}")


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
