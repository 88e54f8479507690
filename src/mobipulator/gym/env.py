"""``mobipulator/SheetToGoal-v0``: bring the sheet to its goal, one control step at a time.

A Gymnasium environment over the library's own parts: the world is a
:class:`~mobipulator.physics.Physics` of :func:`mobipulator.sim.physics_for` (``physics="ideal"``
or ``"friction"``), validity is :func:`mobipulator.constraints.clearance_matrix`, and a task is a
:class:`~mobipulator.scenario.Scenario` (one given, or one drawn by
:func:`mobipulator.planning.search_tasks.random_task`).

Observation (float32, shape (12,)): the robot's pose in the goal's frame ``T_goal_robot`` as
``(x [m], y [m], cos theta, sin theta)``, the sheet's ``T_goal_sheet`` the same way, and for each
wheel 1..4 whether it stands on the sheet (1) or on the desk (0). Positions lie within
+-``POSITION_BOUND_M``. The goal frame is the sheet's
goal pose, so the task is done when the sheet's part is ``(0, 0, 1, 0)``.

Action (float32, shape (4,)): the four wheel speeds [rad/s] (KINEMATICS.md numbering: 1, 2 the
hands, 3, 4 the feet) held for one control step of ``control_step_s``; each within
``[-max_wheel_speed, max_wheel_speed]`` of the robot (outside it, clipped; NaN is refused).

Reward of a step, with ``d = |p_sheet - p_goal| + angle_weight_m * |theta_sheet - theta_goal|`` [m]
(the sheet's distance to its goal; 0.1 m per radian by default, as the executor weighs it):

    r = progress_reward * (d_before - d_after) - time_cost * dt
        - violation_penalty * [a constraint is violated] + goal_bonus * [the goal is reached]

with ``progress_reward`` = 100 per metre (1 a centimetre), ``time_cost`` = 0 per second,
``violation_penalty`` = 10 and ``goal_bonus`` = 10 by default.

Terminated: the sheet is within the task's tolerance of its goal (position and angle), or a
constraint is violated (a clearance below zero: a hand off the sheet, a foot on it, a wheel off
the desk, the sheet off the desk, robot or sheet into an obstacle). Truncated: ``max_time_s`` of
world time passed.

``reset(seed=...)``: with ``scenario`` given, its start and goal; otherwise a task drawn from
``categories`` of :func:`~mobipulator.planning.search_tasks.random_task` with a seed from the
environment's generator, so the same seed gives the same task and (friction) the same slip noise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from mobipulator.constraints import CONSTRAINTS
from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.physics import PHYSICS_MODELS, Physics
from mobipulator.planning.motion_check import MotionChecker
from mobipulator.planning.search_tasks import CATEGORIES, random_task
from mobipulator.robot import DEFAULT_ROBOT
from mobipulator.scenario import Scenario, check_scenario
from mobipulator.sim import physics_for
from mobipulator.state import State

OBSERVATION_SIZE = 12
#: A pose (x [m], y [m], theta [rad]) as Python floats (the step's scalar arithmetic).
Pose = Sequence[float]
#: [m] bound of the positions in the observation (a desk is at most a few metres).
POSITION_BOUND_M = 10.0


class SheetToGoalEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """See the module docstring.

    Args:
        physics: "ideal" (no slip) or "friction" (slip, servo gains and offsets).
        scenario: the task to run every episode; None: a task drawn at each reset.
        categories: the kinds of drawn tasks (``random_task``'s: open, edge, corner, rotate,
            obstacles).
        control_step_s: [s] one step.
        max_time_s: [s] world time before the episode is truncated.
        progress_reward, time_cost, violation_penalty, goal_bonus, angle_weight_m: the reward.
    """

    metadata = {"render_modes": []}  # noqa: RUF012  (Gymnasium's class attribute)

    def __init__(
        self,
        physics: str = "ideal",
        scenario: Scenario | None = None,
        categories: tuple[str, ...] = ("open", "edge", "corner", "obstacles"),
        control_step_s: float = 0.05,
        max_time_s: float = 300.0,
        progress_reward: float = 100.0,
        time_cost: float = 0.0,
        violation_penalty: float = 10.0,
        goal_bonus: float = 10.0,
        angle_weight_m: float = 0.1,
    ) -> None:
        if physics not in PHYSICS_MODELS:
            raise InvalidValueError("physics", physics, f"one of {list(PHYSICS_MODELS)}")
        if scenario is not None:
            if not isinstance(scenario, Scenario):
                raise InvalidValueError("scenario", scenario, "a mobipulator.scenario.Scenario")
            check_scenario(scenario)
        bad = [c for c in categories if c not in CATEGORIES]
        if bad or not categories:
            raise InvalidValueError("categories", categories, f"some of {list(CATEGORIES)}")
        for name, value, least in (
            ("control_step_s", control_step_s, 1e-3),
            ("max_time_s", max_time_s, 1e-3),
        ):
            if not is_finite_number(value) or value < least:
                raise InvalidValueError(name, value, f"a finite number of seconds >= {least:g}")
        weights = {
            "progress_reward": progress_reward,
            "time_cost": time_cost,
            "violation_penalty": violation_penalty,
            "goal_bonus": goal_bonus,
            "angle_weight_m": angle_weight_m,
        }
        for name, value in weights.items():
            if not is_finite_number(value) or value < 0:
                raise InvalidValueError(name, value, "a finite number >= 0")
        self.physics_model = physics
        self.fixed_scenario = scenario
        self.categories = tuple(categories)
        self.dt = float(control_step_s)
        self.max_time_s = float(max_time_s)
        self.w = {k: float(v) for k, v in weights.items()}
        robot = scenario.robot if scenario is not None else DEFAULT_ROBOT  # random_task's robot
        self.max_wheel_speed = float(robot.max_wheel_speed)
        limit = np.full(4, self.max_wheel_speed, dtype=np.float32)
        self.action_space = spaces.Box(-limit, limit, dtype=np.float32)
        b = POSITION_BOUND_M
        low = np.array([-b, -b, -1.0, -1.0] * 2 + [0.0] * 4, dtype=np.float32)
        high = np.array([b, b, 1.0, 1.0] * 2 + [1.0] * 4, dtype=np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.task: Scenario | None = None
        self.world: Physics | None = None
        self._distance = 0.0

    # ------------------------------------------------------------------------------------

    def _draw_task(self) -> Scenario:
        if self.fixed_scenario is not None:
            return self.fixed_scenario
        category = self.categories[int(self.np_random.integers(len(self.categories)))]
        return random_task(int(self.np_random.integers(2**31 - 1)), category).scenario

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        task = self._draw_task()
        self.task = task
        rng = np.random.default_rng(int(self.np_random.integers(2**63 - 1)))
        self.world = physics_for(task, self.physics_model, rng=rng)
        self._goal = np.asarray(task.sheet_goal, dtype=float)
        self._goal_cos, self._goal_sin = math.cos(self._goal[2]), math.sin(self._goal[2])
        self._tol = task.tolerance
        self._wheels = [(float(x), float(y)) for x, y in task.robot.wheel_positions()]
        hx, hy = task.world.sheet_half_extent
        self._half = (float(hx), float(hy))
        # The compiled clearance kernel where it is built (numpy otherwise): clearance_matrix.
        self._checker = MotionChecker(task.world, task.robot)
        st = self.world.state
        T, S = st.T_desk_robot.tolist(), st.T_sheet_robot.tolist()
        P = desk_sheet(T, S)
        ep, ea = self._goal_error(P)
        self._distance = ep + self.w["angle_weight_m"] * ea
        return self._observation(T, S, P), self._info(ep, ea)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.world is None or self.task is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (4,) or not np.isfinite(a).all():
            raise InvalidValueError("action", action, "four finite wheel speeds [rad/s]")
        m = self.max_wheel_speed
        state = self.world.step(np.minimum(np.maximum(a, -m), m), self.dt)
        M = self._checker.clearances(state.T_desk_robot, state.T_sheet_robot)[0]
        worst = int(M.argmin())
        broken = worst if M[worst] < 0.0 else None
        T, S = state.T_desk_robot.tolist(), state.T_sheet_robot.tolist()
        P = desk_sheet(T, S)
        ep, ea = self._goal_error(P)
        d = ep + self.w["angle_weight_m"] * ea
        reached = bool(ep <= self._tol[0] and ea <= self._tol[1])
        w = self.w
        reward = w["progress_reward"] * (self._distance - d) - w["time_cost"] * self.dt
        if broken is not None:
            reward -= w["violation_penalty"]
        if reached:
            reward += w["goal_bonus"]
        self._distance = d
        terminated = reached or broken is not None
        truncated = not terminated and self.world.time >= self.max_time_s - 1e-9
        info = {
            "time_s": self.world.time,
            "goal_error_m": ep,
            "goal_error_rad": ea,
            "violation": None if broken is None else CONSTRAINTS[broken].name,
            "reached": reached,
            "task": self.task.name,
        }
        return self._observation(T, S, P), float(reward), terminated, truncated, info

    # ------------------------------------------------------------------------------------
    # Scalar pose arithmetic on Python floats, written out: this runs every step, and se2's
    # array functions on one pose (the State's T_desk_sheet: 50 us) or numpy on four wheels
    # cost as much as the rest of the environment's step (tests hold it against se2).

    def _goal_error(self, T_desk_sheet: Pose) -> tuple[float, float]:
        """(position [m], |angle| [rad]) of the sheet from its goal."""
        g = self._goal
        ep = math.hypot(T_desk_sheet[0] - g[0], T_desk_sheet[1] - g[1])
        return ep, abs(math.remainder(T_desk_sheet[2] - g[2], math.tau))

    def _in_goal(self, T: Pose) -> tuple[float, float, float]:
        """``T_goal_x`` of a desk pose ``T_desk_x``."""
        g, c, s = self._goal, self._goal_cos, self._goal_sin
        dx, dy = T[0] - g[0], T[1] - g[1]
        b = POSITION_BOUND_M
        x = min(max(c * dx + s * dy, -b), b)
        y = min(max(-s * dx + c * dy, -b), b)
        return x, y, T[2] - g[2]

    def _observation(self, T: Pose, S: Pose, P: Pose) -> np.ndarray:
        rx, ry, rt = self._in_goal(T)
        sx, sy, st = self._in_goal(P)
        c, s = math.cos(S[2]), math.sin(S[2])
        hx, hy = self._half
        # Each wheel's contact point in the sheet frame, inside the sheet's rectangle or not.
        on_sheet = [
            float(abs(c * wx - s * wy + S[0]) < hx and abs(s * wx + c * wy + S[1]) < hy)
            for wx, wy in self._wheels
        ]
        return np.array(
            [rx, ry, math.cos(rt), math.sin(rt), sx, sy, math.cos(st), math.sin(st), *on_sheet],
            dtype=np.float32,
        )

    def _info(self, ep: float, ea: float) -> dict[str, Any]:
        return {
            "time_s": self.world.time if self.world is not None else 0.0,
            "goal_error_m": ep,
            "goal_error_rad": ea,
            "violation": None,
            "reached": False,
            "task": self.task.name if self.task is not None else None,
        }

    def state(self) -> State:
        """The world's true state (robot and sheet poses in the desk frame)."""
        if self.world is None:
            raise gymnasium.error.ResetNeeded("call reset() first")
        return self.world.state


def desk_sheet(T_desk_robot: Pose, T_sheet_robot: Pose) -> tuple[float, float, float]:
    """The sheet's pose on the desk, ``T_desk_robot · inverse(T_sheet_robot)``
    (:func:`mobipulator.kinematics.desk_sheet` on Python floats)."""
    th = T_desk_robot[2] - T_sheet_robot[2]
    c, s = math.cos(th), math.sin(th)
    x, y = T_sheet_robot[0], T_sheet_robot[1]
    return (T_desk_robot[0] - (c * x - s * y), T_desk_robot[1] - (s * x + c * y), th)
