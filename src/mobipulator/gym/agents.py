"""Baseline agents of ``SheetToGoal-v0``: the registered planners, wrapped.

:class:`PlannerAgent` plans once at the start of an episode with a planner of
:data:`mobipulator.planning.base.PLANNERS` ("search": the default Hybrid A*; "seed": the seed
paper's policy), from the task the environment drew (its margins widened as the executor
widens them), and then follows the plan: each step it
takes the plan's wheel speeds at that time, corrected by the executor's tracking law
(:func:`mobipulator.control.tracking.tracking_wheel_speeds`) from the true state the
observation gives (so slip does not add up), limited to the robot's speed. After the plan, it
stands still. :func:`evaluate` runs it over seeded episodes and measures success and return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.control.executor import (
    ExecutorOptions,
    plan_budget,
    planner_options,
    planning_scenario,
)
from mobipulator.control.tracking import (
    PlanReference,
    TrackingGains,
    limit_speeds,
    tracking_wheel_speeds,
)
from mobipulator.planning.base import make_planner
from mobipulator.state import State


def state_from_observation(obs: np.ndarray, sheet_goal: np.ndarray) -> State:
    """The desk-frame state of an observation (module docstring of the environment)."""
    robot = np.array([obs[0], obs[1], math.atan2(obs[3], obs[2])], dtype=float)
    sheet = np.array([obs[4], obs[5], math.atan2(obs[7], obs[6])], dtype=float)
    T_desk_robot = se2.compose(sheet_goal, robot)
    T_desk_sheet = se2.compose(sheet_goal, sheet)
    return State(T_desk_robot, se2.relative(T_desk_sheet, T_desk_robot))


class PlannerAgent:
    """Plan at the start of an episode, then track the plan (module docstring).

    Args:
        planner: a name of :data:`~mobipulator.planning.base.PLANNERS`.
        budget_s: [s] the planner's budget, as the executor counts it (work units worth that
            many seconds, under its wall-clock cap: :func:`~mobipulator.control.executor.
            plan_budget`).
        tracking: correct the plan's speeds from the observation (False: the plan open loop).
        label: the agent's name in an :class:`Evaluation` (default the planner's).
        options: the planner's options, over the closed-loop executor's
            (:func:`~mobipulator.control.executor.planner_options`; for "search": wider carry
            arcs, which skid less, and a speed margin for the feedback). ``shortcut_checks=0``
            keeps the search planner's plan unshortened: its shortcuts move robot and sheet
            together, which the friction model skids on (docs/gym.md).
    """

    def __init__(
        self,
        planner: str = "search",
        budget_s: float = 5.0,
        tracking: bool = True,
        label: str | None = None,
        **options: Any,
    ) -> None:
        executor = ExecutorOptions(planner_name=planner)  # refuses an unknown planner
        self.name = label or planner
        self.planner = make_planner(planner, **{**planner_options(executor), **options})
        # Planned in work units as the executor plans (the same plan at any load).
        self.wall_s, self.work = plan_budget(executor, float(budget_s))
        self.margin_m = executor.replanner.plan_margin_m
        self.tracking = tracking
        self.gains = TrackingGains()
        self.ref: PlanReference | None = None
        self.planned = False

    def begin(self, env: Any) -> bool:
        """Plan for the task of ``env`` (just reset); False when the planner found no plan."""
        task = env.unwrapped.task
        self.task = task
        self.ref = None
        start = State(np.asarray(task.robot_start, float), task.shape_start)
        # As the executor plans: margins widened by plan_margin_m, so that following the plan
        # in steps does not graze a boundary; the task's own margins when that finds nothing.
        for margin in (self.margin_m, 0.0):
            sc = planning_scenario(task, start, margin)
            result = self.planner.plan(sc, time_budget=self.wall_s, work_budget=self.work)
            if result.succeeded:
                self.ref = PlanReference(result.plan, start)
                break
        self.planned = self.ref is not None
        return self.planned

    def act(self, obs: np.ndarray, time_s: float) -> np.ndarray:
        """The wheel speeds (4,) [rad/s] for the step that starts at world time ``time_s``."""
        robot = self.task.robot
        if self.ref is None or time_s >= self.ref.duration:
            return np.zeros(4, dtype=np.float32)
        reference, w = self.ref.at(time_s)
        if self.tracking:
            now = state_from_observation(obs, np.asarray(self.task.sheet_goal, float))
            w = tracking_wheel_speeds(robot, now, reference, w, self.gains)
        return np.asarray(limit_speeds(w, robot.max_wheel_speed), dtype=np.float32)

    def done(self, time_s: float) -> bool:
        """Nothing left to do: no plan, or ``settle_s`` after the plan's end."""
        return self.ref is None or time_s >= self.ref.duration + 1.0


@dataclass(frozen=True)
class Evaluation:
    """Outcome of :func:`evaluate`.

    Attributes:
        agent: the planner's name.
        physics: the environment's physics.
        episodes: how many.
        successes: episodes that reached the goal (terminated, no violation).
        violations: episodes ended by a constraint violation.
        no_plan: episodes whose planner found no plan.
        returns: the return of each episode.
        steps: env steps taken in all.
    """

    agent: str
    physics: str
    episodes: int
    successes: int
    violations: int
    no_plan: int
    returns: tuple[float, ...]
    steps: int

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns)) if self.returns else 0.0


def evaluate(env: Any, agent: PlannerAgent, seeds: list[int]) -> Evaluation:
    """Run one episode per seed (``env.reset(seed=s)``) with ``agent``."""
    successes = violations = no_plan = steps = 0
    returns: list[float] = []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        if not agent.begin(env):
            no_plan += 1
        total = 0.0
        while True:
            t = float(info["time_s"])
            obs, reward, terminated, truncated, info = env.step(agent.act(obs, t))
            steps += 1
            total += float(reward)
            if terminated or truncated or agent.done(float(info["time_s"])):
                break
        returns.append(total)
        successes += bool(info.get("reached"))
        violations += info.get("violation") is not None
    physics = str(getattr(env.unwrapped, "physics_model", "?"))
    return Evaluation(
        agent.name, physics, len(seeds), successes, violations, no_plan, tuple(returns), steps
    )
