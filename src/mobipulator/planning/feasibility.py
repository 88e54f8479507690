"""Checks that make a task infeasible at once, shared by every planner.

A planner calls :func:`check_task` before it searches. Each check is *certain*: when it reports a
reason, no plan can exist, so a planner may return ``PlanningStatus.INFEASIBLE`` without searching.
A task that passes is not thereby proven feasible (the goal may still be unreachable, for example
when no robot pose near the goal keeps every wheel on the desk): that is for the search to find.

Scenario files already refuse some of these (mobipulator.scenario.check_scenario), but planners
also receive scenarios built in code (benchmarks, ``Scenario.with_goal``), so the checks are
repeated here in the words a planning result needs.
"""

from __future__ import annotations

import math

import numpy as np

from mobipulator import geometry
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.planning.reachability import separated
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario
from mobipulator.se2 import relative
from mobipulator.world import World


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


def check_task(scenario: Scenario, deadline: float | None = None) -> str | None:
    """Why the task cannot be done, or None when no certain reason was found.

    Checked, in this order: the sheet is too small for the hands (:func:`hands_fit`); the start
    breaks a constraint; the sheet at its goal is not entirely on the desk; the sheet at its goal
    overlaps an obstacle (within the obstacle margin); the optional final robot pose breaks a
    constraint with the sheet at its goal; obstacles separate the sheet's goal from its start
    (:func:`mobipulator.planning.reachability.separated`, given up when ``deadline``, a
    ``time.perf_counter()`` value, passes). The reason is one sentence naming the quantity, its
    value and what is needed.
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

    M = clearance_matrix(world, robot, scenario.robot_start, scenario.shape_start)
    worst = int(np.argmin(M))
    if M[worst] < 0:
        c = CONSTRAINTS[worst]
        return (
            f"the start breaks a constraint: {c.description} fails by {-M[worst]:.4f} m "
            f"(constraint {c.name})"
        )

    goal = np.asarray(scenario.sheet_goal, dtype=float)
    corners = geometry.rectangle_corners(goal, world.sheet_size)
    on_desk = geometry.inside_desk(corners, world.desk_size) - m.sheet
    k = int(np.argmin(on_desk))
    if on_desk[k] < 0:
        cx, cy = (float(v) for v in corners[k])
        W, D = (float(v) for v in world.desk_size)
        return (
            f"the goal puts the sheet off the desk: corner {geometry.CORNER_NAMES[k]} at "
            f"({cx:.3f}, {cy:.3f}) m is {-on_desk[k]:.4f} m outside the {W:.2f} x {D:.2f} m desk "
            f"(sheet margin {m.sheet:.3f} m)"
        )

    for i, ob in enumerate(world.obstacles):
        gap = float(geometry.polygon_clearance(corners, ob))
        if gap < m.obstacles:
            return (
                f"an obstacle is on the goal: the sheet at its goal is {gap:+.4f} m from "
                f"obstacles[{i}] (at least the obstacle margin {m.obstacles:.3f} m is needed)"
            )

    if scenario.robot_goal is not None:
        S_goal = relative(goal, scenario.robot_goal)
        M = clearance_matrix(world, robot, scenario.robot_goal, S_goal)
        worst = int(np.argmin(M))
        if M[worst] < 0:
            c = CONSTRAINTS[worst]
            return (
                f"the final robot pose breaks a constraint with the sheet at its goal: "
                f"{c.description} fails by {-M[worst]:.4f} m (constraint {c.name})"
            )
    return separated(world, scenario.sheet_start, goal, deadline)
