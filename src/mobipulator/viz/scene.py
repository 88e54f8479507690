"""What the viewers draw, as plain arrays: robot and sheet outlines, poses between samples.

Everything here is geometry on poses that a :class:`~mobipulator.sim.result.SimResult` already
holds; nothing is simulated. The static plot, the animation and the HTML replay (which has a
JavaScript twin of :func:`interpolate_state`) all draw from these, so they agree with each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import geometry, se2
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray

#: Colours shared by every viewer (matplotlib names and the HTML page's hex values).
HAND_COLOUR = "#ff7f0e"
FOOT_COLOUR = "#1f77b4"
ROBOT_COLOUR = "#333333"
SHEET_FACE = "#f0e68c"
SHEET_EDGE = "#808000"
GOAL_COLOUR = "#2ca02c"
EVENT_COLOUR = "#d62728"
DESK_FACE = "#f5f5f5"
OBSTACLE_FACE = "#8c8c8c"


@dataclass(frozen=True)
class RobotOutline:
    """The robot drawn at one pose, in desk coordinates [m].

    Attributes:
        footprint: (4, 2) corners of the rectangle bounding chassis and wheels (CCW).
        wheels: (4, 4, 2) corners of each wheel's contact patch (length 2c along the robot's x
            axis, ``wheel_width`` across), rows wheels 1..4: 1, 2 are hands, 3, 4 feet.
        nose: (2, 2) segment from the robot centre to the middle of the front edge (heading).
    """

    footprint: FloatArray
    wheels: FloatArray
    nose: FloatArray


def robot_outline(robot: Robot, T_desk_robot: ArrayLike) -> RobotOutline:
    """Outline of ``robot`` standing at ``T_desk_robot`` (x [m], y [m], theta [rad])."""
    T = se2.as_pose(T_desk_robot)
    foot = se2.apply(T, robot.footprint())
    centres = robot.wheel_positions()
    poses = se2.compose(T, np.column_stack([centres, np.zeros(4)]))
    wheels = geometry.rectangle_corners(poses, (2.0 * robot.c, robot.wheel_width))
    nose = se2.apply(T, np.array([[0.0, 0.0], [robot.a + robot.c, 0.0]]))
    return RobotOutline(foot, wheels, nose)


def sheet_outline(sheet_size: ArrayLike, T_desk_sheet: ArrayLike) -> FloatArray:
    """Corners (4, 2) of the sheet at ``T_desk_sheet``, in geometry.CORNER_NAMES order [m]."""
    return geometry.rectangle_corners(T_desk_sheet, sheet_size)


def sheet_axis_mark(sheet_size: ArrayLike, T_desk_sheet: ArrayLike) -> FloatArray:
    """A strip (4, 2) along the sheet's +x edge, a twelfth of its length deep [m].

    It shows which way the sheet is turned, which a rectangle alone leaves ambiguous by pi.
    """
    lx, ly = (float(v) for v in np.asarray(sheet_size, dtype=float))
    hx, hy, d = 0.5 * lx, 0.5 * ly, lx / 12.0
    local = np.array([[hx, hy], [hx - d, hy], [hx - d, -hy], [hx, -hy]])
    return se2.apply(se2.as_pose(T_desk_sheet), local)


def interpolate_poses(times: ArrayLike, poses: ArrayLike, t: ArrayLike) -> FloatArray:
    """Poses at times ``t`` [s] along the geodesic of SE(2) between neighbouring samples.

    Between two samples the simulated robot moves with one constant body twist (samples include
    every segment boundary), which is exactly a geodesic ``T_i * exp(s * log(T_i^-1 T_i+1))``;
    so this returns the simulated poses, not an approximation, when the turn between samples is
    below pi. Times outside the samples are clamped to the first or last sample.
    """
    ts = np.asarray(times, dtype=float)
    P = se2.as_pose(poses)
    tq = np.clip(np.asarray(t, dtype=float), ts[0], ts[-1])
    if ts.size == 1:
        return np.broadcast_to(P[0], (*tq.shape, 3)).copy()
    i = np.clip(np.searchsorted(ts, tq, side="right") - 1, 0, ts.size - 2)
    span = ts[i + 1] - ts[i]
    s = np.where(span > 0, (tq - ts[i]) / np.where(span > 0, span, 1.0), 0.0)
    rel = se2.relative(P[i], P[i + 1])
    xi = se2.log(rel)
    return se2.compose(P[i], se2.exp(xi * s[..., None]))


def interpolate_values(times: ArrayLike, values: ArrayLike, t: ArrayLike) -> FloatArray:
    """Columns of ``values`` (N, K) at times ``t``, linear between samples (clearances).

    Infinite columns (no obstacles) stay infinite.
    """
    ts = np.asarray(times, dtype=float)
    V = np.asarray(values, dtype=float)
    tq = np.clip(np.asarray(t, dtype=float), ts[0], ts[-1])
    if ts.size == 1:
        return np.broadcast_to(V[0], (*tq.shape, V.shape[1])).copy()
    i = np.clip(np.searchsorted(ts, tq, side="right") - 1, 0, ts.size - 2)
    span = ts[i + 1] - ts[i]
    s = np.where(span > 0, (tq - ts[i]) / np.where(span > 0, span, 1.0), 0.0)[..., None]
    a, b = V[i], V[i + 1]
    with np.errstate(invalid="ignore"):
        out = a + s * (b - a)
    return np.where(np.isinf(a) & (a == b), a, out)


def segment_at(starts: ArrayLike, t: float) -> int:
    """Index of the segment running at time ``t`` [s] given the segments' start times."""
    t0 = np.asarray(starts, dtype=float)
    return int(np.clip(np.searchsorted(t0, t, side="right") - 1, 0, max(t0.size - 1, 0)))


