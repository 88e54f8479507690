"""Planning budgets: wall-clock seconds, or a count of work that gives the same answer anywhere.

A planner bounded by the wall clock finds less on a loaded machine (fewer expansions fit in its
seconds), so its answer depends on the machine. A planner bounded by **work** stops after a
fixed amount of computation instead, and its answer is a pure function of its inputs: the same
plan, bit for bit, on a laptop, a loaded CI runner or a cluster node.

The count is the **work unit**: one budget check made by a planner's inner loops (each node the
search expands, each state the sheet-space search expands, each tracking step, each cell of the
feasibility proofs, each exact check of the seed policy reads the clock once or a few times;
every read is one unit). The planners read the clock through :func:`now`; while a
:class:`Clock` with a work budget is active (:meth:`Clock.active`), :func:`now` returns virtual
seconds, :data:`SECONDS_PER_UNIT` per read, so every share and margin the planners compute from
their budget keeps its meaning. Computations cached per process (the regrasp graphs) run
uncounted (:func:`uncounted`): the first plan of a process and the tenth count the same work.

The wall clock stays as an outer safety cap: when it passes, :func:`now` jumps past every
deadline, the planner stops as it does when time runs out, and the result's
:class:`BudgetReport` says the wall clock, not the work budget, ended the plan (then the answer
is no longer machine-independent, and says so).

A wall-clock budget counts the work units too (``BudgetReport.work_used``), which tells how
large a work budget matches a time budget on this machine.

**Cancellation.** A plan started inside :func:`cancellable` (``with cancellable(event):``)
ends at its next budget check once ``event`` is set: that read of the clock raises
:class:`PlanningCancelled` (its ``report`` says ``ended_by`` CANCELLED, with the work units and
wall seconds used), out of the planner's ``plan``. A budget check is one work unit, so the
bound is the longest stretch of planner code between two reads of the clock (a node's
expansion), not the budget. The console's Stop cancels a plan this way.
"""

from __future__ import annotations

import contextlib
import enum
import time
from collections.abc import Iterator
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, Protocol

from mobipulator.errors import InvalidValueError, MobipulatorError, is_finite_number

#: Virtual seconds per work unit: a work budget of N units is planned as N * SECONDS_PER_UNIT
#: seconds of the planner's clock (about the seconds an idle 2020s laptop core needs for it).
SECONDS_PER_UNIT = 5e-4

#: Added to the virtual clock when the wall-clock cap passes: beyond every deadline.
_OVERRUN_S = 1e9


class BudgetKind(enum.Enum):
    """What bounds a plan: TIME (wall-clock seconds) or WORK (work units, see module)."""

    TIME = "time"
    WORK = "work"


class EndedBy(enum.Enum):
    """What ended a plan.

    FINISHED: the planner stopped on its own (goal reached, proved infeasible, out of states)
        with budget left.
    WORK: the work budget ran out (the answer is machine-independent).
    WALL: the wall clock ran out: the time budget, or the safety cap of a work budget (then the
        answer depends on the machine's speed and load).
    CANCELLED: the plan was cancelled (:func:`cancellable`): no plan, :class:`PlanningCancelled`.
    """

    FINISHED = "finished"
    WORK = "work"
    WALL = "wall"
    CANCELLED = "cancelled"


@dataclass(frozen=True)
class BudgetReport:
    """How much of its budget a plan used, and what ended it.

    Attributes:
        kind: the budget's kind.
        limit: the budget: seconds (TIME) or work units (WORK).
        wall_cap_s: [s] the wall-clock limit (the budget itself for TIME, the cap for WORK).
        work_used: work units counted (for both kinds).
        wall_s: [s] wall-clock time spent.
        ended_by: see :class:`EndedBy`.
    """

    kind: BudgetKind
    limit: float
    wall_cap_s: float
    work_used: int
    wall_s: float
    ended_by: EndedBy

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind.value,
            "limit": self.limit,
            "wall_cap_s": self.wall_cap_s,
            "work_used": self.work_used,
            "wall_s": self.wall_s,
            "ended_by": self.ended_by.value,
        }


def check_work_budget(work_budget: Any) -> int | None:
    """``work_budget`` as an int >= 1, or None; InvalidValueError for anything else."""
    if work_budget is None:
        return None
    if (
        isinstance(work_budget, bool)
        or not is_finite_number(work_budget)
        or work_budget < 1
        or int(work_budget) != work_budget
    ):
        raise InvalidValueError("work_budget", work_budget, "a whole number of work units >= 1")
    return int(work_budget)


class CancelSignal(Protocol):
    """What cancels a plan: a :class:`threading.Event`, or anything with its ``is_set``."""

    def is_set(self) -> bool: ...


class PlanningCancelled(MobipulatorError):
    """A plan was cancelled (:func:`cancellable`) and ended at its budget check.

    Attributes:
        report: the budget used until then (``ended_by`` CANCELLED).
        checks: the number of the budget check that ended it (every read of the clock, also
            those :func:`uncounted` does not count as work).
    """

    def __init__(self, report: BudgetReport, checks: int) -> None:
        self.report = report
        self.checks = checks
        super().__init__(
            f"planning cancelled at its budget check {checks} (after {report.wall_s:.2f} s, "
            f"{report.work_used} work units)"
        )


