"""The Physics a scenario asks for: :func:`physics_for`."""

from __future__ import annotations

import numpy as np

from mobipulator.errors import InvalidValueError
from mobipulator.physics import PHYSICS_MODELS, Physics
from mobipulator.robot import Robot
from mobipulator.sim.friction_physics import FrictionPhysics
from mobipulator.sim.kinematic_physics import KinematicPhysics
from mobipulator.state import State


def physics_for(
    scenario: object,
    model: str | None = None,
    *,
    robot: Robot | None = None,
    rng: np.random.Generator | None = None,
) -> Physics:
    """The Physics of ``scenario`` (its ``physics.model``, or ``model`` when given), at its start.

    Args:
        scenario: a :class:`mobipulator.scenario.Scenario`; its [physics] table gives the
            parameters.
        model: "ideal" or "friction", overriding the scenario's (what ``--physics`` does).
        robot: the robot's dimensions (a plan's); default the scenario's.
        rng: the slip-noise generator; default one seeded with ``physics.seed``.
    """
    from mobipulator.scenario import Scenario

    if not isinstance(scenario, Scenario):
        raise TypeError("scenario must be a mobipulator.scenario.Scenario")
    params = scenario.physics if model is None else scenario.physics.with_model(model)
    if params.model not in PHYSICS_MODELS:  # pragma: no cover - with_model validates
        raise InvalidValueError("physics", model, f"one of {list(PHYSICS_MODELS)}")
    robot = robot or scenario.robot
    start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    if params.model == "ideal":
        return KinematicPhysics(robot, start)
    return FrictionPhysics(robot, scenario.world.sheet_size, start, params, rng=rng)
