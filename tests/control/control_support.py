"""Shared worlds of the executor tests: small scenarios, seeded servo mismatch."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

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


def benchmark_friction_config(sc: Scenario, seed: int) -> Any:
    """``sc``'s friction physics with benchmarks/closed_loop.py's draw for ``seed``: servo
    gains 0.9-1.1, offsets +-0.2 rad/s, the three friction coefficients scaled 0.75-1.25."""
    rng = np.random.default_rng(seed)
    gain, offset = rng.uniform(0.9, 1.1, 4), rng.uniform(-0.2, 0.2, 4)
    mu = rng.uniform(0.75, 1.25, 3)
    p = sc.physics.with_model("friction")
    return replace(
        p,
        mu_wheel_desk=p.mu_wheel_desk * mu[0],
        mu_wheel_sheet=p.mu_wheel_sheet * mu[1],
        mu_sheet_desk=p.mu_sheet_desk * mu[2],
        wheel_speed_gain=tuple(float(v) for v in gain),
        wheel_speed_offset=tuple(float(v) for v in offset),
        seed=seed,
    )
