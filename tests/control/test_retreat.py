"""A run that gives up never leaves the sheet farther from its goal than it started: it plans
back to the start (ExecutorOptions.retreat)."""

from __future__ import annotations

import numpy as np
from control_support import scenario, start_of
from numpy.typing import ArrayLike

from mobipulator.control.executor import ExecutorOptions, run_closed_loop
from mobipulator.control.result import sheet_goal_error
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.physics import PhysicsWrapper
from mobipulator.sim import KinematicPhysics
from mobipulator.state import State


class Bumped(PhysicsWrapper):
    """Robot and sheet pushed together by ``push`` [m] (desk axes) at ``at`` [s]."""

    def __init__(self, inner: KinematicPhysics, at: float, push: tuple[float, float]) -> None:
        super().__init__(inner)
        self.at, self.push, self.done = at, np.array(push), False

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        if not self.done and self.inner.time >= self.at:
            self.done = True
            s = self.inner.state
            T = np.asarray(s.T_desk_robot, dtype=float).copy()
            T[:2] += self.push
            t = self.inner.time
            self.inner.reset(State(T, s.T_sheet_robot))
            self.inner._time = t  # type: ignore[attr-defined]  # the bump takes no time
        return self.inner.step(wheel_speeds, dt)


def _run(retreat: bool):  # type: ignore[no-untyped-def]
    sc = scenario("a5-open")
    sc = sc.with_goal(np.asarray(sc.sheet_start) + np.array([0.03, 0.0, 0.0]))  # a 3 cm push
    world = Bumped(KinematicPhysics(sc.robot, start_of(sc)), 1.0, (-0.06, 0.05))
    opts = ExecutorOptions(max_replans=0, max_total_replans=0, retreat=retreat)
    r = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), opts)
    start = sheet_goal_error(start_of(sc), sc.sheet_goal)
    return r, start[0] + 0.1 * start[1], r.goal_error[0] + 0.1 * r.goal_error[1]


def test_giving_up_farther_than_the_start_goes_back_to_the_start() -> None:
    r, start, end = _run(True)
    kinds = [e.kind for e in r.events]
    assert "stop" in kinds and "retreat" in kinds
    assert end <= start
    plain, start2, end2 = _run(False)
    assert "retreat" not in [e.kind for e in plain.events]
    assert end2 > start2  # without it the bumped sheet stays farther off than it started


class BumpedOffTheEdge(Bumped):
    """As :class:`Bumped`, and the sheet slid 2.2 cm sideways under the robot at the bump: hand
    1 ends 1 mm past the sheet's side edge."""

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        if not self.done and self.inner.time >= self.at:
            super().step(np.zeros(4), 0.0)
            s = self.inner.state
            S = np.asarray(s.T_sheet_robot, dtype=float) + np.array([0.0, 0.022, 0.0])
            t = self.inner.time
            self.inner.reset(State(np.asarray(s.T_desk_robot, dtype=float), S))
            self.inner._time = t  # type: ignore[attr-defined]
        return self.inner.step(wheel_speeds, dt)


def test_the_retreat_recovers_a_hand_past_the_edge_first() -> None:
    """The bump also leaves hand 1 past the sheet's side edge: the plan back to the start is
    refused ("the start breaks a constraint"), so the retreat first makes the recovery move
    (a hand turn), then plans back and ends no farther than the start (before: retreat-failed,
    the sheet left 8 cm off)."""
    sc = scenario("a5-open")
    sc = sc.with_goal(np.asarray(sc.sheet_start) + np.array([0.03, 0.0, 0.0]))
    world = BumpedOffTheEdge(KinematicPhysics(sc.robot, start_of(sc)), 1.0, (-0.06, 0.05))
    opts = ExecutorOptions(max_replans=0, max_total_replans=0)
    r = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), opts)
    kinds = [e.kind for e in r.events]
    assert "stop" in kinds and "retreat-failed" not in kinds
    assert kinds.index("stop") < kinds.index("recovery") < kinds.index("retreat")
    start = sheet_goal_error(start_of(sc), sc.sheet_goal)
    assert r.goal_error[0] + 0.1 * r.goal_error[1] <= start[0] + 0.1 * start[1]


class BumpedTwice(PhysicsWrapper):
    """Robot and sheet pushed together by each ``(at [s], push [m] in desk axes)`` in turn."""

    def __init__(self, inner: KinematicPhysics, bumps: list[tuple[float, tuple[float, float]]]):
        super().__init__(inner)
        self.bumps = list(bumps)

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        if self.bumps and self.inner.time >= self.bumps[0][0]:
            _, push = self.bumps.pop(0)
            s = self.inner.state
            T = np.asarray(s.T_desk_robot, dtype=float).copy()
            T[:2] += push
            t = self.inner.time
            self.inner.reset(State(T, s.T_sheet_robot))
            self.inner._time = t  # type: ignore[attr-defined]
        return self.inner.step(wheel_speeds, dt)


def test_giving_up_goes_back_to_the_best_state_seen() -> None:
    """A first bump brings robot and sheet 2.5 cm towards the goal 5 cm off (the replan from
    there keeps that state as the best seen), a second 8 cm away, with no replan left: the
    retreat plans back to the best state, not to the start, and the sheet ends about 2.3 cm
    from the goal (before: back to the start, moved 4 mm towards the goal: 4.6 cm)."""
    sc = scenario("a5-open")
    sc = sc.with_goal(np.asarray(sc.sheet_start) + np.array([0.05, 0.0, 0.0]))
    bumps = [(0.6, (0.025, 0.0)), (2.0, (-0.06, 0.05))]
    world = BumpedTwice(KinematicPhysics(sc.robot, start_of(sc)), bumps)
    opts = ExecutorOptions(max_replans=0, max_total_replans=2)
    r = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), opts)
    retreat = [e for e in r.events if e.kind == "retreat"]
    assert retreat and retreat[0].detail.endswith("back to the best state seen")
    start = sheet_goal_error(start_of(sc), sc.sheet_goal)
    assert r.goal_error[0] + 0.1 * r.goal_error[1] < 0.6 * (start[0] + 0.1 * start[1])
