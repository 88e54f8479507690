"""Checks that make a task infeasible at once, shared by every planner.

A planner calls :func:`check_task` before it searches. Each check is *certain*: when it reports a
reason, no plan can exist, so a planner may return ``PlanningStatus.INFEASIBLE`` without searching.
A task that passes is not thereby proven feasible (the goal may still be unreachable, for example
when no robot pose near the goal keeps every wheel on the desk): that is for the search to find.

Scenario files refuse the same tasks (mobipulator.scenario.check_scenario), but planners also
receive scenarios built in code (benchmarks, ``Scenario.with_goal``): both use the one copy of the
checks, :func:`mobipulator.scenario.task_problem`; :func:`hands_fit` and the reachability proof
are added here.
"""

from __future__ import annotations

import math

import numpy as np

from mobipulator.planning.reachability import separated
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario, task_problem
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

    problem = task_problem(scenario)
    if problem is not None:
        return problem.reason
    goal = np.asarray(scenario.sheet_goal, dtype=float)
    return separated(world, scenario.sheet_start, goal, deadline)
