"""Constraints of dual-differential-drive mode as signed clearances (KINEMATICS.md §5).

A clearance is in metres: positive = satisfied with that much room, negative = violated with that
depth. Every function broadcasts over a batch of states ``T_desk_robot`` (..., 3),
``T_sheet_robot`` (..., 3). Which constraint depends on what (ARCHITECTURE.md): hands on / feet off
the sheet depend on the shape ``T_sheet_robot`` only; wheels on the desk and the robot clear of
obstacles on ``T_desk_robot``; the sheet on the desk and clear of obstacles on both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import geometry, se2
from mobipulator.kinematics import desk_sheet
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray
from mobipulator.world import World


@dataclass(frozen=True)
class ConstraintInfo:
    """What a constraint is: its name, the wheel it concerns (or None) and a description."""

    name: str
    wheel: int | None
    description: str


CONSTRAINTS: tuple[ConstraintInfo, ...] = (
    ConstraintInfo("hand_on_sheet_1", 1, "hand 1 (front-left) inside the sheet"),
    ConstraintInfo("hand_on_sheet_2", 2, "hand 2 (front-right) inside the sheet"),
    ConstraintInfo("foot_off_sheet_3", 3, "foot 3 (rear-left) outside the sheet"),
    ConstraintInfo("foot_off_sheet_4", 4, "foot 4 (rear-right) outside the sheet"),
    ConstraintInfo("wheel_on_desk_1", 1, "wheel 1 on the desk"),
    ConstraintInfo("wheel_on_desk_2", 2, "wheel 2 on the desk"),
    ConstraintInfo("wheel_on_desk_3", 3, "wheel 3 on the desk"),
    ConstraintInfo("wheel_on_desk_4", 4, "wheel 4 on the desk"),
    ConstraintInfo("sheet_on_desk", None, "every corner of the sheet on the desk"),
    ConstraintInfo("robot_clear_of_obstacles", None, "robot footprint clear of every obstacle"),
    ConstraintInfo("sheet_clear_of_obstacles", None, "sheet clear of every obstacle"),
)
CONSTRAINT_NAMES: tuple[str, ...] = tuple(c.name for c in CONSTRAINTS)
CONSTRAINT_INDEX = {c.name: i for i, c in enumerate(CONSTRAINTS)}


def clearance_matrix(
    world: World, robot: Robot, T_desk_robot: ArrayLike, T_sheet_robot: ArrayLike
) -> FloatArray:
    """All clearances, shape (..., len(CONSTRAINTS)), in the order of :data:`CONSTRAINTS` [m].

    Obstacle clearances are +inf when there are no obstacles.
    """
    T = se2.as_pose(T_desk_robot)
    S = se2.as_pose(T_sheet_robot)
    T, S = np.broadcast_arrays(T, S)
    m = world.margins
    half_w = 0.5 * robot.wheel_width
    wheels_R = robot.wheel_positions()  # (4, 2)
    wheels_P = se2.apply(S[..., None, :], wheels_R)  # (..., 4, 2) in the sheet frame
    inside_sheet = geometry.inside_box(wheels_P, world.sheet_half_extent)
    hands = inside_sheet[..., :2] - half_w - m.hands
    feet = -inside_sheet[..., 2:] - half_w - m.feet
    wheels_U = se2.apply(T[..., None, :], wheels_R)
    on_desk = geometry.inside_desk(wheels_U, world.desk_size) - half_w - m.desk
    T_desk_sheet = desk_sheet(T, S)
    corners = geometry.rectangle_corners(T_desk_sheet, world.sheet_size)
    sheet_on = geometry.inside_desk(corners, world.desk_size).min(-1) - m.sheet
    if world.obstacles:
        fp = robot.footprint()  # a rectangle centred on R: 2 hx x 2 hy
        fp_size = 2.0 * fp[0]
        sheet_size = world.sheet_size
        robot_obs = np.min(
            [geometry.rectangle_clearance(T, fp_size, ob) for ob in world.obstacles], 0
        )
        sheet_obs = np.min(
            [geometry.rectangle_clearance(T_desk_sheet, sheet_size, ob) for ob in world.obstacles],
            0,
        )
        robot_obs = robot_obs - m.obstacles
        sheet_obs = sheet_obs - m.obstacles
    else:
        robot_obs = np.full(T.shape[:-1], np.inf)
        sheet_obs = np.full(T.shape[:-1], np.inf)
    return np.concatenate(
        [hands, feet, on_desk, sheet_on[..., None], robot_obs[..., None], sheet_obs[..., None]], -1
    )


def clearances(
    world: World, robot: Robot, T_desk_robot: ArrayLike, T_sheet_robot: ArrayLike
) -> dict[str, FloatArray]:
    """All clearances by constraint name [m]."""
    M = clearance_matrix(world, robot, T_desk_robot, T_sheet_robot)
    return {name: M[..., i] for i, name in enumerate(CONSTRAINT_NAMES)}


def violated(
    world: World, robot: Robot, T_desk_robot: ArrayLike, T_sheet_robot: ArrayLike
) -> list[ConstraintInfo]:
    """Constraints with a negative clearance at one state, in the order of :data:`CONSTRAINTS`."""
    M = clearance_matrix(world, robot, T_desk_robot, T_sheet_robot)
    return [c for c, v in zip(CONSTRAINTS, M, strict=True) if v < 0.0]


def is_valid(
    world: World, robot: Robot, T_desk_robot: ArrayLike, T_sheet_robot: ArrayLike
) -> np.ndarray:
    """True where every clearance is >= 0."""
    return np.asarray(clearance_matrix(world, robot, T_desk_robot, T_sheet_robot).min(-1) >= 0.0)


# --------------------------------------------------------------------------------------------
# The seed paper's two control-switch triggers (Figs. 3 and 6)


@dataclass(frozen=True)
class Trigger:
    """A control-switch trigger that fired (or its clearance, when asked for all).

    Attributes:
        kind: "hand_at_corner" (Fig. 3) or "hand_and_foot_at_edge" (Fig. 6).
        wheels: the hand, or the hand and the foot.
        where: corner name (geometry.CORNER_NAMES) or edge name (geometry.EDGE_NAMES), in the
            sheet's own axes.
        clearance: [m]; negative = the trigger has fired, by that much.
    """

    kind: str
    wheels: tuple[int, ...]
    where: str
    clearance: float


def _edge_clearances(world: World, robot: Robot, T_sheet_robot: ArrayLike) -> FloatArray:
    """Clearances (4 wheels, 4 edges) of each wheel to each sheet edge line [m].

    Hands: distance inside the edge minus half the wheel width and the hand margin. Feet: distance
    to the edge segment (they live outside) minus half the wheel width and the foot margin.
    """
    S = se2.as_pose(T_sheet_robot)
    P = se2.apply(S, robot.wheel_positions())  # (4, 2)
    h = world.sheet_half_extent
    half_w = 0.5 * robot.wheel_width
    out = np.empty((4, 4))
    out[:2] = geometry.edge_distances(P[:2], h) - half_w - world.margins.hands
    hx, hy = h
    corners = np.array([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    # Edge k of EDGE_NAMES runs from corners[k] to corners[k + 1].
    for k in range(4):
        a, b = corners[k], corners[k + 1]
        ab = b - a
        for j in (2, 3):
            t = np.clip(np.dot(P[j] - a, ab) / np.dot(ab, ab), 0.0, 1.0)
            out[j, k] = np.linalg.norm(P[j] - (a + t * ab)) - half_w - world.margins.feet
    return out


def switch_triggers(
    world: World,
    robot: Robot,
    T_sheet_robot: ArrayLike,
    threshold: float = 0.0,
    fired_only: bool = True,
) -> list[Trigger]:
    """The paper's control-switch triggers at one shape, as signed clearances.

    A hand is *at a corner* when its clearances to both edges meeting there are within
    ``threshold`` [m]; a hand and a foot are *at the same edge* when both are within ``threshold``
    of that edge. Each trigger's clearance is ``max(the two clearances) - threshold``; with
    ``fired_only`` only those <= 0 are returned, most deeply fired first.
    """
    E = _edge_clearances(world, robot, T_sheet_robot)
    out: list[Trigger] = []
    for hand in (1, 2):
        for k, corner in enumerate(geometry.CORNER_NAMES):
            c = max(E[hand - 1, k], E[hand - 1, (k + 1) % 4]) - threshold
            out.append(Trigger("hand_at_corner", (hand,), corner, float(c)))
        for foot in (3, 4):
            for k, edge in enumerate(geometry.EDGE_NAMES):
                c = max(E[hand - 1, k], E[foot - 1, k]) - threshold
                out.append(Trigger("hand_and_foot_at_edge", (hand, foot), edge, float(c)))
    if fired_only:
        out = [t for t in out if t.clearance <= 0.0]
    return sorted(out, key=lambda t: t.clearance)
