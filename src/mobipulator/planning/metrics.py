"""What a plan costs: duration, control switches, reversals and slip-prone motion, and the weights.

The counts are computed from the wheel speeds alone, so they mean the same for every planner:

- a segment's *mode* says what moves over the desk: the robot only (null-space slide), the sheet
  only (the hands move it under a still robot), or both (carrying, the lateral patterns);
- a *control switch* is a change of mode between consecutive moving segments;
- a *reversal* is a change of sign of the robot's forward speed over the desk (``u``), or over
  the sheet (``u'``), between consecutive segments that have one;
- *rotation* is the angle [rad] the robot turns on the desk (the paper saw most slip then);
- *together* is the time [s] robot and sheet both move over the desk (slip-prone as well).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from mobipulator import se2
from mobipulator.errors import InvalidValueError, check_numbers
from mobipulator.kinematics import (
    desk_sheet,
    robot_twist,
    robot_twist_relative_to_sheet,
)
from mobipulator.robot import Robot
from mobipulator.schedule import Plan, Segment
from mobipulator.se2 import FloatArray

_TINY = 1e-12


@dataclass(frozen=True)
class CostWeights:
    """Weights of the search planner's cost; the cost is in seconds-equivalent.

    Attributes:
        time: per second of plan duration.
        reversal: per reversal of the direction of travel.
        switch: per control switch.
        rotation: per radian the robot turns on the desk.
        together: per second robot and sheet move together over the desk.
    """

    time: float = 1.0
    reversal: float = 1.0
    switch: float = 1.0
    rotation: float = 0.5
    together: float = 0.1

    def __post_init__(self) -> None:
        check_numbers(self, [f.name for f in fields(self)], prefix="weights.")
        for f in fields(self):
            object.__setattr__(self, f.name, float(getattr(self, f.name)))

    @classmethod
    def parse(cls, text: str) -> CostWeights:
        """``"time=1,switch=0.5"`` -> weights (others keep their defaults)."""
        names = [f.name for f in fields(cls)]
        values: dict[str, float] = {}
        for item in filter(None, (p.strip() for p in text.split(","))):
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep or key not in names:
                raise InvalidValueError(
                    "weights", item, f"NAME=VALUE pairs with NAME one of {names}"
                )
            try:
                values[key] = float(raw)
            except ValueError:
                raise InvalidValueError(f"weights.{key}", raw, "a finite number >= 0") from None
        return cls(**values)

    def to_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class PlanMetrics:
    """Counts and totals of a plan (see the module docstring for the definitions).

    Attributes:
        duration: [s].
        switches, reversals: counts.
        rotation: [rad] turned by the robot on the desk.
        together: [s] with robot and sheet moving over the desk.
        sheet_path_length: [m] travelled by the sheet's centre over the desk.
        robot_path_length: [m] travelled by the robot's centre over the desk.
    """

    duration: float
    switches: int
    reversals: int
    rotation: float
    together: float
    sheet_path_length: float
    robot_path_length: float

    def cost(self, weights: CostWeights) -> float:
        return (
            weights.time * self.duration
            + weights.reversal * self.reversals
            + weights.switch * self.switches
            + weights.rotation * self.rotation
            + weights.together * self.together
        )

    def to_dict(self) -> dict[str, float | int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _chain(X0: FloatArray, incr: FloatArray) -> FloatArray:
    """Poses ``X0 * incr[0] * incr[1] * ...``, every prefix: (n + 1, 3)."""
    out = [X0]
    for d in incr:
        out.append(se2.compose(out[-1], d))
    return np.stack(out)


def segment_counts(robot: Robot, segments: tuple[Segment, ...] | list[Segment]) -> dict[str, float]:
    """Duration, switches, reversals, rotation and together time of segments (no path lengths).

    Cheap: used by the search to cost candidate motions, a few segments at a time, so it is a
    scalar loop (numpy's per-call overhead cost ten times more on such short lists). Segments
    of zero duration are skipped. A segment moves the robot (over the desk) when a component of
    its twist (:func:`~mobipulator.kinematics.robot_twist`) exceeds 1e-12, and the sheet when one
    of the sheet's twist at R (:func:`~mobipulator.kinematics.sheet_twist_at_robot`) does; its
    mode is robot (1), sheet (2) or both (3). Switches: changes of mode between consecutive
    segments that move something. Reversals: sign changes of the robot's forward speed over the
    desk, and of its forward speed over the sheet, among the segments where it is not zero.
    """
    a, b, c = robot.a, robot.b, robot.c
    k_v, k_om = a * c / (2 * b), c / (2 * b)
    k_vr = -a * c / (2 * b)
    duration = rotation = together = 0.0
    switches = reversals = 0
    last_mode = last_u = last_ur = 0
    for sg in segments:
        dur = sg.duration
        if not dur > 0:
            continue
        w1, w2, w3, w4 = sg.wheel_speeds.tolist()
        diff, diff_r = w4 - w3, w2 - w1
        xi = (0.5 * c * (w3 + w4), k_v * diff, k_om * diff)
        xr = (0.5 * c * (w1 + w2), k_vr * diff_r, k_om * diff_r)
        r_mov = max(abs(xi[0]), abs(xi[1]), abs(xi[2])) > _TINY
        s_mov = max(abs(xi[0] - xr[0]), abs(xi[1] - xr[1]), abs(xi[2] - xr[2])) > _TINY
        duration += dur
        rotation += abs(xi[2]) * dur
        if r_mov and s_mov:
            together += dur
        mode = int(r_mov) + 2 * int(s_mov)
        if mode:
            switches += last_mode != 0 and mode != last_mode
            last_mode = mode
        if abs(xi[0]) > _TINY:
            sgn = 1 if xi[0] > 0 else -1
            reversals += last_u != 0 and sgn != last_u
            last_u = sgn
        if abs(xr[0]) > _TINY:
            sgn = 1 if xr[0] > 0 else -1
            reversals += last_ur != 0 and sgn != last_ur
            last_ur = sgn
    return {
        "duration": duration,
        "switches": switches,
        "reversals": reversals,
        "rotation": rotation,
        "together": together,
    }


def cost_of(robot: Robot, segments: tuple[Segment, ...] | list[Segment], w: CostWeights) -> float:
    """Weighted cost of a sequence of segments (see :class:`CostWeights`)."""
    c = segment_counts(robot, segments)
    return (
        w.time * c["duration"]
        + w.reversal * c["reversals"]
        + w.switch * c["switches"]
        + w.rotation * c["rotation"]
        + w.together * c["together"]
    )


def plan_metrics(
    plan: Plan, T_desk_robot: FloatArray, T_sheet_robot: FloatArray, samples: int = 16
) -> PlanMetrics:
    """Metrics of ``plan`` run from the state ``(T_desk_robot, T_sheet_robot)``.

    Path lengths are polylines through ``samples`` points per segment (exact for straight moves,
    within 0.1 % for the arcs of a segment).
    """
    c = segment_counts(plan.robot, list(plan.segments))
    robot = plan.robot
    sheet_len = robot_len = 0.0
    if plan.segments:
        W = plan.wheel_speed_array()
        dur = plan.durations()
        xi = robot_twist(robot, W) * dur[:, None]
        xr = robot_twist_relative_to_sheet(robot, W) * dur[:, None]
        T0 = _chain(np.asarray(T_desk_robot, float), se2.exp(xi))[:-1]
        S0 = _chain(np.asarray(T_sheet_robot, float), se2.exp(xr))[:-1]
        tau = np.linspace(0.0, 1.0, samples + 1)[None, :, None]
        Ts = se2.compose(T0[:, None, :], se2.exp(tau * xi[:, None, :]))  # (n, samples + 1, 3)
        Ss = se2.compose(S0[:, None, :], se2.exp(tau * xr[:, None, :]))
        P = desk_sheet(Ts, Ss)
        sheet_len = float(np.hypot(*np.moveaxis(np.diff(P[..., :2], axis=1), -1, 0)).sum())
        robot_len = float(np.hypot(*np.moveaxis(np.diff(Ts[..., :2], axis=1), -1, 0)).sum())
    return PlanMetrics(
        duration=float(c["duration"]),
        switches=int(c["switches"]),
        reversals=int(c["reversals"]),
        rotation=float(c["rotation"]),
        together=float(c["together"]),
        sheet_path_length=sheet_len,
        robot_path_length=robot_len,
    )
