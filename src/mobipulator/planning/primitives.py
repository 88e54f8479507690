"""Motion primitives of the search planner: constant-wheel-speed segments with a known effect.

The robot is two differential drives (ARCHITECTURE.md): the feet drive its rear-axle midpoint
``Q = T_desk_robot * (-a, 0, 0)`` over the desk like a unicycle, and the hands drive its front-axle
midpoint ``H = T_sheet_robot * (+a, 0, 0)`` over the sheet like a unicycle. So

- a *carry* (hands still) moves robot and sheet rigidly: ``Q`` follows an arc of radius ``r``
  (or a straight line), exactly a Reeds-Shepp segment;
- a *hand pivot* (``w1 = -w2``, feet still) turns the robot about ``H`` relative to the sheet: the
  robot stays put on the desk and the sheet turns about the hands' midpoint;
- a *hand slide* (``w1 = w2``, feet still) moves the robot along its axis over the sheet: the sheet
  slides under the robot;
- a *turn in place* (``w3 = -w4``, hands still) turns robot and sheet rigidly about ``Q``; a
  carry arc of radius ``b`` keeps one foot still (a single-wheel sweep);
- a *null-space slide* (all four wheels equal) moves the robot along its axis over desk and sheet
  alike: the sheet stays still (labelled ``null-space`` mode, a wheel may cross a sheet edge);
- a *side drag* (side-drag mode: wheels 1, 3 on the desk, 2, 4 on the sheet) moves robot and
  sheet along the robot's axis, independently.

Every builder returns one :class:`~mobipulator.schedule.Segment` whose largest wheel speed is the
``wheel_speed`` it is given [rad/s], so the plan respects ``robot.max_wheel_speed`` by construction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import run_segments
from mobipulator.robot import Robot
from mobipulator.schedule import MAX_SEGMENT_DURATION, MAX_WHEEL_SPEED, Segment
from mobipulator.se2 import FloatArray

#: Reeds-Shepp segment kinds: left arc, straight, right arc.
KINDS = ("L", "S", "R")


def made_segment(w: FloatArray, duration: float, label: str, mode: str = "dual") -> Segment:
    """A :class:`~mobipulator.schedule.Segment` of wheel speeds ``w`` (a new float array (4,),
    [rad/s]) and ``duration`` [s] computed by a builder of this module, without the checks of
    ``Segment`` for outside input: the search makes them by the ten thousand, and those checks
    were a sixth of its time. They fit ``mode`` by construction; wheel speeds or a duration out
    of range (a non-finite or huge argument) go through ``Segment``, which refuses them."""
    d = float(duration)
    if not (0.0 <= d <= MAX_SEGMENT_DURATION and max(map(abs, w.tolist())) <= MAX_WHEEL_SPEED):
        return Segment(w, d, label, mode)
    seg = object.__new__(Segment)
    w.setflags(write=False)
    object.__setattr__(seg, "wheel_speeds", w)
    object.__setattr__(seg, "duration", d)
    object.__setattr__(seg, "label", label)
    object.__setattr__(seg, "mode", mode)
    return seg


def rear_axle_pose(robot: Robot, T_desk_robot: ArrayLike) -> FloatArray:
    """Pose of the rear-axle midpoint ``Q`` (the feet's unicycle point) on the desk: (3,) or
    (n, 3) as ``T_desk_robot``.

    ``se2.compose(T, (-a, 0, 0))`` to the bit (its arithmetic, zero terms and signed zeros
    included), without its broadcasting and stacking: the search asks for it at every node.
    """
    T = se2.as_pose(T_desk_robot)
    th = T[..., 2]
    c, s = np.cos(th), np.sin(th)
    out = np.empty(T.shape)
    out[..., 0] = T[..., 0] + c * -robot.a - s * 0.0
    out[..., 1] = T[..., 1] + s * -robot.a + c * 0.0
    out[..., 2] = th + 0.0
    return out


def carry_speed(robot: Robot, kind: str, radius: float, wheel_speed: float) -> float:
    """Largest speed [m/s] of ``Q`` on a carry segment with no wheel above ``wheel_speed``.

    On an arc of radius ``r`` the outer foot runs ``(1 + b/r)`` times faster than ``Q``.
    """
    if kind == "S":
        return robot.c * wheel_speed
    return robot.c * wheel_speed / (1.0 + robot.b / radius)


def carry(robot: Robot, kind: str, length: float, radius: float, wheel_speed: float) -> Segment:
    """A rigid carry: ``Q`` moves ``length`` [m] (< 0 backwards) along a Reeds-Shepp segment.

    ``kind`` 'L' turns left (heading +length/r), 'R' right, 'S' straight. Hands are still.
    Feet: ``w3 = (u - b Om)/c``, ``w4 = (u + b Om)/c`` for the twist ``(u, 0, Om)`` at ``Q``.
    """
    if kind not in KINDS:
        raise InvalidValueError("kind", kind, f"one of {KINDS}")
    v = carry_speed(robot, kind, radius, wheel_speed)
    u = math.copysign(v, length)
    om = {"L": u / radius, "S": 0.0, "R": -u / radius}[kind]
    b, c = robot.b, robot.c
    w = np.array([0.0, 0.0, (u - b * om) / c, (u + b * om) / c])
    sign = "+" if length >= 0 else "-"
    return made_segment(w, abs(length) / v, f"carry {kind}{sign}")


def turn_in_place(
    robot: Robot, angle: float, wheel_speed: float, label: str = "carry turn in place"
) -> Segment:
    """Turn robot and sheet rigidly by ``angle`` [rad] about ``Q``; the hands are still.

    Feet opposite, ``w3 = -w, w4 = +w``: ``u = 0`` and ``Om = c w / b`` at ``Q`` (a carry arc of
    radius 0, the limit the Reeds-Shepp segments cannot reach).
    """
    w = math.copysign(wheel_speed, angle)
    rate = robot.c * wheel_speed / robot.b
    return made_segment(np.array([0.0, 0.0, -w, w]), abs(angle) / rate, label)


def hand_pivot(robot: Robot, angle: float, wheel_speed: float, label: str = "regrasp") -> Segment:
    """Turn the robot by ``angle`` [rad] relative to the sheet about ``H``; the robot stays put.

    ``w1 = -w, w2 = +w`` gives ``Om' = c w / b`` with ``H`` still on the sheet.
    """
    w = math.copysign(wheel_speed, angle)
    rate = robot.c * wheel_speed / robot.b
    return made_segment(np.array([-w, w, 0.0, 0.0]), abs(angle) / rate, f"{label}: hand pivot")


def single_hand_pivot(
    robot: Robot, hand: int, angle: float, wheel_speed: float, label: str = "regrasp"
) -> Segment:
    """Turn the robot by ``angle`` [rad] relative to the sheet about hand ``hand`` (1 or 2),
    which stays still on the sheet; the other hand alone turns and the robot stays put.

    ``(0, w, 0, 0)`` gives ``Om' = c w / 2b`` about hand 1; ``(w, 0, 0, 0)`` gives
    ``Om' = -c w / 2b`` about hand 2 (KINEMATICS.md §2, §4).
    """
    if hand not in (1, 2):
        raise InvalidValueError("hand", hand, "1 or 2")
    rate = robot.c * wheel_speed / (2 * robot.b)
    w = np.zeros(4)
    w[2 - hand] = math.copysign(wheel_speed, angle) * (1.0 if hand == 1 else -1.0)
    return made_segment(w, abs(angle) / rate, f"{label}: pivot about hand {hand}")


def hand_slide(
    robot: Robot, distance: float, wheel_speed: float, label: str = "regrasp"
) -> Segment:
    """Move the robot ``distance`` [m] forward over the sheet; the sheet slides under it."""
    w = math.copysign(wheel_speed, distance)
    return made_segment(
        np.array([w, w, 0.0, 0.0]), abs(distance) / (robot.c * wheel_speed), f"{label}: hand slide"
    )


def null_slide(
    robot: Robot, distance: float, wheel_speed: float, label: str = "centre", mode: str = "dual"
) -> Segment:
    """Move the robot ``distance`` [m] along its axis over desk and sheet; the sheet stays still.

    ``mode="null-space"`` labels it as the transition between contact modes: with four equal
    wheel speeds nothing slips whatever each wheel rests on, so a wheel may cross an edge of the
    sheet during it (mobipulator.schedule.MODES).
    """
    w = math.copysign(wheel_speed, distance)
    if mode not in ("dual", "null-space"):
        raise InvalidValueError("mode", mode, "'dual' or 'null-space' for a null-space slide")
    return made_segment(np.full(4, w), abs(distance) / (robot.c * wheel_speed), label, mode)


def side_drag(
    robot: Robot,
    robot_distance: float,
    sheet_distance: float,
    wheel_speed: float,
    label: str = "side drag",
) -> Segment:
    """Side-drag mode (KINEMATICS.md §7, reading A): wheels 1, 3 on the desk, 2, 4 on the sheet.

    The robot moves ``robot_distance`` [m] along its axis and the sheet ``sheet_distance`` [m]
    along the same axis, neither turns. Wheel speeds ``(w1, w2, w1, w2)`` with ``c w1`` the
    robot's speed and ``c (w1 - w2)`` the sheet's; the faster side runs at ``wheel_speed``.
    """
    back = robot_distance - sheet_distance  # the sheet side's roll over the sheet [m]
    longest = max(abs(robot_distance), abs(back))
    if longest <= 0.0:
        raise InvalidValueError(
            "robot_distance", robot_distance, "a side drag that moves the robot or the sheet"
        )
    t = longest / (robot.c * wheel_speed)
    w1, w2 = robot_distance / (robot.c * t), back / (robot.c * t)
    return Segment(np.array([w1, w2, w1, w2]), t, label, "side-drag")


def reverse(segments: Sequence[Segment]) -> tuple[Segment, ...]:
    """The motion run backwards: segments in reverse order with negated wheel speeds.

    It visits the same states in reverse order, so it is valid exactly when the original is.
    """
    # Negated speeds of a valid segment are valid in its mode: no checks again.
    return tuple(
        made_segment(-s.wheel_speeds, s.duration, s.label, s.mode) for s in reversed(segments)
    )


#: State after ``segments`` (the one copy of the exact run: kinematics.run_segments).
run = run_segments
