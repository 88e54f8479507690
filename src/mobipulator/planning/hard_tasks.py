"""Seeded hard planning tasks, made independently of the planner's move set (benchmarks, tests).

:mod:`mobipulator.planning.search_tasks` makes tasks from a random walk of the search planner's own
carries and regrasps, so they are easy for it by construction. The tasks here are made the hard
way: start and goal are drawn directly (a sheet pose on the desk and *any* valid standing of the
robot on the sheet: any depth, lateral offset and tilt), in the categories of issue 13:

- ``long``: long carries (sheet centre moved >= 0.4 m) with a 90-180 degree turn;
- ``corner2``: the sheet's goal 1-2 cm from two desk edges (its bounding box, nearly square to
  the desk), start anywhere;
- ``clutter``: 3-6 box obstacles of 4-12 cm placed at random, clear of the start and leaving the
  goal some valid standing of the robot;
- ``small``: a 0.5 x 0.4 m desk with an A4 or A5 sheet, start and goal anywhere;
- ``clutter-narrow``: a 1.1-1.2 x 0.75-0.8 m desk, a carry of 0.4-0.7 m turning by up to 90
  degrees, 3-6 boxes and triangles of 5-15 cm of which half stand near the straight line from
  start to goal (narrow passages) and one or two 0.5-2 cm from the sheet's goal, placed until the
  robot's best standing at the goal has at most 2 cm of room;
- ``cramped-halfturn``: a desk 2-9 cm deeper and 10-25 cm wider than the A4 sheet's diagonal
  (A5 on a quarter of them), the sheet turned by 135-180 degrees between start and goal;
- ``small-witness``: the 0.5 x 0.4 m desks, but feasible by construction: the goal state is drawn, a
  random walk of 6 segments of a move set wider than the planner's (carries of 3-12 cm on arcs of
  radius ``b``, 6 or 10 cm, turns in place by 20-90 degrees, hand pivots, hand slides, null-space
  slides) that moves the sheet by >= 4 cm or >= 30 degrees,
  each checked with the certified motion validator, runs from it, and its end is the start. The
  reversed walk is the *witness* plan.

Only the witness tasks are known to be feasible; the others may contain infeasible ones (the
benchmark reports the planner's INFEASIBLE verdicts, which are proofs, separately).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.geometry import SHEET_PRESETS, rectangle_clearance, rectangle_corners
from mobipulator.kinematics import desk_sheet
from mobipulator.planning.grasps import random_standings
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.primitives import carry, hand_pivot, hand_slide, null_slide, reverse, run
from mobipulator.robot import DEFAULT_ROBOT, Robot
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.se2 import FloatArray
from mobipulator.world import World

#: New categories are appended: a category's index seeds its tasks.
HARD_CATEGORIES = (
    "long",
    "corner2",
    "clutter",
    "small",
    "small-witness",
    "clutter-narrow",
    "cramped-halfturn",
)
#: The desk of the small categories [m].
SMALL_DESK = (0.5, 0.4)


@dataclass(frozen=True)
class HardTask:
    """A generated task: scenario, category, sheet preset and (witness tasks only) a valid plan."""

    scenario: Scenario
    category: str
    sheet: str
    witness: Plan | None


def sheet_pose(
    rng: np.random.Generator, desk: FloatArray, size: FloatArray, theta: float | None = None
) -> FloatArray:
    """A sheet pose with the whole sheet on the desk (uniform position, given or uniform angle)."""
    th = float(rng.uniform(-math.pi, math.pi)) if theta is None else float(se2.wrap_angle(theta))
    c = rectangle_corners(np.array([0.0, 0.0, th]), size)
    lo, hi = -c.min(0), c.max(0)
    x = rng.uniform(lo[0], desk[0] - hi[0]) if desk[0] > lo[0] + hi[0] else 0.5 * desk[0]
    y = rng.uniform(lo[1], desk[1] - hi[1]) if desk[1] > lo[1] + hi[1] else 0.5 * desk[1]
    return np.array([x, y, th])


def valid_standing(
    rng: np.random.Generator, robot: Robot, world: World, P: FloatArray, tries: int = 400
) -> tuple[FloatArray, FloatArray] | None:
    """A random valid state ``(T_desk_robot, T_sheet_robot)`` with the sheet at ``P``, or None."""
    S = random_standings(rng, robot, world.sheet_half_extent, tries, world.margins)
    T = se2.compose(P, S)
    ok = np.flatnonzero(clearance_matrix(world, robot, T, S).min(-1) >= 0.0)
    if ok.size == 0:
        return None
    i = int(rng.choice(ok))
    return T[i], S[i]


def _box(rng: np.random.Generator, desk: FloatArray) -> FloatArray:
    hw = rng.uniform(0.02, 0.06, size=2)
    c = rng.uniform([0.0, 0.0], desk)
    local = np.array([[hw[0], hw[1]], [-hw[0], hw[1]], [-hw[0], -hw[1]], [hw[0], -hw[1]]])
    return se2.apply(np.array([c[0], c[1], rng.uniform(0, math.pi)]), local)


def _triangle(rng: np.random.Generator, centre: FloatArray, size: float) -> FloatArray:
    """A triangle of about ``size`` [m] across (counter-clockwise vertices) about ``centre``."""
    ang = np.sort(rng.uniform(0.0, 2 * math.pi, 3))
    while np.max(np.diff(np.r_[ang, ang[0] + 2 * math.pi])) > 0.8 * 2 * math.pi:
        ang = np.sort(rng.uniform(0.0, 2 * math.pi, 3))  # not a sliver
    r = 0.5 * size * rng.uniform(0.7, 1.0, 3)
    return np.c_[centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang)]


def _obstacle(rng: np.random.Generator, centre: FloatArray) -> FloatArray:
    """A box or a triangle of 5-15 cm about ``centre`` [m]."""
    size = float(rng.uniform(0.05, 0.15))
    if rng.random() < 0.5:
        return _triangle(rng, centre, size)
    hw = 0.5 * size * rng.uniform(0.5, 1.0, 2)
    local = np.array([[hw[0], hw[1]], [-hw[0], hw[1]], [-hw[0], -hw[1]], [hw[0], -hw[1]]])
    return se2.apply(np.array([centre[0], centre[1], rng.uniform(0, math.pi)]), local)


def goal_room(
    rng: np.random.Generator, robot: Robot, world: World, P: FloatArray, tries: int = 400
) -> float:
    """[m] the largest least clearance over ``tries`` random standings with the sheet at ``P``
    (negative: none of them is valid)."""
    S = random_standings(rng, robot, world.sheet_half_extent, tries, world.margins)
    return float(clearance_matrix(world, robot, se2.compose(P, S), S).min(-1).max())


def _scenario(
    name: str,
    robot: Robot,
    world: World,
    start: tuple[FloatArray, FloatArray],
    goal_sheet: FloatArray,
    description: str,
) -> Scenario:
    T0, S0 = start
    return Scenario(
        name=name,
        robot=robot,
        world=world,
        robot_start=se2.wrap_pose(T0),
        sheet_start=se2.wrap_pose(desk_sheet(T0, S0)),
        sheet_goal=se2.wrap_pose(goal_sheet),
        tolerance=(0.005, math.radians(2.0)),
        description=description,
    )


def _walk_moves(rng: np.random.Generator, robot: Robot, wheel: float) -> list[tuple[Segment, ...]]:
    """Candidate single moves of the witness walk's wider move set."""
    sg = float(rng.choice([-1.0, 1.0]))
    out: list[tuple[Segment, ...]] = []
    for _ in range(3):
        r = float(rng.choice([robot.b, 0.06, 0.10]))
        kind = str(rng.choice(["L", "S", "R"]))
        out.append((carry(robot, kind, sg * float(rng.uniform(0.03, 0.12)), r, wheel),))
        sg = -sg
    ang = sg * math.radians(float(rng.uniform(20, 90)))
    w = math.copysign(wheel, ang)  # turn in place: feet opposite, the sheet carried rigidly
    rate = robot.c * wheel / robot.b
    out.append((Segment(np.array([0.0, 0.0, -w, w]), abs(ang) / rate, "turn in place"),))
    out.append((hand_pivot(robot, -sg * math.radians(float(rng.uniform(5, 30))), wheel),))
    out.append((hand_slide(robot, sg * float(rng.uniform(0.005, 0.03)), wheel),))
    out.append((null_slide(robot, -sg * float(rng.uniform(0.005, 0.03)), wheel),))
    return out


