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
#: The first four columns of :func:`clearance_matrix` are the *contact* constraints of the
#: segment's mode (mobipulator.schedule.MODES): which wheels rest on the sheet and which on the
#: desk. In dual mode they are the first four of :data:`CONSTRAINTS`; in side-drag mode
#: (KINEMATICS.md §7, reading A) these, wheels 2, 4 on the sheet and 1, 3 off it; null-space
#: segments have none (every wheel rolls without slip on either surface).
SIDE_DRAG_CONTACTS: tuple[ConstraintInfo, ...] = (
    ConstraintInfo("side_drag_on_sheet_2", 2, "wheel 2 (front-right) inside the sheet (side drag)"),
    ConstraintInfo("side_drag_on_sheet_4", 4, "wheel 4 (rear-right) inside the sheet (side drag)"),
    ConstraintInfo(
        "side_drag_off_sheet_1", 1, "wheel 1 (front-left) outside the sheet (side drag)"
    ),
    ConstraintInfo("side_drag_off_sheet_3", 3, "wheel 3 (rear-left) outside the sheet (side drag)"),
)


def constraint_info(index: int, mode: object = 0) -> ConstraintInfo:
    """What column ``index`` of :func:`clearance_matrix` is for a state in ``mode`` (name or
    code, mobipulator.kinematics.mode_code)."""
    from mobipulator.kinematics import SIDE_DRAG_MODE, mode_code

    if mode_code(mode) == SIDE_DRAG_MODE and index < 4:
        return SIDE_DRAG_CONTACTS[index]
    return CONSTRAINTS[index]


CONSTRAINT_NAMES: tuple[str, ...] = tuple(c.name for c in CONSTRAINTS)
CONSTRAINT_INDEX = {c.name: i for i, c in enumerate(CONSTRAINTS)}


def worst_constraint(clearances: ArrayLike) -> tuple[ConstraintInfo, float]:
    """The constraint with the smallest clearance in one state's row of
    :func:`clearance_matrix`, and that clearance [m]."""
    row = np.asarray(clearances, dtype=float).reshape(-1)
    i = int(np.argmin(row))
    return CONSTRAINTS[i], float(row[i])


def violation_text(info: ConstraintInfo, clearance: float) -> str:
    """One wording for a broken constraint in every report: ``hand 1 (front-left) inside the
    sheet fails by 0.0123 m (constraint hand_on_sheet_1)``."""
    return f"{info.description} fails by {-clearance:.4f} m (constraint {info.name})"


