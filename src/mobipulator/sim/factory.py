"""The Physics a scenario asks for (:func:`physics_for`), and the factories of the registered
models (:data:`mobipulator.physics.PHYSICS_MODELS`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mobipulator.physics import PHYSICS_MODELS, Physics, PhysicsParams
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
        model: a registered model ("ideal", "friction", ...), overriding the scenario's (what
            ``--physics`` does).
        robot: the robot's dimensions (a plan's); default the scenario's.
        rng: the slip-noise generator; default one seeded with ``physics.seed``.
    """
    from mobipulator.scenario import Scenario

    if not isinstance(scenario, Scenario):
        raise TypeError("scenario must be a mobipulator.scenario.Scenario")
    params = scenario.physics if model is None else scenario.physics.with_model(model)
    robot = robot or scenario.robot
    start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    factory = PHYSICS_MODELS.load(params.model)
    physics: Physics = factory(scenario, params, robot, start, rng)
    return physics


def ideal_physics(
    scenario: Any,
    params: PhysicsParams,
    robot: Robot,
    start: State,
    rng: np.random.Generator | None,
) -> Physics:
    """The ``ideal`` model of :data:`~mobipulator.physics.PHYSICS_MODELS`: no slip."""
    return KinematicPhysics(robot, start)


def friction_physics(
    scenario: Any,
    params: PhysicsParams,
    robot: Robot,
    start: State,
    rng: np.random.Generator | None,
) -> Physics:
    """The ``friction`` model of :data:`~mobipulator.physics.PHYSICS_MODELS`."""
    return FrictionPhysics(robot, scenario.world.sheet_size, start, params, rng=rng)
