"""The plan as data: segments of four wheel speeds held for a duration (docs/plan-format.md).

One plan format joins the layers: planners emit it, the simulators and the robot link consume it,
the viewer shows it.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.atomic import atomic_write_text
from mobipulator.errors import InvalidValueError, PlanFormatError, is_finite_number
from mobipulator.inputs import load_json
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray


class PlanTypeError(PlanFormatError, TypeError):
    """A Plan or Segment built in Python with an argument of the wrong type."""


PLAN_FORMAT = "mobipulator-plan"
PLAN_VERSION = 1
#: What a plan file is, for error messages.
PLAN_FILE = "a UTF-8 JSON plan (docs/plan-format.md)"
#: Longest segment [s] and longest plan [s]: an hour and a day. A sheet crosses a desk in
#: seconds; a plan of 1e6 s is a typo that would take the simulator minutes and gigabytes.
MAX_SEGMENT_DURATION = 3600.0
MAX_PLAN_DURATION = 86400.0
#: Most segments in one plan.
MAX_SEGMENTS = 1_000_000
#: Largest |wheel speed| a segment may hold [rad/s] (the robot's own limit is checked apart).
MAX_WHEEL_SPEED = 1e4


#: Contact modes of a segment (KINEMATICS.md §5, §7; docs/plan-format.md): which wheels rest on
#: the sheet. ``dual``: dual-differential-drive, hands 1, 2 on the sheet, feet 3, 4 on the desk.
#: ``side-drag``: wheels 1, 3 (left) on the desk, 2, 4 (right) on the sheet; rolling without slip
#: needs ``w1 = w3`` and ``w2 = w4``. ``null-space``: all four wheels at one speed, so nothing
#: slips whatever each wheel rests on (the robot moves along its axis, the sheet stays still) and
#: a wheel may cross an edge of the sheet: the transition between the other two modes.
MODES = ("dual", "side-drag", "null-space")
#: Relative tolerance of the wheel-speed equalities of side-drag and null-space segments.
MODE_TOLERANCE = 1e-9


def mode_problem(mode: object, w: FloatArray) -> str | None:
    """Why wheel speeds ``w`` (4,) cannot run in ``mode``, or None."""
    if mode not in MODES:
        return f"one of {list(MODES)}"
    tol = MODE_TOLERANCE * max(1.0, float(np.abs(w).max()))
    if mode == "side-drag" and (abs(w[0] - w[2]) > tol or abs(w[1] - w[3]) > tol):
        return "w1 = w3 and w2 = w4 in side-drag mode (the wheels of a side roll on one surface)"
    if mode == "null-space" and float(w.max() - w.min()) > tol:
        return "four equal wheel speeds in null-space mode"
    return None


@dataclass(frozen=True)
class Segment:
    """Wheel speeds w1..w4 [rad/s] held constant for ``duration`` [s], in contact ``mode``
    (:data:`MODES`; the wheel speeds are what the servos turn at, in every mode)."""

    wheel_speeds: FloatArray
    duration: float
    label: str = ""
    mode: str = "dual"

    def __post_init__(self) -> None:
        try:
            w = np.array(self.wheel_speeds, dtype=float).reshape(-1)
        except (TypeError, ValueError, OverflowError):
            w = np.full(1, np.nan)
        # In Python, not numpy: planners make segments by the ten thousand, and np.all on four
        # numbers costs several times this (NaN fails the comparison as it does in numpy).
        if w.shape != (4,) or not all(abs(x) <= MAX_WHEEL_SPEED for x in w.tolist()):
            raise PlanFormatError("wheel_speeds", self.wheel_speeds, WHEEL_SPEEDS_TEXT)
        w.setflags(write=False)
        object.__setattr__(self, "wheel_speeds", w)
        d = self.duration
        if not is_finite_number(d) or not 0 <= d <= MAX_SEGMENT_DURATION:
            raise PlanFormatError("duration", d, DURATION_TEXT)
        object.__setattr__(self, "duration", float(d))
        if self.label is None:  # a planner that set no label
            object.__setattr__(self, "label", "")
        if not isinstance(self.label, str):
            raise PlanFormatError("label", self.label, "a string")
        if self.mode != "dual":
            why = mode_problem(self.mode, w)
            if why is not None:
                field_ = "mode" if self.mode not in MODES else "wheel_speeds"
                value = self.mode if self.mode not in MODES else [float(x) for x in w]
                raise PlanFormatError(field_, value, why)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "wheel_speeds": [float(x) for x in self.wheel_speeds],
            "duration": self.duration,
            "label": self.label,
        }
        if self.mode != "dual":  # files of dual-mode plans stay as they were
            out["mode"] = self.mode
        return out


WHEEL_SPEEDS_TEXT = f"four finite numbers with |w| <= {MAX_WHEEL_SPEED:g} rad/s"
DURATION_TEXT = f"a finite number of seconds in [0, {MAX_SEGMENT_DURATION:g}]"


def segment(wheel_speeds: ArrayLike, duration: float, label: str = "") -> Segment:
    """Shorthand constructor."""
    return Segment(np.asarray(wheel_speeds, dtype=float), float(duration), label)


@dataclass(frozen=True)
class Plan:
    """A schedule of segments for a robot, plus free-form metadata (planner, status, ...)."""

    robot: Robot
    segments: tuple[Segment, ...]
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.robot, Robot):
            raise PlanTypeError("robot", self.robot, "a mobipulator.robot.Robot")
        if isinstance(self.segments, (str, bytes)) or not isinstance(self.segments, Iterable):
            raise PlanTypeError("segments", self.segments, "a sequence of Segment")
        segs = tuple(self.segments)
        for i, s in enumerate(segs):
            if not isinstance(s, Segment):
                raise PlanTypeError(f"segments[{i}]", s, "a mobipulator.schedule.Segment")
        if len(segs) > MAX_SEGMENTS:
            raise PlanFormatError("segments", f"{len(segs)} segments", f"at most {MAX_SEGMENTS}")
        total = sum(s.duration for s in segs)
        if total > MAX_PLAN_DURATION:
            raise PlanFormatError(
                "duration", total, f"a plan of at most {MAX_PLAN_DURATION:g} s in total"
            )
        object.__setattr__(self, "segments", segs)
        if not isinstance(self.metadata, Mapping):
            raise PlanTypeError("metadata", self.metadata, "a mapping")

    @property
    def duration(self) -> float:
        """Total duration [s]."""
        return float(sum(s.duration for s in self.segments))

    def wheel_speed_array(self) -> FloatArray:
        """(N, 4) wheel speeds [rad/s]."""
        if not self.segments:
            return np.zeros((0, 4))
        return np.stack([s.wheel_speeds for s in self.segments])

    def mode_codes(self) -> np.ndarray:
        """(N,) index of each segment's mode in :data:`MODES`."""
        return np.array([MODES.index(s.mode) for s in self.segments], dtype=int)

    def durations(self) -> FloatArray:
        return np.array([s.duration for s in self.segments], dtype=float)

    def check_speed_limit(
        self, robot: Robot | None = None, source: str | None = None, limit_source: str = ""
    ) -> None:
        """Raise PlanFormatError when a wheel speed exceeds ``max_wheel_speed``.

        Args:
            robot: whose limit applies: the scenario's robot (the one simulated and driven);
                the plan's own by default.
            source: the plan file, named in the error.
            limit_source: where the limit comes from ("the scenario a4.toml"), for the error.
        """
        limit = (robot or self.robot).max_wheel_speed
        where = f" of {limit_source}" if limit_source else ""
        for i, s in enumerate(self.segments):
            peak = float(np.abs(s.wheel_speeds).max())
            if peak > limit * (1 + 1e-9):
                raise PlanFormatError(
                    f"segments[{i}].wheel_speeds",
                    [float(x) for x in s.wheel_speeds],
                    f"|w| <= robot.max_wheel_speed{where} = {limit:g} rad/s",
                    source,
                )

    def to_dict(self) -> dict[str, Any]:
        robot = self.robot.to_dict()
        out: dict[str, Any] = {
            "format": PLAN_FORMAT,
            "version": PLAN_VERSION,
            "robot": robot,
            "segments": [s.to_dict() for s in self.segments],
        }
        if self.metadata:
            out["metadata"] = dict(self.metadata)
        return out

    @classmethod
    def from_dict(cls, data: Any, source: str | None = None) -> Plan:
        """Parse and validate a plan dictionary; errors name the key, the value and what fits."""

        def err(key: str, value: Any, accepted: str) -> PlanFormatError:
            return PlanFormatError(key, value, accepted, source)

        if not isinstance(data, Mapping):
            raise err("(top level)", type(data).__name__, "a JSON object")
        fmt = data.get("format")
        if not isinstance(fmt, str) or fmt != PLAN_FORMAT:
            raise err("format", fmt, f'"{PLAN_FORMAT}"')
        version = data.get("version")
        # true == 1 and 1.0 == 1 in Python: insist on the JSON integer.
        if type(version) is not int or version != PLAN_VERSION:
            raise err("version", version, f"the integer {PLAN_VERSION}")
        robot_data = data.get("robot")
        if not isinstance(robot_data, Mapping):
            raise err("robot", robot_data, "an object with half_length, half_width, wheel_radius")
        for key in ("half_length", "half_width", "wheel_radius"):
            if key not in robot_data:
                raise err(f"robot.{key}", None, "a number > 0 [m] (required)")
        try:
            robot = Robot.from_dict(dict(robot_data))
        except InvalidValueError as exc:
            raise err(exc.field, exc.value, exc.accepted) from None
        segs = data.get("segments")
        if not isinstance(segs, list):
            raise err("segments", segs, "a list of segment objects")
        if len(segs) > MAX_SEGMENTS:
            raise err("segments", f"{len(segs)} segments", f"at most {MAX_SEGMENTS}")
        out: list[Segment] = []
        for i, s in enumerate(segs):
            key = f"segments[{i}]"
            if not isinstance(s, Mapping):
                raise err(key, s, "an object with wheel_speeds, duration, label")
            w = s.get("wheel_speeds")
            if (
                not isinstance(w, list)
                or len(w) != 4
                or not all(is_finite_number(x) and abs(x) <= MAX_WHEEL_SPEED for x in w)
            ):
                raise err(f"{key}.wheel_speeds", w, f"a list of {WHEEL_SPEEDS_TEXT}")
            d = s.get("duration")
            if not is_finite_number(d) or not 0 <= d <= MAX_SEGMENT_DURATION:
                raise err(f"{key}.duration", d, DURATION_TEXT)
            label = s.get("label", "")
            if not isinstance(label, str):
                raise err(f"{key}.label", label, "a string")
            mode = s.get("mode", "dual")
            why = mode_problem(mode, np.array(w, dtype=float))
            if why is not None:
                raise err(
                    f"{key}.mode" if mode not in MODES else f"{key}.wheel_speeds",
                    mode if mode not in MODES else w,
                    why,
                )
            out.append(Segment(np.array(w, dtype=float), float(d), label, str(mode)))
        meta = data.get("metadata", {})
        if not isinstance(meta, Mapping):
            raise err("metadata", meta, "an object")
        try:
            return cls(robot, tuple(out), dict(meta))
        except PlanFormatError as exc:
            raise err(exc.field, exc.value, exc.accepted) from None

    def with_segments(self, segments: Iterable[Segment]) -> Plan:
        return Plan(self.robot, tuple(segments), self.metadata)


def load_plan(path: str | Path) -> Plan:
    """Read a plan JSON file. Raises PlanFormatError naming the file and key on bad input."""
    data = load_json(path, PLAN_FILE, PlanFormatError)
    return Plan.from_dict(data, source=str(path))


def save_plan(plan: Plan, path: str | Path) -> Path:
    """Write a plan as JSON (creating parent folders), atomically: all of it or nothing."""
    return atomic_write_text(path, json.dumps(plan.to_dict(), indent=2) + "\n")
