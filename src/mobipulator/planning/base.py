"""What every planner returns, and the registry of planners (OMPL-style roles).

A planner takes a :class:`~mobipulator.scenario.Scenario` and returns a :class:`PlanningResult`:
a status, the reason, the plan (the schedule file of mobipulator.schedule), the state the planner
predicts at the end (which the exact simulator must reproduce to 1e-6), and statistics.
"""

from __future__ import annotations

import enum
import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from mobipulator.errors import InvalidTypeError, InvalidValueError, is_finite_number
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan
from mobipulator.state import State


class PlanningStatus(enum.Enum):
    """How a planning run ended.

    EXACT: the plan reaches the goal within the scenario's tolerance.
    APPROXIMATE: the plan is valid and gets as close as the planner could, not within tolerance.
    TIMEOUT: the time budget ran out; the plan (possibly empty) is the best found so far.
    INFEASIBLE: the task cannot be done (goal off the desk, sheet too narrow for the hands, an
        obstacle on the goal, ...), reported at once; or the planner proved no plan exists.
    STUCK: a policy (the seed paper's) stopped where it could make no further progress.
    """

    EXACT = "exact"
    APPROXIMATE = "approximate"
    TIMEOUT = "timeout"
    INFEASIBLE = "infeasible"
    STUCK = "stuck"


@dataclass(frozen=True)
class PlanningResult:
    """Outcome of a planner.

    Attributes:
        status: see :class:`PlanningStatus`.
        reason: one sentence a user can act on.
        plan: the schedule (empty when nothing was found).
        predicted_final: the state the planner predicts at the end of ``plan``.
        planning_time: wall-clock seconds spent.
        stats: counts (nodes expanded, switches, reversals, ...), planner-specific.
    """

    status: PlanningStatus
    reason: str
    plan: Plan
    predicted_final: State
    planning_time: float
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def succeeded(self) -> bool:
        return self.status is PlanningStatus.EXACT


class Planner(Protocol):
    """A planner: ``plan(scenario, time_budget) -> PlanningResult``."""

    name: str

    def plan(self, scenario: Scenario, time_budget: float = ...) -> PlanningResult: ...


#: name -> "module:attribute" of a class whose constructor takes keyword options.
PLANNERS: dict[str, str] = {
    "search": "mobipulator.planning.search:SearchPlanner",
    "seed": "mobipulator.planning.seed_policy:SeedPolicy",
}


class UnknownOptionError(InvalidValueError, TypeError):
    """A planner was given an option it does not have (the same error for every planner)."""


def check_options(planner: str, options: Mapping[str, Any], known: set[str]) -> None:
    """Refuse an option ``planner`` does not know with :class:`UnknownOptionError`."""
    unknown = sorted(set(options) - known)
    if unknown:
        raise UnknownOptionError(
            f"{planner} planner option {unknown[0]}",
            options[unknown[0]],
            f"one of {sorted(known)} (unknown option {unknown[0]!r})",
        )


def check_planning_arguments(scenario: Any, time_budget: Any) -> float:
    """The arguments of every ``Planner.plan``: a Scenario and a budget [s]; returns the budget.

    Raises InvalidTypeError for a scenario that is not one (``plan("sc")``) and
    InvalidValueError for a budget that is not a finite number of seconds > 0 (``True`` is not).
    """
    if not isinstance(scenario, Scenario):
        raise InvalidTypeError("scenario", scenario, "a mobipulator.scenario.Scenario")
    if not is_finite_number(time_budget) or time_budget <= 0:
        raise InvalidValueError("time_budget", time_budget, "a finite number of seconds > 0")
    return float(time_budget)


def make_planner(name: str, **options: Any) -> Planner:
    """Instantiate a registered planner by name with its options."""
    if not isinstance(name, str) or name not in PLANNERS:
        raise InvalidValueError("planner", name, f"one of {sorted(PLANNERS)}")
    module, attr = PLANNERS[name].split(":")
    cls = getattr(importlib.import_module(module), attr)
    planner: Planner = cls(**options)
    return planner