def motion_bounds(points: ArrayLike, margin: float, limit: ArrayLike | None = None) -> FloatArray:
    """Bounding box ``[xmin, xmax, ymin, ymax]`` [m] of ``points`` (..., 2) grown by ``margin``.

    With ``limit`` (a box of the same form, the desk) the result is cut to it.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    box = np.array(
        [
            P[:, 0].min() - margin,
            P[:, 0].max() + margin,
            P[:, 1].min() - margin,
            P[:, 1].max() + margin,
        ]
    )
    if limit is not None:
        lim = np.asarray(limit, dtype=float)
        box = np.array(
            [max(box[0], lim[0]), min(box[1], lim[1]), max(box[2], lim[2]), min(box[3], lim[3])]
        )
    return box


def interpolate_state(
    times: ArrayLike, T_desk_robot: ArrayLike, T_sheet_robot: ArrayLike, t: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(T_desk_robot, T_sheet_robot, T_desk_sheet) at times ``t`` [s] from sampled states.

    The robot's pose on the desk and on the sheet each move with a constant twist between
    samples, so each is interpolated along its geodesic (:func:`interpolate_poses`); the sheet's
    pose follows from them as ``T_desk_robot * inverse(T_sheet_robot)`` (it does not move along
    a geodesic itself).
    """
    T = interpolate_poses(times, T_desk_robot, t)
    S = interpolate_poses(times, T_sheet_robot, t)
    return T, S, se2.compose(T, se2.inverse(S))


#: [m/s] slip slower than this is not marked (rounding-level creep of sticking contacts).
SLIP_MARK_MIN = 5e-4
#: [m/s] slip speed at the top of the slip colour scale.
SLIP_MARK_MAX = 0.02
#: Colour of the ideal model's ghost beside a friction run.
IDEAL_GHOST_COLOUR = "#9467bd"


def slip_marks(
    robot: Robot, T_desk_robot: ArrayLike, slip_speed: ArrayLike | None, threshold: float = 0.0
) -> FloatArray:
    """Where wheels slipped: rows ``(x, y, speed, wheel)`` [m, m, m/s, 1..4], desk frame.

    ``slip_speed`` is a trajectory's (N, 5) slip speeds (wheels 1..4, then the sheet); a mark is
    the wheel's contact point at each sample where its slip speed exceeds ``threshold``
    (default :data:`SLIP_MARK_MIN`). Empty (0, 4) for a run without slip data.
    """
    if slip_speed is None:
        return np.zeros((0, 4))
    th = SLIP_MARK_MIN if threshold <= 0 else threshold
    T = se2.as_pose(T_desk_robot)
    V = np.asarray(slip_speed, dtype=float)[:, :4]
    P = se2.apply(T[:, None, :], robot.wheel_positions())  # (N, 4, 2)
    i, k = np.nonzero(V > th)
    return np.column_stack([P[i, k, 0], P[i, k, 1], V[i, k], k + 1.0])
