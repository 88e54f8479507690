"""What every planner returns, and the registry of planners (OMPL-style roles).

A planner takes a :class:`~mobipulator.scenario.Scenario` and a budget, and returns a
:class:`PlanningResult`: a status, the reason, the plan (the schedule file of
mobipulator.schedule), the state the planner predicts at the end (which the exact simulator must
reproduce to 1e-6), statistics, and how much of its budget it used (:mod:`.budget`).

The budget is wall-clock seconds (``time_budget``) or, with ``work_budget``, a count of work
units, and then the answer is the same on any machine at any load (``time_budget`` stays as the
wall-clock safety cap). A planner runs its search inside :func:`budget_clock`'s clock and reads
the time with :func:`mobipulator.planning.budget.now`; :func:`finish_result` attaches the
report.

:data:`PLANNERS` is the one registry of planners: the CLI's ``--planner`` choices, scenario
files' ``[planner] name``, campaigns and the closed loop (``ExecutorOptions.planner_name``) all
read it (it lives in :mod:`mobipulator.planning.registry`, which imports no planner). A new
planner is one module with a class and one :func:`register_planner` call (docs/extending.md).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from mobipulator.errors import InvalidTypeError, InvalidValueError, is_finite_number
from mobipulator.planning.budget import BudgetReport, Clock, check_work_budget
from mobipulator.planning.registry import PLANNERS as PLANNERS
from mobipulator.planning.registry import register_planner as register_planner
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan
from mobipulator.state import State


class PlanningStatus(enum.Enum):
    """How a planning run ended.

    EXACT: the plan reaches the goal within the scenario's tolerance.
    APPROXIMATE: the plan is valid and gets as close as the planner could, not within tolerance.
    TIMEOUT: the budget (time or work) ran out; the plan (possibly empty) is the best found so
        far (``PlanningResult.budget.ended_by`` says which).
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
        budget: the budget's kind, the work units used and what ended the plan (None from a
            planner that does not report it).
    """

    status: PlanningStatus
    reason: str
    plan: Plan
    predicted_final: State
    planning_time: float
    stats: dict[str, Any] = field(default_factory=dict)
    budget: BudgetReport | None = None

    @property
    def succeeded(self) -> bool:
        return self.status is PlanningStatus.EXACT


class Planner(Protocol):
    """A planner: ``plan(scenario, time_budget, work_budget=None) -> PlanningResult``.

    ``time_budget`` [s] bounds the wall-clock time; with ``work_budget`` (work units, see
    :mod:`mobipulator.planning.budget`) the work bounds the plan and ``time_budget`` is only the
    safety cap."""

    name: str

    def plan(
        self, scenario: Scenario, time_budget: float = ..., work_budget: int | None = ...
    ) -> PlanningResult: ...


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


def budget_clock(scenario: Any, time_budget: Any, work_budget: Any = None) -> Clock:
    """Check a ``plan``'s arguments (:func:`check_planning_arguments`, and ``work_budget`` a
    whole number >= 1 or None) and start its clock; run the planner inside ``clock.active()``
    and build the plan's budget (in the clock's seconds) from ``clock.seconds``."""
    wall = check_planning_arguments(scenario, time_budget)
    return Clock(wall, check_work_budget(work_budget))


def finish_result(result: PlanningResult, clock: Clock) -> PlanningResult:
    """``result`` with the wall-clock ``planning_time`` and the clock's :class:`BudgetReport`."""
    report = clock.report(result.status is PlanningStatus.TIMEOUT)
    return replace(result, planning_time=report.wall_s, budget=report)


def make_planner(name: str, **options: Any) -> Planner:
    """Instantiate a registered planner by name with its options."""
    planner: Planner = PLANNERS.load(name)(**options)
    return planner