def _witness_walk(
    rng: np.random.Generator, robot: Robot, world: World, T: FloatArray, S: FloatArray
) -> tuple[FloatArray, FloatArray, list[Segment]] | None:
    checker = MotionChecker(world, robot, backend="numpy")  # the tasks of every version
    wheel = robot.max_wheel_speed
    segs: list[Segment] = []
    for _ in range(60):
        if len(segs) >= 6:
            return T, S, segs
        moves = _walk_moves(rng, robot, wheel)
        ok = np.flatnonzero(checker.check([Candidate(T, S, m) for m in moves]))
        if ok.size == 0:
            continue
        m = moves[int(rng.choice(ok))]
        T, S = run(robot, T, S, m)
        segs.extend(m)
    return None


def hard_task(seed: int, category: str, robot: Robot = DEFAULT_ROBOT) -> HardTask:
    """A task of ``category`` (one of :data:`HARD_CATEGORIES`) made from ``seed``."""
    if category not in HARD_CATEGORIES:
        raise ValueError(f"category must be one of {HARD_CATEGORIES}, got {category!r}")
    rng = np.random.default_rng([seed, 13, HARD_CATEGORIES.index(category)])
    name = f"{category}-{seed}"
    for _ in range(500):
        small = category.startswith("small")
        sheet = str(rng.choice(["A4", "A5"] if small else list(SHEET_PRESETS)))
        if category == "cramped-halfturn":
            sheet = "A5" if rng.random() < 0.25 else "A4"
        size = np.array(SHEET_PRESETS[sheet])
        if small:
            desk = np.array(SMALL_DESK)
        elif category == "long":
            desk = np.array([rng.uniform(1.0, 1.2), rng.uniform(0.7, 0.8)])
        else:
            desk = np.array([rng.uniform(0.8, 1.1), rng.uniform(0.6, 0.8)])
        world = World(desk, size)
        desc = f"hard {category} task (seed {seed}, {sheet}, desk {desk[0]:.2f} x {desk[1]:.2f} m)"
        if category == "small-witness":
            P = sheet_pose(rng, desk, size)
            goal = valid_standing(rng, robot, world, P)
            if goal is None:
                continue
            walk = _witness_walk(rng, robot, world, *goal)
            if walk is None:
                continue
            T0, S0, segs = walk
            dpos, dth = se2.distance(desk_sheet(T0, S0), P)
            if float(dpos) < 0.04 and float(dth) < math.radians(30.0):
                continue
            sc = _scenario(name, robot, world, (T0, S0), P, desc)
            return HardTask(sc, category, sheet, Plan(robot, reverse(segs), {"planner": "witness"}))
        if category in ("clutter-narrow", "cramped-halfturn"):
            made = _new_kind(rng, robot, category, sheet)
            if made is None:
                continue
            world, made_start, P_goal = made
            desc = (
                f"hard {category} task (seed {seed}, {sheet}, desk {world.desk_size[0]:.2f} x "
                f"{world.desk_size[1]:.2f} m)"
            )
            return HardTask(
                _scenario(name, robot, world, made_start, P_goal, desc), category, sheet, None
            )
        if category == "corner2":
            th = float(rng.integers(4)) * 0.5 * math.pi + rng.uniform(-0.1, 0.1)
            c = rectangle_corners(np.array([0.0, 0.0, th]), size)
            lo, hi = -c.min(0), c.max(0)
            gap = rng.uniform(0.01, 0.02, size=2)
            x = lo[0] + gap[0] if rng.random() < 0.5 else desk[0] - hi[0] - gap[0]
            y = lo[1] + gap[1] if rng.random() < 0.5 else desk[1] - hi[1] - gap[1]
            P_goal = np.array([x, y, th])
        else:
            P_goal = sheet_pose(rng, desk, size)
        P_start = sheet_pose(rng, desk, size)
        if category == "long":
            turn = float(rng.uniform(0.5 * math.pi, math.pi)) * float(rng.choice([-1.0, 1.0]))
            P_goal = sheet_pose(rng, desk, size, float(P_start[2]) + turn)
            if np.hypot(*(P_goal[:2] - P_start[:2])) < 0.4:
                continue
        start = valid_standing(rng, robot, world, P_start)
        if start is None or valid_standing(rng, robot, world, P_goal) is None:
            continue
        if category == "clutter":
            cluttered = _clutter(rng, robot, world, start, P_goal, int(rng.integers(3, 7)))
            if cluttered is None:
                continue
            world = cluttered
        return HardTask(_scenario(name, robot, world, start, P_goal, desc), category, sheet, None)
    raise RuntimeError(f"no {category} task found for seed {seed}")


