"""Seeded random planning tasks that are feasible by construction (benchmarks and tests).

A task is made backwards: pick the goal (sheet pose and a grasp that keeps the robot on the desk),
then run a random valid motion from the goal state with the exact model — carry arcs and regrasps
along the regrasp graph, each checked with the certified motion validator — and call the state it
ends in the start. The same motion run backwards (segments reversed, wheel speeds negated) visits
the same states, so it is a valid plan from the start to the goal: the *witness*. Obstacles are
added afterwards only where they keep every state of the witness clear.

Categories: ``open`` (goal anywhere in the open), ``edge`` (the sheet's goal within 3 cm of a desk
edge), ``corner`` (within 3 cm of two desk edges), ``rotate`` (start and goal headings differ by
more than 150 degrees) and ``obstacles`` (one to three rectangular obstacles near the witness
path). The sheet is A4, A5 or Letter at random.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.geometry import SHEET_PRESETS, rectangle_corners
from mobipulator.kinematics import desk_sheet
from mobipulator.planning.grasps import grasp_graph
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.primitives import KINDS, carry, reverse, run
from mobipulator.robot import DEFAULT_ROBOT, Robot
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.se2 import FloatArray
from mobipulator.world import World

CATEGORIES = ("open", "edge", "corner", "rotate", "obstacles")
_RADIUS = 0.10


@dataclass(frozen=True)
class Task:
    """A generated task: the scenario, its category and sheet, and the witness plan."""

    scenario: Scenario
    category: str
    sheet: str
    witness: Plan


def _goal_pose(
    rng: np.random.Generator, category: str, desk: FloatArray, size: FloatArray
) -> FloatArray:
    th = rng.uniform(-math.pi, math.pi)
    W, D = desk
    if category in ("edge", "corner"):
        th = rng.choice([0.0, 0.5, 1.0, 1.5, -0.5]) * math.pi + rng.uniform(-0.25, 0.25)
    corners0 = rectangle_corners(np.array([0.0, 0.0, th]), size)
    lo = -corners0.min(0)  # centre offsets that put the lowest corner at 0
    hi = corners0.max(0)
    gap = rng.uniform(0.004, 0.03, size=2)
    x = rng.uniform(lo[0] + 0.05, W - hi[0] - 0.05)
    y = rng.uniform(lo[1] + 0.05, D - hi[1] - 0.05)
    if category == "edge":
        side = rng.integers(4)
        if side == 0:
            x = lo[0] + gap[0]
        elif side == 1:
            x = W - hi[0] - gap[0]
        elif side == 2:
            y = lo[1] + gap[1]
        else:
            y = D - hi[1] - gap[1]
    elif category == "corner":
        x = lo[0] + gap[0] if rng.random() < 0.5 else W - hi[0] - gap[0]
        y = lo[1] + gap[1] if rng.random() < 0.5 else D - hi[1] - gap[1]
    return np.array([x, y, th])


def _random_walk(
    rng: np.random.Generator,
    checker: MotionChecker,
    robot: Robot,
    T: FloatArray,
    k: int,
    graph_links: dict[tuple[int, int], tuple[Segment, ...]],
    shapes: list[FloatArray],
    category: str,
    wheel: float,
) -> tuple[FloatArray, int, list[Segment]] | None:
    segs: list[Segment] = []
    th0 = float(T[2])
    n_steps = int(rng.integers(4, 9))
    turn = float(rng.choice([-1.0, 1.0]))
    steps = 0
    tries = 0
    while tries < 200:
        tries += 1
        if category == "rotate":
            done = abs(T[2] - th0) > math.radians(155.0) and steps >= 2
        else:
            done = steps >= n_steps
        if done:
            return T, k, segs
        options: list[tuple[Segment, ...]] = []
        targets: list[int] = []
        if rng.random() < 0.25 and category != "rotate":
            for (i, j), link in graph_links.items():
                if i == k:
                    options.append(link)
                    targets.append(j)
        if not options:
            for _ in range(6):
                length = float(rng.uniform(0.04, 0.18)) * float(rng.choice([-1.0, 1.0]))
                kind = str(rng.choice(KINDS))
                if category == "rotate":
                    # Left forwards and right backwards both turn the same way: a multi-point turn.
                    kind = "L" if (length > 0) == (turn > 0) else "R"
                options.append((carry(robot, kind, length, _RADIUS, wheel),))
                targets.append(k)
        ok = checker.check([Candidate(T, shapes[k], o) for o in options])
        good = [i for i, g in enumerate(ok) if g]
        if not good:
            continue
        i = int(rng.choice(good))
        T, _ = run(robot, T, shapes[k], options[i])
        k = targets[i]
        segs.extend(options[i])
        steps += 1
    return None


def _add_obstacles(
    rng: np.random.Generator, scenario: Scenario, witness: Plan, count: int
) -> Scenario | None:
    from dataclasses import replace

    world = scenario.world
    T, S = np.asarray(scenario.robot_start, float), scenario.shape_start
    cands = [Candidate(T, S, witness.segments)]
    pts = []
    for seg in witness.segments:
        T, S = run(witness.robot, T, S, (seg,))
        pts.append(desk_sheet(T, S)[:2])
    placed: list[FloatArray] = []
    for _ in range(60):
        if len(placed) >= count:
            break
        p = pts[int(rng.integers(len(pts)))]
        ang = rng.uniform(0, 2 * math.pi)
        c = p + rng.uniform(0.15, 0.3) * np.array([math.cos(ang), math.sin(ang)])
        hw = rng.uniform(0.02, 0.06, size=2)
        box = np.array(
            [
                [c[0] - hw[0], c[1] - hw[1]],
                [c[0] + hw[0], c[1] - hw[1]],
                [c[0] + hw[0], c[1] + hw[1]],
                [c[0] - hw[0], c[1] + hw[1]],
            ]
        )
        trial = World(world.desk_size, world.sheet_size, (*placed, box), world.margins)
        if MotionChecker(trial, witness.robot, backend="numpy").check(cands)[0]:
            placed.append(box)
    if not placed:
        return None
    new_world = World(world.desk_size, world.sheet_size, tuple(placed), world.margins)
    return replace(scenario, world=new_world)


def random_task(seed: int, category: str, robot: Robot = DEFAULT_ROBOT) -> Task:
    """A task of ``category`` made from ``seed`` (the same seed gives the same task)."""
    if category not in CATEGORIES:
        raise ValueError(f"category must be one of {CATEGORIES}, got {category!r}")
    rng = np.random.default_rng([seed, CATEGORIES.index(category)])
    wheel = robot.max_wheel_speed
    for _ in range(200):
        sheet = str(rng.choice(list(SHEET_PRESETS)))
        size = np.array(SHEET_PRESETS[sheet])
        desk = np.array([rng.uniform(0.8, 1.0), rng.uniform(0.6, 0.8)])
        if category == "rotate":
            desk = desk + 0.1
        world = World(desk, size)
        graph = grasp_graph(robot, world, wheel)
        shapes = [g.T_sheet_robot for g in graph.grasps]
        P_goal = _goal_pose(rng, category, desk, size)
        S = np.stack(shapes)
        T_all = se2.compose(P_goal, S)
        ok = clearance_matrix(world, robot, T_all, S).min(-1) >= 0.0
        if not ok.any():
            continue
        k = int(rng.choice(np.flatnonzero(ok)))
        checker = MotionChecker(world, robot, backend="numpy")  # the tasks of every version
        walk = _random_walk(rng, checker, robot, T_all[k], k, graph.links, shapes, category, wheel)
        if walk is None:
            continue
        T_start, k_start, segs = walk
        if category == "rotate":
            dth = abs(float(se2.wrap_angle(T_start[2] - P_goal[2])))
            if dth < math.radians(150.0):
                continue
        sheet_start = desk_sheet(T_start, shapes[k_start])
        scenario = Scenario(
            name=f"{category}-{seed}",
            robot=robot,
            world=world,
            robot_start=se2.wrap_pose(T_start),
            sheet_start=se2.wrap_pose(sheet_start),
            sheet_goal=se2.wrap_pose(P_goal),
            tolerance=(0.005, math.radians(2.0)),
            description=f"generated {category} task (seed {seed}, {sheet})",
        )
        witness = Plan(robot, reverse(segs), {"planner": "witness"})
        if category == "obstacles":
            with_obs = _add_obstacles(rng, scenario, witness, int(rng.integers(1, 4)))
            if with_obs is None:
                continue
            scenario = with_obs
        return Task(scenario, category, sheet, witness)
    raise RuntimeError(f"no {category} task found for seed {seed}")