class Clock:
    """The clock of one planning run: wall seconds (``work_units`` None) or counted work.

    Args:
        wall_s: [s] the time budget (TIME) or the wall-clock safety cap (WORK), > 0.
        work_units: the work budget, or None for a wall-clock budget.
        cancel: when set, the next :meth:`now` raises :class:`PlanningCancelled`; default: the
            event of the enclosing :func:`cancellable`, if any.
    """

    def __init__(
        self, wall_s: float, work_units: int | None = None, cancel: CancelSignal | None = None
    ) -> None:
        self.wall_s = float(wall_s)
        self.work_units = work_units
        self.cancel = cancel if cancel is not None else _CANCEL.get()
        self.count = 0
        self.checks = 0  # every read, counted or not (the cancellation's unit)
        self.capped = False
        self._frozen = 0
        self._wall_t0 = time.perf_counter()
        self._wall_end = self._wall_t0 + self.wall_s

    @property
    def kind(self) -> BudgetKind:
        return BudgetKind.TIME if self.work_units is None else BudgetKind.WORK

    @property
    def seconds(self) -> float:
        """[s of this clock] the budget the planner divides into its stages."""
        if self.work_units is None:
            return self.wall_s
        return self.work_units * SECONDS_PER_UNIT

    def now(self) -> float:
        """[s] this clock's time (one work unit counted); :class:`PlanningCancelled` once the
        clock's cancel event is set."""
        self.checks += 1
        if self.cancel is not None and self.cancel.is_set():
            raise PlanningCancelled(self._report(EndedBy.CANCELLED), self.checks)
        if self.work_units is None:
            self.count += 1
            return time.perf_counter()
        if not self._frozen:
            self.count += 1
        if not self.capped and time.perf_counter() > self._wall_end:
            self.capped = True
        return self.count * SECONDS_PER_UNIT + (_OVERRUN_S if self.capped else 0.0)

    def wall_elapsed(self) -> float:
        """[s] wall-clock time since the clock was made."""
        return time.perf_counter() - self._wall_t0

    def describe(self) -> str:
        """``"the time budget of 5 s"`` or ``"the work budget of 20000 units"`` (for reasons)."""
        if self.work_units is None:
            return f"the time budget of {self.wall_s:.3g} s"
        if self.capped:
            return f"the wall-clock cap of {self.wall_s:.3g} s (work budget {self.work_units})"
        return f"the work budget of {self.work_units} units"

    def report(self, timed_out: bool) -> BudgetReport:
        """The report of a run that ended now; ``timed_out``: the planner said its budget ran
        out (a TIMEOUT status)."""
        wall = self.wall_elapsed()
        if self.work_units is None:
            ran_out = timed_out or wall >= self.wall_s
            ended = EndedBy.WALL if ran_out else EndedBy.FINISHED
            limit = self.wall_s
        else:
            if self.capped:
                ended = EndedBy.WALL
            elif timed_out or self.count >= self.work_units:
                ended = EndedBy.WORK
            else:
                ended = EndedBy.FINISHED
            limit = float(self.work_units)
        return BudgetReport(self.kind, limit, self.wall_s, self.count, wall, ended)

    def _report(self, ended: EndedBy) -> BudgetReport:
        limit = self.wall_s if self.work_units is None else float(self.work_units)
        return BudgetReport(self.kind, limit, self.wall_s, self.count, self.wall_elapsed(), ended)

    @contextlib.contextmanager
    def active(self) -> Iterator[Clock]:
        """Make this the clock :func:`now` reads (in this thread / context) while inside."""
        token = _ACTIVE.set(self)
        try:
            yield self
        finally:
            _ACTIVE.reset(token)


_ACTIVE: ContextVar[Clock | None] = ContextVar("mobipulator_planning_clock", default=None)
_CANCEL: ContextVar[CancelSignal | None] = ContextVar("mobipulator_planning_cancel", default=None)


@contextlib.contextmanager
def cancellable(event: CancelSignal) -> Iterator[CancelSignal]:
    """Plans started inside (in this thread / context) end at their next budget check once
    ``event`` is set, raising :class:`PlanningCancelled` (see the module docstring)."""
    token = _CANCEL.set(event)
    try:
        yield event
    finally:
        _CANCEL.reset(token)


def now() -> float:
    """[s] the active planning clock's time (:class:`Clock`), else ``time.perf_counter()``.

    Planners compare it with deadlines made from earlier readings of the same clock."""
    clock = _ACTIVE.get()
    return time.perf_counter() if clock is None else clock.now()


def active_clock() -> Clock | None:
    """The active clock, or None outside a planning run."""
    return _ACTIVE.get()


def counts_work() -> bool:
    """True while a work budget bounds the active plan (then nothing may depend on the machine
    or on what the process did before: caches, imports)."""
    clock = _ACTIVE.get()
    return clock is not None and clock.work_units is not None


def describe_budget(fallback_s: float) -> str:
    """The active clock's :meth:`Clock.describe`, else ``"the time budget of <fallback_s> s"``."""
    clock = _ACTIVE.get()
    return f"the time budget of {fallback_s:.3g} s" if clock is None else clock.describe()


@contextlib.contextmanager
def uncounted() -> Iterator[None]:
    """Inside, the active work clock counts nothing (for computations cached per process, whose
    cost a later run would not pay); the wall-clock cap still applies."""
    clock = _ACTIVE.get()
    if clock is None or clock.work_units is None:
        yield
        return
    clock._frozen += 1
    try:
        yield
    finally:
        clock._frozen -= 1


__all__ = [
    "SECONDS_PER_UNIT",
    "BudgetKind",
    "BudgetReport",
    "CancelSignal",
    "Clock",
    "EndedBy",
    "PlanningCancelled",
    "active_clock",
    "cancellable",
    "check_work_budget",
    "counts_work",
    "describe_budget",
    "now",
    "uncounted",
]
