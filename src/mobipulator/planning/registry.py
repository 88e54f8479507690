"""The registry of planners: name -> planner class, imported when first used.

Kept apart from :mod:`mobipulator.planning.base` so that whatever only needs the names (the
scenario file's ``[planner] name``, the CLI's choices) imports no planner and no Scenario.
A registered class takes keyword options and has ``plan(scenario, time_budget, work_budget)``
(:class:`mobipulator.planning.base.Planner`).
"""

from __future__ import annotations

from typing import Any

from mobipulator.registry import Registry

#: The planners: name -> a class whose constructor takes keyword options (imported when used).
PLANNERS: Registry[Any] = Registry("planner")
PLANNERS.register(
    "search",
    "mobipulator.planning.search:SearchPlanner",
    "Hybrid A* over carries and regrasps with Reeds-Shepp expansion (default)",
)
PLANNERS.register(
    "seed",
    "mobipulator.planning.seed_policy:SeedPolicy",
    "the seed paper's policy: a Reeds-Shepp path followed by the two-hand maneuvers",
)


def register_planner(name: str, target: Any, description: str = "") -> None:
    """Add a planner to :data:`PLANNERS`: ``target`` a class or ``"module:Class"``."""
    PLANNERS.register(name, target, description)


__all__ = ["PLANNERS", "register_planner"]
