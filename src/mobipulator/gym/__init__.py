"""Gymnasium environments of mobipulator: ``import mobipulator.gym`` registers them.

- ``mobipulator/SheetToGoal-v0``: :class:`~mobipulator.gym.env.SheetToGoalEnv` (docs/gym.md);
  ``gymnasium.make("mobipulator/SheetToGoal-v0", physics="friction")``.
- :mod:`~mobipulator.gym.agents`: the search planner and the seed policy as baseline agents.

Needs the ``gym`` extra (``pip install 'mobipulator[gym]'``).
"""

from __future__ import annotations

from mobipulator.errors import MissingDependencyError

try:
    import gymnasium
except ImportError:
    raise MissingDependencyError(
        "mobipulator.gym needs Gymnasium: pip install 'mobipulator[gym]'"
    ) from None

ENV_ID = "mobipulator/SheetToGoal-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="mobipulator.gym.env:SheetToGoalEnv")

__all__ = ["ENV_ID"]
