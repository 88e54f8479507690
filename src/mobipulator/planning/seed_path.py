"""The points P of the seed policy: a Reeds-Shepp path of the rigidly carried robot+sheet, cut up.

While the hands are still, robot and sheet move as one rigid body driven by the rear axle: a
differential drive, i.e. a car whose reference point is the rear-axle midpoint A = (-a, 0) in robot
axes (the one point of the body with no sideways velocity). The seed paper proposes to treat this
system as a Reeds-Shepp car (its Section VII-B); the path is planned for A, from A's pose at the
start to A's pose with the sheet at its goal and the shape unchanged, and mapped to the sheet
through the fixed transform ``T_A_sheet``.

The default turning radius is the half track ``b``: the radius of A's circle when one foot stands
still and the other turns, which is what the patterns (0,0,0,w) and (0,0,w,0) of W do. Every arc
of the path is then exactly one pattern of W and every straight the pattern (0,0,w,w).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray


def T_robot_axle(robot: Robot) -> FloatArray:
    """Pose of the rear-axle frame A in the robot frame: (-a, 0, 0)."""
    return np.array([-robot.a, 0.0, 0.0])


def T_desk_axle(robot: Robot, T_desk_sheet: FloatArray, T_sheet_robot: FloatArray) -> FloatArray:
    """Pose of A on the desk for a sheet pose and a shape."""
    return se2.compose(se2.compose(T_desk_sheet, T_sheet_robot), T_robot_axle(robot))


@dataclass(frozen=True)
class PathPoints:
    """Points P along a path, as sheet poses on the desk.

    Attributes:
        sheet_poses: (N, 3) sheet poses, the start excluded, the goal last.
        segment: (N,) index of the path segment each point ends (points never straddle a cusp).
        kinds: (N,) the segment kind ('L', 'S', 'R') of each point.
        length: path length [m] of A.
        word: the path's word, e.g. "LSR".
    """

    sheet_poses: FloatArray
    segment: np.ndarray
    kinds: tuple[str, ...]
    length: float
    word: str


#: Segments shorter than this [m] are dropped: the Reeds-Shepp words keep zero-length segments,
#: and rounding leaves some at 1e-15 m, which would otherwise become steps of no length.
MIN_SEGMENT_LENGTH = 1e-9


def segment_parts(segments: Sequence[Any]) -> list[tuple[str, float]]:
    """``(kind, signed length [m])`` of each path segment, (near) zero-length ones dropped."""
    out = []
    for s in segments:
        kind, length = str(s.kind), float(s.length)
        if kind not in ("L", "S", "R"):
            raise ValueError(f"unknown Reeds-Shepp segment kind {kind!r}")
        if abs(length) >= MIN_SEGMENT_LENGTH:
            out.append((kind, length))
    return out


def cut_path(
    q0: FloatArray, parts: Sequence[tuple[str, float]], radius: float, step_length: float
) -> tuple[FloatArray, np.ndarray, tuple[str, ...]]:
    """Poses of the car (N, 3) every ``step_length`` [m] or less along the path, start excluded.

    Each segment is cut into ``ceil(|length| / step_length)`` equal parts, so every segment end
    (every cusp in particular) is a point. The poses are exact: ``q0 * Exp(s (1, 0, k / radius))``
    with k = +1, 0, -1 for L, S, R and s the signed arc length.
    """
    poses: list[FloatArray] = []
    seg_index: list[int] = []
    kinds: list[str] = []
    q = np.asarray(q0, dtype=float)
    for i, (kind, length) in enumerate(parts):
        curv = {"L": 1.0, "S": 0.0, "R": -1.0}[kind] / radius
        n = max(1, math.ceil(abs(length) / step_length - 1e-9))
        s = np.linspace(0.0, length, n + 1)[1:]
        twists = np.stack([s, np.zeros_like(s), s * curv], -1)
        pts = se2.compose(q, se2.exp(twists))
        poses.extend(pts)
        seg_index.extend([i] * n)
        kinds.extend([kind] * n)
        q = pts[-1]
    if not poses:
        return np.zeros((0, 3)), np.zeros(0, dtype=int), ()
    return np.stack(poses), np.array(seg_index), tuple(kinds)


def path_points(
    robot: Robot,
    T_desk_sheet: FloatArray,
    T_sheet_robot: FloatArray,
    sheet_goal: FloatArray,
    radius: float,
    step_length: float,
    reverse_cost_per_m: float = 0.0,
    cusp_cost: float = 0.0,
) -> PathPoints:
    """The Reeds-Shepp path of A from the current state to the goal, cut into points P.

    The shape ``T_sheet_robot`` is held: the goal pose of A is that of the robot standing on the
    sheet at its goal exactly as it stands now.
    """
    from mobipulator.planning import reeds_shepp

    a0 = T_desk_axle(robot, T_desk_sheet, T_sheet_robot)
    a1 = T_desk_axle(robot, np.asarray(sheet_goal, dtype=float), T_sheet_robot)
    path = reeds_shepp.shortest_path(
        a0, a1, radius, reverse_cost_per_m=reverse_cost_per_m, cusp_cost=cusp_cost
    )
    parts = segment_parts(path.segments)
    car, seg, kinds = cut_path(a0, parts, radius, step_length)
    # T_A_sheet is fixed while the hands are still: sheet = A * inverse(T_sheet_A).
    T_axle_sheet = se2.inverse(se2.compose(T_sheet_robot, T_robot_axle(robot)))
    sheet = se2.compose(car, T_axle_sheet) if len(car) else car
    if len(sheet):
        # The path ends at the goal up to rounding; the last point P is the goal itself.
        sheet[-1] = np.asarray(sheet_goal, dtype=float)
    return PathPoints(sheet, seg, kinds, float(path.length), str(path.word))
