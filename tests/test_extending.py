"""A newcomer adds a planner, a physics model, a sensor and a friction solver by one registration
each (docs/extending.md): the CLI, scenario files and the simulators take them, nothing else
edited. And a Physics written without an identity still runs, as an unknown world."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import ArrayLike

from mobipulator.control.sensor import SENSORS, Measurement
from mobipulator.errors import MissingDependencyError
from mobipulator.physics import (
    FRICTION_SOLVERS,
    PHYSICS_MODELS,
    UNKNOWN_MODEL,
    PhysicsParams,
    PhysicsWrapper,
    StepSlip,
    no_slip,
    physics_model,
)
from mobipulator.planning.base import (
    PLANNERS,
    PlanningResult,
    PlanningStatus,
    budget_clock,
    finish_result,
    register_planner,
)
from mobipulator.planning.budget import now
from mobipulator.scenario import Scenario, default_scenario, load_scenario
from mobipulator.schedule import Plan
from mobipulator.sim import KinematicPhysics, simulate
from mobipulator.state import State
from support import run_cli


class StandStill:
    """A trivial planner: the empty plan (exact only when the sheet is already at its goal)."""

    name = "stand-still"

    def plan(
        self, scenario: Scenario, time_budget: float = 1.0, work_budget: int | None = None
    ) -> PlanningResult:
        clock = budget_clock(scenario, time_budget, work_budget)
        with clock.active():
            now()  # one unit of work
            start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
            res = PlanningResult(
                PlanningStatus.APPROXIMATE, "standing still", Plan(scenario.robot, ()), start, 0.0
            )
        return finish_result(res, clock)


class Frozen(KinematicPhysics):
    """A trivial physics model: the wheels turn, nothing moves."""

    model = "frozen"

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        self._time += dt  # type: ignore[has-type]
        return self.state


class Oracle:
    """A trivial sensor: the true poses at every poll, exactly."""

    def __init__(self, physics: Any) -> None:
        self.physics = physics

    def poll(self) -> list[Measurement]:
        st = self.physics.state
        return [Measurement(self.physics.time, st.T_desk_robot, st.T_desk_sheet, 1e-5, 1e-4)]


class Homemade:
    """A Physics from before the identity: no ``model`` attribute."""

    def __init__(self, start: State) -> None:
        self._state, self._time = start, 0.0

    @property
    def state(self) -> State:
        return self._state

    @property
    def time(self) -> float:
        return self._time

    def reset(self, state: State) -> None:
        self._state, self._time = state, 0.0

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        self._time += dt
        return self._state

    def slip(self) -> StepSlip:
        return no_slip()


@pytest.fixture
def added() -> Iterator[None]:
    register_planner("stand-still", StandStill, "the empty plan")
    PHYSICS_MODELS.register(
        "frozen", lambda sc, params, robot, start, rng: Frozen(robot, start), "nothing moves"
    )
    SENSORS.register("oracle", lambda sc, physics: Oracle(physics), "the true poses")
    FRICTION_SOLVERS.register(
        "fancy", "no_such_solver_pkg:solve", "needs a wheel", requires=("no_such_solver_pkg",)
    )
    yield
    PLANNERS.unregister("stand-still")
    PHYSICS_MODELS.unregister("frozen")
    SENSORS.unregister("oracle")
    FRICTION_SOLVERS.unregister("fancy")


def test_a_registered_planner_serves_the_cli_and_scenario_files(
    added: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run_cli(capsys, "plan", "default", "--planner", "stand-still", "--json")
    doc = json.loads(out)
    assert code == 1 and doc["planner"] == "stand-still" and doc["status"] == "approximate"
    assert doc["budget"]["work_used"] == 1 and doc["segments"] == 0
    path = tmp_path / "s.toml"
    base = (Path(__file__).resolve().parents[1] / "scenarios" / "a4-carry.toml").read_text()
    path.write_text(base + '\n[planner]\nname = "stand-still"\n')
    assert load_scenario(path).planner["name"] == "stand-still"
    code, out, _ = run_cli(capsys, "plan", str(path))
    assert code == 1 and "planner stand-still" in out


def test_a_registered_physics_model_and_sensor_serve_run(
    added: None, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run_cli(
        capsys, "run", "default", "--physics", "frozen", "--camera", "oracle", "--json"
    )
    doc = json.loads(out)
    # Nothing moves: the closed loop sees it (the oracle) and stops without reaching the goal.
    assert code == 1, err
    assert doc["physics"] == "frozen" and doc["camera"] == "oracle"
    assert doc["status"] != "exact"
    assert PhysicsParams(model="frozen").model == "frozen"  # a scenario's physics.model too


def test_an_unavailable_solver_is_listed_with_its_install_hint(
    added: None, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run_cli(capsys, "info")
    assert code == 0
    assert "  fancy      needs a wheel (unavailable: pip install 'mobipulator[all]')" in out
    assert "  newton     warm-started smoothed Newton (pure numpy, default) (available)" in out
    with pytest.raises(MissingDependencyError, match="no_such_solver_pkg"):
        FRICTION_SOLVERS.load("fancy")


def test_a_physics_without_identity_runs_as_an_unknown_world() -> None:
    sc = default_scenario()
    start = State(np.asarray(sc.robot_start, float), sc.shape_start)
    home = Homemade(start)
    assert physics_model(home) == UNKNOWN_MODEL == "unknown"
    assert physics_model(PhysicsWrapper(KinematicPhysics(sc.robot, start))) == "ideal"
    assert physics_model(PhysicsWrapper(PhysicsWrapper(home))) == "unknown"
    from mobipulator.planning.base import make_planner

    plan = make_planner("search").plan(sc, work_budget=2000).plan
    res = simulate(sc, plan, physics=home, step=0.02, check_constraints=False)
    assert res.physics == "unknown"
    np.testing.assert_array_equal(res.final.T_desk_robot, start.T_desk_robot)