def clearance_matrix(
    world: World,
    robot: Robot,
    T_desk_robot: ArrayLike,
    T_sheet_robot: ArrayLike,
    mode: ArrayLike | None = None,
) -> FloatArray:
    """All clearances, shape (..., len(CONSTRAINTS)), in the order of :data:`CONSTRAINTS` [m].

    Obstacle clearances are +inf when there are no obstacles. ``mode`` (mode codes, broadcast
    over the states; default dual) selects the contact constraints of the first four columns
    (:data:`SIDE_DRAG_CONTACTS`; +inf for null-space states).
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
    if mode is not None and np.any(np.asarray(mode) != 0):
        codes = np.broadcast_to(np.asarray(mode), T.shape[:-1])[..., None]
        side_on = inside_sheet[..., [1, 3]] - half_w - m.hands
        side_off = -inside_sheet[..., [0, 2]] - half_w - m.feet
        hands = np.where(codes == 1, side_on, np.where(codes == 2, np.inf, hands))
        feet = np.where(codes == 1, side_off, np.where(codes == 2, np.inf, feet))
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
# Where a clearance is attained


@dataclass(frozen=True)
class Witness:
    """Where one constraint's clearance is attained, at a state or a batch of states (...).

    Attributes:
        constraint: index into :data:`CONSTRAINTS`.
        clearance: (...) [m], the constraint's clearance, as :func:`clearance_matrix` gives it.
        point_desk: (..., 2) [m], desk frame: the point the clearance is measured at. Hands,
            feet and wheels on the desk: the wheel's contact point. Sheet on the desk: the sheet
            corner nearest to (or furthest past) the desk's edge. Obstacles: the point of the
            robot footprint or of the sheet nearest to the obstacle when clear of it, the
            deepest point of the overlap when not. NaN when there are no obstacles.
        boundary_desk: (..., 2) [m], desk frame: the nearest point of the boundary the
            clearance is measured to (the sheet's edge, the desk's edge, the obstacle's
            boundary; for an overlap with an obstacle's vertex inside the body, the body's own
            boundary). ``|point_desk - boundary_desk|`` is the distance before half the wheel
            width and the margin are taken off.
        obstacle: (...) index into ``world.obstacles`` of the nearest (or deepest) obstacle;
            -1 for the other constraints and when there are no obstacles.
        corner: (...) index into :data:`mobipulator.geometry.CORNER_NAMES` of the sheet corner
            (sheet_on_desk); -1 for the other constraints.
    """

    constraint: int
    clearance: FloatArray
    point_desk: FloatArray
    boundary_desk: FloatArray
    obstacle: np.ndarray
    corner: np.ndarray


def witness(
    world: World,
    robot: Robot,
    T_desk_robot: ArrayLike,
    T_sheet_robot: ArrayLike,
    constraint_index: int,
    mode: object = 0,
) -> Witness:
    """Where constraint ``constraint_index`` (of :data:`CONSTRAINTS`, or of the contact
    constraints of ``mode``, :func:`constraint_info`) is attained; see :class:`Witness`.
    Broadcasts over states (..., 3) like :func:`clearance_matrix`.

    Costlier than the clearance alone (the obstacle terms keep the points of every vertex-edge
    pair and every edge crossing): meant for events, not for every state of a search.
    """
    if not (0 <= constraint_index < len(CONSTRAINTS)):
        from mobipulator.errors import InvalidValueError

        raise InvalidValueError(
            "constraint_index", constraint_index, f"an integer in [0, {len(CONSTRAINTS) - 1}]"
        )
    T = se2.as_pose(T_desk_robot)
    S = se2.as_pose(T_sheet_robot)
    T, S = np.broadcast_arrays(T, S)
    batch = T.shape[:-1]
    m = world.margins
    half_w = 0.5 * robot.wheel_width
    none = np.full(batch, -1)
    info = constraint_info(constraint_index, mode)
    if info.wheel is not None:
        p_R = robot.wheel_positions()[info.wheel - 1]
        p_U = se2.apply(T, p_R)
        if info.name.startswith("wheel_on_desk"):
            c = geometry.inside_desk(p_U, world.desk_size) - half_w - m.desk
            b_U = geometry.nearest_on_desk_boundary(p_U, world.desk_size)
        else:
            h = world.sheet_half_extent
            p_P = se2.apply(S, p_R)
            inside = geometry.inside_box(p_P, h)
            if info.name.startswith(("hand", "side_drag_on")):
                c = inside - half_w - m.hands
            else:
                c = -inside - half_w - m.feet
            # The sheet's frame in the desk's, so that the sheet's edge point maps to the desk.
            b_U = se2.apply(desk_sheet(T, S), geometry.nearest_on_box_boundary(p_P, h))
        return Witness(constraint_index, c, p_U, b_U, none, none)
    T_desk_sheet = desk_sheet(T, S)
    if info.name == "sheet_on_desk":
        corners = geometry.rectangle_corners(T_desk_sheet, world.sheet_size)  # (..., 4, 2)
        sd = geometry.inside_desk(corners, world.desk_size)
        k = np.argmin(sd, -1)
        p_U = np.take_along_axis(corners, k[..., None, None], -2)[..., 0, :]
        c = np.take_along_axis(sd, k[..., None], -1)[..., 0] - m.sheet
        b_U = geometry.nearest_on_desk_boundary(p_U, world.desk_size)
        return Witness(constraint_index, c, p_U, b_U, none, k)
    if not world.obstacles:
        nan = np.full((*batch, 2), np.nan)
        return Witness(constraint_index, np.full(batch, np.inf), nan, nan.copy(), none, none)
    if info.name == "robot_clear_of_obstacles":
        pose, size = T, 2.0 * robot.footprint()[0]
    else:
        pose, size = T_desk_sheet, np.asarray(world.sheet_size, dtype=float)
    # The nearest obstacle by the (cheaper) clearance itself; the points for that one alone.
    C = np.stack([geometry.rectangle_clearance(pose, size, ob) for ob in world.obstacles], -1)
    j = np.argmin(C, -1)
    body = geometry.rectangle_corners(pose, size)  # (..., 4, 2)
    c = np.empty(batch)
    p_U = np.empty((*batch, 2))
    b_U = np.empty((*batch, 2))
    for k in np.unique(j):
        sel = j == k
        c[sel], p_U[sel], b_U[sel] = geometry.polygon_witness(body[sel], world.obstacles[k])
    c = c - m.obstacles
    return Witness(constraint_index, c, p_U, b_U, j, none)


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
