"""The seed paper's maneuvers as parameterised schedule generators, with their closed forms.

KINEMATICS.md §6. Each generator returns a tuple of :class:`~mobipulator.schedule.Segment`; each
``*_net`` function gives the maneuver's net effect in the ideal model, in the robot's axes at the
start of the maneuver, so tests can compare the two.
"""

from __future__ import annotations

import math

import numpy as np

from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import NULL_SPACE
from mobipulator.robot import Robot
from mobipulator.schedule import Segment
from mobipulator.se2 import FloatArray


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise InvalidValueError(name, value, "a finite number > 0")
    return float(value)


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise InvalidValueError(name, value, "a finite number")
    return float(value)


def centre(
    robot: Robot, distance: float, speed: float, label: str = "centre"
) -> tuple[Segment, ...]:
    """All four wheels equal: the robot moves ``distance`` [m] along its axis, the sheet stays.

    ``speed`` [rad/s] > 0; the sign of the wheel speeds follows the sign of ``distance``.
    """
    _finite("distance", distance)
    _positive("speed", speed)
    if distance == 0.0:
        return ()
    return (
        Segment(
            math.copysign(speed, distance) * NULL_SPACE, abs(distance) / (robot.c * speed), label
        ),
    )


def parallel_park(
    robot: Robot,
    w: float,
    T: float,
    d: float = 0.0,
    d2: float | None = None,
    centre_speed: float | None = None,
) -> tuple[Segment, ...]:
    """Parallel park: (w,0,w,0) for T, centre by d, (0,w,0,w) for T, centre by d2.

    The sheet's net motion is zero. With ``d2=None`` it is chosen so that the robot's net motion is
    a pure sideways shift (see :func:`parallel_park_net`).

    Args:
        w: wheel speed [rad/s] of the two pivot phases (its sign sets the direction).
        T: duration [s] of each pivot phase.
        d, d2: centring distances [m] after the first and the second phase.
        centre_speed: wheel speed [rad/s] of the centring moves (default |w|).
    """
    _finite("w", w)
    _positive("T", T)
    phi = robot.c * w * T / (2 * robot.b)
    if d2 is None:
        d2 = -(2 * robot.b * math.sin(phi) + d * math.cos(phi))
    cs = abs(w) if centre_speed is None else centre_speed
    return (
        Segment(np.array([w, 0.0, w, 0.0]), T, "parallel-park: pivot on wheel 4"),
        *centre(robot, d, cs, "parallel-park: centre"),
        Segment(np.array([0.0, w, 0.0, w]), T, "parallel-park: pivot on wheel 3"),
        *centre(robot, d2, cs, "parallel-park: centre"),
    )


def parallel_park_net(
    robot: Robot, w: float, T: float, d: float = 0.0, d2: float | None = None
) -> tuple[FloatArray, FloatArray]:
    """Net (robot, sheet) displacement of :func:`parallel_park` in the starting robot axes.

    Robot: ``(2b sin phi + d cos phi + d2, -2b (1 - cos phi) - d sin phi, 0)`` with
    ``phi = c w T / 2b``; sheet: zero.
    """
    b = robot.b
    phi = robot.c * w * T / (2 * b)
    if d2 is None:
        d2 = -(2 * b * math.sin(phi) + d * math.cos(phi))
    robot_net = np.array(
        [
            2 * b * math.sin(phi) + d * math.cos(phi) + d2,
            -2 * b * (1 - math.cos(phi)) - d * math.sin(phi),
            0.0,
        ]
    )
    return robot_net, np.zeros(3)


def sweep(
    robot: Robot,
    w: float,
    T1: float,
    d: float = 0.0,
    centre_speed: float | None = None,
    mirrored: bool = False,
) -> tuple[Segment, ...]:
    """Sweep: (w,0,0,0) for T1, centre by d, (0,0,w,0) for T1 (KINEMATICS.md §6).

    The sheet's net rotation is zero; with ``mirrored`` the other side's wheels are used
    ((0,w,0,0) then (0,0,0,w)), which mirrors the motion left-right.
    """
    _finite("w", w)
    _positive("T1", T1)
    cs = abs(w) if centre_speed is None else centre_speed
    first = np.array([0.0, w, 0.0, 0.0]) if mirrored else np.array([w, 0.0, 0.0, 0.0])
    second = np.array([0.0, 0.0, 0.0, w]) if mirrored else np.array([0.0, 0.0, w, 0.0])
    return (
        Segment(first, T1, "sweep: turn the sheet under the hands"),
        *centre(robot, d, cs, "sweep: centre"),
        Segment(second, T1, "sweep: turn robot and sheet back"),
    )


def sweep_net(
    robot: Robot, w: float, T1: float, d: float = 0.0, mirrored: bool = False
) -> tuple[FloatArray, FloatArray]:
    """Net effect of :func:`sweep` in the starting robot axes.

    Returns the robot's net pose change and the sheet's net translation (rotation zero) as seen
    for a sheet material point: sheet translated by ``(d - 2a)(1 - cos psi, sin psi)`` with
    ``psi = c w T1 / 2b``; the robot, centred forward to ``(d, 0)``, then rotates by ``-psi``
    about the wheel-4 contact ``(d - a, -b)``. ``mirrored`` flips y.
    """
    a, b = robot.a, robot.b
    psi = robot.c * w * T1 / (2 * b)
    sheet = np.array([(d - a * 2) * (1 - math.cos(psi)), (d - 2 * a) * math.sin(psi), 0.0])
    # Rotation by -psi about q = (d - a, -b) of the centred robot at (d, 0).
    q = np.array([d - a, -b])
    c, s = math.cos(-psi), math.sin(-psi)
    p = q + np.array([[c, -s], [s, c]]) @ (np.array([d, 0.0]) - q)
    robot_net = np.array([p[0], p[1], -psi])
    if mirrored:
        sheet[1] = -sheet[1]
        robot_net[1], robot_net[2] = -robot_net[1], -robot_net[2]
    return robot_net, sheet


def sheet_parallel_park(robot: Robot, w: float, psi: float, s: float) -> tuple[Segment, ...]:
    """Sheet parallel park with the robot still: turn psi, slide back s, turn back, slide forward.

    (w,0,0,0) until the sheet turned ``psi`` [rad]; (w,w,0,0) to slide it back ``s`` [m];
    (-w,0,0,0) the same time; (-w,-w,0,0) to slide it forward ``s``. ``w`` > 0 [rad/s].
    """
    _positive("w", w)
    _finite("psi", psi)
    _finite("s", s)
    k = robot.c * w / (2 * robot.b)
    t_turn = abs(psi) / k
    t_slide = abs(s) / (robot.c * w)
    turn = np.array([w, 0.0, 0.0, 0.0]) if psi >= 0 else np.array([0.0, w, 0.0, 0.0])
    slide = math.copysign(1.0, s) * np.array([w, w, 0.0, 0.0])
    return (
        Segment(turn, t_turn, "sheet-parallel-park: turn the sheet"),
        Segment(slide, t_slide, "sheet-parallel-park: slide back"),
        Segment(-turn, t_turn, "sheet-parallel-park: turn back"),
        Segment(-slide, t_slide, "sheet-parallel-park: slide forward"),
    )


def sheet_parallel_park_net(robot: Robot, psi: float, s: float) -> FloatArray:
    """Net sheet translation of :func:`sheet_parallel_park` (psi >= 0), starting robot axes.

    ``s (1 - cos psi, sin psi)`` (KINEMATICS.md §6); the robot does not move.
    """
    return np.array([s * (1 - math.cos(psi)), s * math.sin(psi), 0.0])
