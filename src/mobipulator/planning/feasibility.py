"""Checks that make a task infeasible at once, shared by every planner.

A planner calls :func:`check_task` before it searches. Each check is *certain*: when it reports a
reason, no plan can exist, so a planner may return ``PlanningStatus.INFEASIBLE`` without searching.
A task that passes is not thereby proven feasible (the goal may still be unreachable, for example
when no robot pose near the goal keeps every wheel on the desk): that is for the search to find.

Scenario files refuse the same tasks (mobipulator.scenario.check_scenario), but planners also
receive scenarios built in code (benchmarks, ``Scenario.with_goal``): both use the one copy of the
checks, :func:`mobipulator.scenario.task_problem`; :func:`hands_fit`, the reachability proof
and the proof that no standing of the robot fits with the sheet at its goal
(:func:`goal_standings`) are added here.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.planning.budget import now
from mobipulator.planning.motion_check import MotionChecker
from mobipulator.planning.reachability import separated
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario, task_problem
from mobipulator.se2 import FloatArray
from mobipulator.world import World

#: Standing cells of the first level of :func:`goal_standings` (x, y, heading).
_FIRST_GRID = (16, 16, 24)
#: :func:`goal_standings` gives up (no claim) past this many evaluated cells or levels.
_MAX_CELLS = 100_000
_MAX_LEVELS = 12


def hands_fit(world: World, robot: Robot) -> bool:
    """True when some placement puts both hands inside the sheet with their margins.

    A hand's contact point must lie in the sheet shrunk by half the wheel width plus the hand
    margin on every side: a box of half extents ``(hx', hy')``. Two points ``2b`` apart fit in that
    box iff both extents are >= 0 and its diagonal ``2 sqrt(hx'^2 + hy'^2)`` is >= ``2b`` (the
    diagonal is the longest segment a box contains). This is exact, so a False is certain.
    """
    inset = 0.5 * robot.wheel_width + world.margins.hands
    hx, hy = world.sheet_half_extent - inset
    return bool(hx >= 0.0 and hy >= 0.0 and math.hypot(hx, hy) >= robot.b)


@dataclass(frozen=True)
class StandingSearch:
    """What :func:`goal_standings` found.

    Attributes:
        outcome: "found" (some standing satisfies every constraint), "none" (proof that none
            does) or "unknown" (given up: cell limit, level limit or deadline).
        standings: (k, 3) valid standings ``T_sheet_robot`` found ("found" only), best
            clearance first, at most 16.
        cells: standing cells evaluated.
    """

    outcome: str
    standings: FloatArray
    cells: int


def goal_standings(
    world: World, robot: Robot, sheet_pose: ArrayLike, deadline: float | None = None
) -> StandingSearch:
    """Whether some standing of the robot on the sheet satisfies every constraint with the
    sheet at ``sheet_pose``: a proof either way, or "unknown".

    A standing is the shape ``T_sheet_robot = (x, y, heading)``. Both hands must lie inside the
    sheet, so the robot's point R lies within ``rho = hypot(a, b)`` (its distance to a wheel) of
    the sheet: a box of standings ``[-hx - rho, hx + rho] x [-hy - rho, hy + rho] x [-pi, pi]``
    holds every valid one. It is cut into cells; over a cell of half sides ``(ex, ey, eh)`` no
    point of the robot at most ``rho_max`` from R (wheels, footprint corners) moves further than
    ``delta = hypot(ex, ey) + rho_max eh`` from where it is at the cell's centre, and every
    clearance is 1-Lipschitz in the points it measures (as the motion validator uses). A cell
    whose centre has a clearance below ``-delta`` holds no valid standing; a centre with every
    clearance >= 0 is a valid standing. The other cells are halved in every direction, level
    by level. All cells refuted: a proof that no standing fits. (The first level is evaluated
    in four interleaved parts, stopping at the first part with a valid standing.)
    """
    G = np.asarray(sheet_pose, dtype=float)
    hx, hy = (float(v) for v in world.sheet_half_extent)
    rho = math.hypot(robot.a, robot.b)
    fp = robot.footprint()
    reach = max(rho, float(np.hypot(fp[:, 0], fp[:, 1]).max()))
    lo = np.array([-hx - rho, -hy - rho, -math.pi])
    span = -2.0 * lo
    n = np.array(_FIRST_GRID)
    e = 0.5 * span / n
    axes = [lo[i] + (np.arange(n[i]) + 0.5) * 2.0 * e[i] for i in range(3)]
    cells = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    checker = MotionChecker(world, robot)
    evaluated = 0
    none = np.zeros((0, 3))
    for level in range(_MAX_LEVELS):
        if deadline is not None and now() > deadline:
            return StandingSearch("unknown", none, evaluated)
        # The first level in four interleaved parts: most goals have a valid standing, found
        # in the first part.
        parts = [cells[i::4] for i in range(4)] if level == 0 else [cells]
        Cs = []
        for part in parts:
            Cs.append(checker.clearances(se2.compose(G, part), part).min(-1))
            evaluated += len(part)
            if (Cs[-1] >= 0.0).any():
                break
        cells = np.concatenate(parts[: len(Cs)])
        C = np.concatenate(Cs)
        ok = C >= 0.0
        if ok.any():
            order = np.argsort(-C[ok])[:16]
            return StandingSearch("found", cells[ok][order], evaluated)
        delta = math.hypot(e[0], e[1]) + reach * e[2]
        cells = cells[C >= -delta - 1e-12]
        if len(cells) == 0:
            return StandingSearch("none", none, evaluated)
        if evaluated + 8 * len(cells) > _MAX_CELLS:
            return StandingSearch("unknown", none, evaluated)
        e = 0.5 * e
        cells = (cells[:, None, :] + corners * e).reshape(-1, 3)
    return StandingSearch("unknown", none, evaluated)


def check_task(scenario: Scenario, deadline: float | None = None) -> str | None:
    """Why the task cannot be done, or None when no certain reason was found.

    Checked, in this order: the sheet is too small for the hands (:func:`hands_fit`); the start
    breaks a constraint; the sheet at its goal is not entirely on the desk; the sheet at its goal
    overlaps an obstacle (within the obstacle margin); the optional final robot pose breaks a
    constraint with the sheet at its goal; obstacles separate the sheet's goal from its start
    (:func:`mobipulator.planning.reachability.separated`); no standing of the robot on the sheet
    satisfies every constraint with the sheet at its goal (:func:`goal_standings`; not checked
    when the final robot pose is given, which the checks before cover). Each check after the
    first is skipped once ``deadline`` (a :func:`~mobipulator.planning.budget.now` value) has
    passed, and the proofs give up when it passes: None then means only that no reason was found
    in time. The reason is one sentence naming the quantity, its value and what is needed.
    """
    world, robot = scenario.world, scenario.robot
    m = world.margins
    if not hands_fit(world, robot):
        sx, sy = (float(v) for v in world.sheet_size)
        need = 2 * robot.b + robot.wheel_width + 2 * m.hands
        return (
            f"the {sx:.3f} x {sy:.3f} m sheet is too small for the hands: their track "
            f"2b = {2 * robot.b:.3f} m plus the wheel width {robot.wheel_width:.3f} m and the "
            f"hand margins 2 x {m.hands:.3f} m needs a side (or diagonal) of {need:.3f} m"
        )

    def late() -> bool:
        return deadline is not None and now() > deadline

    if late():
        return None
    problem = task_problem(scenario)
    if problem is not None:
        return problem.reason
    goal = np.asarray(scenario.sheet_goal, dtype=float)
    if late():
        return None
    why = separated(world, scenario.sheet_start, goal, deadline)
    if why is not None or scenario.robot_goal is not None or late():
        return why
    found = goal_standings(world, robot, goal, deadline)
    if found.outcome == "none":
        return (
            "no standing of the robot on the sheet satisfies every constraint with the sheet at "
            "its goal (hands on it, feet off it, wheels on the desk, clear of obstacles): "
            f"proved by subdividing the standings ({found.cells} cells, each refuted by a "
            "clearance below minus how far the robot's points move within it)"
        )
    return None
