"""Shared worlds of the executor tests: small scenarios, seeded servo mismatch."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobipulator.scenario import Scenario, load_scenario
from mobipulator.sim import KinematicPhysics
from mobipulator.sim.servo_mismatch import ServoMismatchPhysics
from mobipulator.state import State

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def scenario(name: str = "a5-open") -> Scenario:
    return load_scenario(SCENARIOS / f"{name}.toml")


def start_of(sc: Scenario) -> State:
    return State(np.asarray(sc.robot_start, float).copy(), sc.shape_start)


def mismatched_world(sc: Scenario, gain: list[float], offset: list[float]) -> ServoMismatchPhysics:
    return ServoMismatchPhysics(KinematicPhysics(sc.robot, start_of(sc)), gain, offset)


#: Servos a few percent apart with small offsets (the seed paper's complaint).
GAIN = [1.061, 1.062, 1.003, 0.957]
OFFSET = [-0.178, -0.047, -0.037, -0.182]