def _clutter(
    rng: np.random.Generator,
    robot: Robot,
    world: World,
    start: tuple[FloatArray, FloatArray],
    P_goal: FloatArray,
    count: int,
) -> World | None:
    """``count`` boxes clear (by 1 cm) of the start state and of the sheet at its goal, such that
    the goal keeps a valid standing of the robot; None when they do not fit."""
    T0, S0 = start
    P0 = desk_sheet(T0, S0)
    fp = 2.0 * robot.footprint()[0]
    boxes: list[FloatArray] = []
    for _ in range(100):
        if len(boxes) >= count:
            break
        box = _box(rng, world.desk_size)
        gaps = [
            rectangle_clearance(T0, fp, box),
            rectangle_clearance(P0, world.sheet_size, box),
            rectangle_clearance(P_goal, world.sheet_size, box),
        ]
        if min(float(g) for g in gaps) < world.margins.obstacles + 0.01:
            continue
        trial = World(world.desk_size, world.sheet_size, (*boxes, box), world.margins)
        if valid_standing(rng, robot, trial, P_goal) is None:
            continue
        boxes.append(box)
    if len(boxes) < count:
        return None
    return World(world.desk_size, world.sheet_size, tuple(boxes), world.margins)


def _new_kind(
    rng: np.random.Generator, robot: Robot, category: str, sheet: str
) -> tuple[World, tuple[FloatArray, FloatArray], FloatArray] | None:
    """(world, start state, sheet goal) of a ``clutter-narrow`` or ``cramped-halfturn`` task,
    or None when this draw does not make one."""
    size = np.array(SHEET_PRESETS[sheet])
    if category == "cramped-halfturn":
        diag = float(np.hypot(*SHEET_PRESETS["A4"]))
        desk = np.array([diag + rng.uniform(0.10, 0.25), diag + rng.uniform(0.02, 0.09)])
        world = World(desk, size)
        P_start = sheet_pose(rng, desk, size)
        turn = float(rng.uniform(0.75 * math.pi, math.pi)) * float(rng.choice([-1.0, 1.0]))
        P_goal = sheet_pose(rng, desk, size, float(P_start[2]) + turn)
        start = valid_standing(rng, robot, world, P_start)
        if start is None or valid_standing(rng, robot, world, P_goal) is None:
            return None
        return world, start, P_goal
    desk = np.array([rng.uniform(1.1, 1.2), rng.uniform(0.75, 0.8)])
    world = World(desk, size)
    P_start = sheet_pose(rng, desk, size)
    turn = float(rng.uniform(-0.5 * math.pi, 0.5 * math.pi))
    P_goal = sheet_pose(rng, desk, size, float(P_start[2]) + turn)
    if not 0.4 <= float(np.hypot(*(P_goal[:2] - P_start[:2]))) <= 0.7:
        return None
    start = valid_standing(rng, robot, world, P_start)
    if start is None or valid_standing(rng, robot, world, P_goal) is None:
        return None
    T0, S0 = start
    fp = 2.0 * robot.footprint()[0]
    count = int(rng.integers(3, 7))
    n_pinch = 1 + int(rng.random() < 0.5)
    boxes: list[FloatArray] = []
    gap_lo = world.margins.obstacles + 0.005
    for _ in range(300):
        if len(boxes) >= count:
            break
        pinch = len(boxes) < n_pinch
        if pinch:
            # Beside the goal: a point off one side of the sheet's goal, 0.5-2 cm from it.
            edge = rng.uniform(-1.0, 1.0, 2) * 0.5 * size
            side = int(rng.integers(2))
            edge[side] = math.copysign(0.5 * size[side], rng.uniform(-1, 1))
            out = np.zeros(2)
            out[side] = math.copysign(1.0, edge[side])
            c_local = edge + out * rng.uniform(0.03, 0.08)
            centre = se2.apply(P_goal, c_local)
        elif len(boxes) % 2 == 0:
            # Near the straight line from start to goal: passages the carry has to thread.
            t = rng.uniform(0.2, 0.8)
            mid = (1 - t) * P_start[:2] + t * P_goal[:2]
            centre = mid + rng.normal(0.0, 0.12, 2)
        else:
            centre = rng.uniform([0.0, 0.0], desk)
        ob = _obstacle(rng, np.asarray(centre))
        gaps = [
            float(rectangle_clearance(T0, fp, ob)),
            float(rectangle_clearance(desk_sheet(T0, S0), size, ob)),
            float(rectangle_clearance(P_goal, size, ob)),
        ]
        if min(gaps) < world.margins.obstacles + 0.01 and not (pinch and min(gaps) >= gap_lo):
            continue
        if pinch and gaps[2] > world.margins.obstacles + 0.02:
            continue
        trial = World(desk, size, (*boxes, ob), world.margins)
        if valid_standing(rng, robot, trial, P_goal) is None:
            continue
        boxes.append(ob)
    if len(boxes) < count:
        return None
    world = World(desk, size, tuple(boxes), world.margins)
    if goal_room(rng, robot, world, P_goal) > 0.02:
        return None
    return world, start, P_goal
