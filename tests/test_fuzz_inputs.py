"""Seeded random mutations of scenario and plan dictionaries: only the project's errors escape.

Each mutation picks a random place in a valid scenario (or plan) and deletes it, replaces it with
a hostile value (wrong type, NaN, 1e308, 5e-324, a 400-digit integer, a nested list, ...) or adds
an unknown key. The loader must either accept the result or raise a MobipulatorError; an
accepted scenario must survive ``validate``'s clearance report and an accepted plan a short
simulation against it.
"""

from __future__ import annotations

import copy
import json
import random
import tomllib
from pathlib import Path
from typing import Any

import pytest

from mobipulator.constraints import clearance_matrix
from mobipulator.errors import MobipulatorError
from mobipulator.scenario import default_scenario, scenario_from_dict
from mobipulator.schedule import Plan
from mobipulator.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
SCENARIO: dict[str, Any] = tomllib.loads((ROOT / "scenarios" / "a4-carry.toml").read_text())
SCENARIO["obstacles"] = [
    {"name": "mug", "polygon": [[0.62, 0.05], [0.70, 0.05], [0.70, 0.12], [0.62, 0.12]]}
]
SCENARIO["planner"] = {"name": "seed", "time_budget": 2.0}
SCENARIO["sensing"] = {"rate_hz": 10.0, "latency_s": 0.08, "dropout": 0.1, "seed": 3}
PLAN: dict[str, Any] = json.loads((ROOT / "plans" / "parallel-park.json").read_text())

HOSTILE: list[Any] = [
    None,
    True,
    False,
    "",
    "abc",
    "0.5",
    [],
    {},
    [[[]]],
    0,
    -1,
    1,
    0.0,
    -0.0,
    1e308,
    -1e308,
    5e-324,
    float("nan"),
    float("inf"),
    10**400,
    -(10**400),
    [0.1, 0.2],
    [0.1, 0.2, 0.3, 0.4, 0.5],
    [float("nan")] * 3,
    [1e308] * 3,
    ["A4"],
    {"x": 1},
]


def places(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a value inside ``node`` (dict keys and list indices)."""
    out = [path]
    if isinstance(node, dict):
        for k, v in node.items():
            out += places(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += places(v, (*path, i))
    return out


def mutate(data: dict[str, Any], rng: random.Random) -> dict[str, Any]:
    d = copy.deepcopy(data)
    for _ in range(rng.randint(1, 3)):
        path = rng.choice(places(d)[1:])
        parent = d
        for k in path[:-1]:
            parent = parent[k]
        last = path[-1]
        op = rng.random()
        if op < 0.15 and isinstance(parent, dict):
            del parent[last]
        elif op < 0.25 and isinstance(parent, dict):
            parent[f"unknown_{rng.randint(0, 9)}"] = rng.choice(HOSTILE)
        elif (
            op < 0.4
            and isinstance(parent[last], (int, float))
            and not isinstance(parent[last], bool)
        ):
            parent[last] = parent[last] * rng.choice([-1, 0, 1e-9, 1e9, 1e300, 10**30])
        else:
            parent[last] = copy.deepcopy(rng.choice(HOSTILE))
    return d


@pytest.mark.parametrize("seed", range(4))
def test_mutated_scenarios_raise_only_project_errors(seed: int) -> None:
    rng = random.Random(seed)
    accepted = 0
    for _ in range(300):
        data = mutate(SCENARIO, rng)
        try:
            sc = scenario_from_dict(data, source="fuzz.toml")
        except MobipulatorError as exc:
            assert "\n" not in str(exc) and len(str(exc)) < 1000
            continue
        accepted += 1
        M = clearance_matrix(sc.world, sc.robot, sc.robot_start, sc.shape_start)
        assert M.min() >= 0  # an accepted start satisfies every constraint
    assert accepted < 300  # the mutations do reach the checks


@pytest.mark.parametrize("seed", range(4))
def test_mutated_plans_raise_only_project_errors(seed: int) -> None:
    rng = random.Random(1000 + seed)
    sc = default_scenario()
    for _ in range(300):
        data = mutate(PLAN, rng)
        try:
            plan = Plan.from_dict(data, source="fuzz.json")
        except MobipulatorError as exc:
            assert "\n" not in str(exc) and len(str(exc)) < 1000
            continue
        try:
            plan.check_speed_limit(sc.robot)
            result = simulate(sc, plan, sample_step=0.5)
        except MobipulatorError:
            continue
        assert result.end_time <= plan.duration + 1e-9
