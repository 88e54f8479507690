"""The closed loop's replanner: plans from the estimate through the planner registry.

:func:`plan_once` asks the registered planner ``ReplanOptions.planner_name``
(:data:`~mobipulator.planning.base.PLANNERS`) for a plan from a state, with the scenario's
margins widened and the budget of :func:`plan_budget`; warm-started replans go through
:func:`~mobipulator.planning.warm.warm_replan` with the same planner. :class:`Replanner` decides
when and how: the first plan, replans after a tube exit (wider carry arcs) or a refused command
(wider margins), counted against ``max_replans`` unless the sheet came closer, a longer retry
for a partial plan, the small recovery move when the start breaks a constraint by a little
(``recover_start``) and the plan back to the start when the run gives up farther from the goal
than it started (``retreat``).
"""

from __future__ import annotations

import math
import time as wallclock
from dataclasses import replace
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.constraints import CONSTRAINTS
from mobipulator.control.drive import Drive, RunStopped
from mobipulator.control.estimator import SHEET
from mobipulator.control.options import ExecutorOptions
from mobipulator.control.recovery import WALK, find_recovery, follow
from mobipulator.control.tracker import BLOCKED, LEFT_TUBE, Tracker
from mobipulator.control.tracking import PlanReference
from mobipulator.errors import PlanFormatError
from mobipulator.planning.base import PlanningStatus, make_planner
from mobipulator.planning.budget import SECONDS_PER_UNIT
from mobipulator.planning.search import SearchOptions
from mobipulator.planning.warm import PreviousPlan, warm_replan
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: Part of the planner's reason when the start breaks a constraint.
BROKEN_START = "the start breaks a constraint"
_TIMEOUT = PlanningStatus.TIMEOUT.value
#: Recovery moves tried in a row before a plan is given up: the first one is chosen on an
#: estimate that may still be a millimetre or two off (just after a reacquisition), and the
#: planner may refuse its end by a fraction of a millimetre.
RECOVERIES = 2
#: Refused commands in a row on a hand or a foot after which the replan first makes room
#: (:meth:`Replanner.reposition`): one refusal may be the estimate's noise.
REPOSITION_AFTER = 2
#: The contact constraints (hands on the sheet, feet off it).
CONTACT_NAMES = tuple(c.name for c in CONSTRAINTS[:4])


def timed_out(reason: str) -> bool:
    """Whether :func:`plan_once`'s reason is a timeout's (a partial plan), warm-started or
    not."""
    head = reason.split(": ", 1)[0]  # "timeout" or "<warm start>, timeout"
    return head == _TIMEOUT or head.endswith(f", {_TIMEOUT}")


def planning_scenario(scenario: Scenario, start: State, margin: float) -> Scenario:
    """The task the executor plans: from ``start`` to the scenario's goal, every margin widened
    by ``margin`` [m]."""
    m = scenario.world.margins
    world = replace(
        scenario.world,
        margins=replace(
            m,
            hands=m.hands + margin,
            feet=m.feet + margin,
            desk=m.desk + margin,
            sheet=m.sheet + margin,
            obstacles=m.obstacles + margin,
        ),
    )
    return replace(
        scenario,
        world=world,
        robot_start=np.asarray(start.T_desk_robot, dtype=float),
        sheet_start=np.asarray(start.T_desk_sheet, dtype=float),
    )


def planner_options(options: ExecutorOptions) -> dict[str, Any]:
    """The planner's options the executor plans with (the search planner's carry speed is
    ``speed_fraction``; another planner gets ``options.planner`` as it is)."""
    ro = options.replanner
    if ro.planner_name != "search":
        return dict(ro.planner)
    return {"speed_fraction": ro.speed_fraction, **dict(ro.planner)}


def plan_budget(options: ExecutorOptions, budget_s: float) -> tuple[float, int | None]:
    """(wall-clock seconds, work units or None) of a plan with budget ``budget_s`` [s]."""
    bo = options.budget
    if bo.budget_kind == "time":
        return budget_s, None
    return max(bo.wall_cap_s, budget_s), max(1, round(budget_s / SECONDS_PER_UNIT))


def plan_once(
    scenario: Scenario,
    start: State,
    options: ExecutorOptions,
    budget: float,
    margin: float,
    previous: PreviousPlan | None = None,
    radius_scale: float = 1.0,
) -> tuple[Plan | None, str, float]:
    """Plan from ``start`` (robot, shape): the plan (None when none), the reason, wall time.
    With ``previous``, warm-started (:func:`~mobipulator.planning.warm.warm_replan`);
    ``radius_scale`` multiplies the planner's turning radius."""
    sc = planning_scenario(scenario, start, margin)
    opts = planner_options(options)
    name = options.replanner.planner_name
    if radius_scale != 1.0 and name == "search":
        base = float(opts.get("turning_radius", SearchOptions.turning_radius))
        opts["turning_radius"] = base * radius_scale
    t0 = wallclock.perf_counter()
    wall, work = plan_budget(options, budget)
    try:
        if previous is not None:
            result = warm_replan(sc, previous, wall, opts, planner=name, work_budget=work)
        else:
            result = make_planner(name, **opts).plan(sc, time_budget=wall, work_budget=work)
    except PlanFormatError as exc:
        # A planner that builds a malformed plan (a segment out of range) is a failed plan
        # with its reason, not the end of the run: the executor stands still and decides.
        return None, f"the planner's plan is malformed: {exc}", wallclock.perf_counter() - t0
    spent = wallclock.perf_counter() - t0
    usable = result.status in (
        PlanningStatus.EXACT,
        PlanningStatus.APPROXIMATE,
        PlanningStatus.TIMEOUT,
    )
    plan = result.plan if usable and result.plan.segments else None
    how = result.stats.get("warm_start")
    reason = f"{result.status.value}: {result.reason}"
    return plan, reason if how is None else f"{how}, {reason}", spent


#: One planning attempt: (plan, reason, wall time [s], radius scale used, timed out, margin [m]).
Attempt = tuple[Plan | None, str, float, float, bool, float]


class Replanner:
    """Plans for one run (see the module docstring). ``replans`` counts the replans made,
    ``planning_time`` [s] the wall-clock time spent planning; ``can_retreat`` is set when the
    run gives up for want of a plan (the estimate is still good)."""

    def __init__(
        self, drive: Drive, tracker: Tracker, scenario: Scenario, options: ExecutorOptions
    ) -> None:
        self.drive, self.tracker = drive, tracker
        self.sc = scenario
        self.options = options
        self.o = options.replanner
        self.settle_s = options.settle_s
        self.replans = 0
        self.counted_replans = 0
        self.radius_scale = 1.0
        self.replan_distance = math.inf  # the sheet's distance to its goal at the last plan
        self.planning_time = 0.0
        self.blocked_in_a_row = 0
        self.rejoins_in_a_row = 0
        self.start_sheet: FloatArray | None = None  # the estimated sheet after the first settle
        self.start_distance = math.inf
        self.best_sheet: FloatArray | None = None  # the estimated sheet nearest its goal
        self.best_distance = math.inf
        self.can_retreat = False  # the stop is the planner's (the estimate is still good)

    def started(self) -> None:
        """The first settle is over: remember where the sheet starts."""
        _, ep0, ea0 = self.drive.estimated_error()
        self.replan_distance = ep0 + 0.1 * ea0
        self.start_distance = self.replan_distance
        self.start_sheet = self.drive.est.x[SHEET].copy()
        self.note_best()

    def attempt(self, start: State, budget: float, previous: PreviousPlan | None = None) -> Attempt:
        """One planning attempt from ``start``: with the carry arcs widened by
        ``radius_scale``, falling back on the planner's own radius when that finds nothing or
        only a partial plan (timeout), and on the scenario's margins when nothing is found."""
        sc, o = self.sc, self.options
        margin = self.o.plan_margin_m * (1 + min(self.blocked_in_a_row, 3))
        scale = self.radius_scale
        plan, reason, spent = plan_once(sc, start, o, budget, margin, previous, scale)
        partial = timed_out(reason)
        if scale > 1.0 and (plan is None or partial):
            plan2, reason2, spent2 = plan_once(sc, start, o, budget, margin, previous)
            spent += spent2
            if plan2 is not None and (plan is None or not timed_out(reason2)):
                plan, reason, scale = plan2, reason2, 1.0
                partial = timed_out(reason)
        if plan is None and margin > 0:
            margin = 0.0
            plan, reason, spent2 = plan_once(sc, start, o, budget, 0.0, previous)
            spent += spent2
            partial = timed_out(reason)
        return plan, reason, spent, scale, partial, margin

    def plan(
        self,
        budget: float,
        why: str,
        previous: PreviousPlan | None = None,
        retry: bool = False,
        retry_budget: float | None = None,
    ) -> PlanReference | None:
        """Plan from the estimate with the margins widened by ``plan_margin_m`` (times one more
        for every replan in a row caused by a refused command, up to 4: the plan that led to a
        boundary once will not be tried at the same distance again), or, failing that, with the
        scenario's margins (:meth:`attempt`). With ``retry_budget``, an attempt that found
        nothing or only a partial plan (the budget ran out: a loaded machine expands few nodes
        in it) is made again, cold, with that budget; the robot stands still meanwhile."""
        d = self.drive
        self.note_best()
        start = d.est.state
        plan, reason, spent, scale, partial, margin = self.attempt(start, budget, previous)
        for _ in range(RECOVERIES):
            if not self.recovered(plan, reason):
                break
            # A small move put the hands back on the sheet (or the feet off it): plan from
            # there instead of giving up.
            start = d.est.state
            plan, reason, spent2, scale, partial, margin = self.attempt(start, budget, previous)
            spent += spent2
            if not why.endswith("(after a recovery move)"):
                why = f"{why} (after a recovery move)"
        if retry_budget is not None and (plan is None or partial):
            plan2, reason2, spent2, scale2, _, margin2 = self.attempt(start, retry_budget)
            spent += spent2
            if plan2 is not None:
                plan, reason, scale, margin, previous = plan2, reason2, scale2, margin2, None
            why = f"{why} (again, with {retry_budget:g} s)"
            retry = True
        self.planning_time += spent
        now = d.physics.time
        rec = d.rec
        tau = self.tracker.tau
        if plan is None:
            rec.event(
                now,
                "plan-failed",
                f"{why}: {reason}",
                replan=bool(rec.plans),
                retry=retry,
                margin_m=margin,
                progress_s=tau,
                start_robot=[float(v) for v in start.T_desk_robot],
                start_sheet=[float(v) for v in start.T_desk_sheet],
            )
            return None
        rec.plan(now, plan, start)
        rec.event(
            now,
            "plan" if not rec.plans[:-1] else "replan",
            why,
            duration_s=plan.duration,
            segments=len(plan.segments),
            planning_time_s=spent,
            margin_m=margin,
            retry=retry,
            warm_start=reason.split(",")[0] if previous is not None else None,
            progress_s=tau if rec.plans[:-1] else None,
            radius_scale=scale,
        )
        return PlanReference(plan, start)

    def recovered(self, plan: Plan | None, reason: str) -> bool:
        """Whether a recovery move was made for a planning attempt that found no ``plan``
        because its start breaks a constraint (``reason``, the planner's), with
        ``recover_start`` on."""
        if plan is not None or BROKEN_START not in reason or not self.o.recover_start:
            return False
        return self.recover()

    def recover(self, need: float = 0.0) -> bool:
        """An estimate that breaks a contact constraint or a wheel's place on the desk by a
        little (the robot slid over the sheet, a foot skidded to the desk's edge, at the start
        or in the middle of a plan), or, with ``need`` [m], that leaves a hand, a foot or a
        wheel less room than that: the smallest recovery move of
        :func:`~mobipulator.control.recovery.find_recovery` (straight, a hand turn, a turn and
        slide, a small park, a hand walk; certified by the planner's motion validator),
        followed (a walk, or a move for room, as certified:
        :func:`~mobipulator.control.recovery.follow`), then a settle. False when none passes
        (or nothing is short)."""
        d = drive = self.drive
        move = find_recovery(drive, self.options.corrector, need)
        if move is None:
            return False
        what = (
            f"gives every wheel {need * 1000:.0f} mm of room from the sheet's and the desk's edges"
            if need > 0
            else "puts the wheels back on their sides of the sheet's and the desk's edges"
        )
        room = {"need_m": need} if need > 0 else {}
        d.rec.event(
            d.physics.time,
            "recovery",
            f"a {move.kind} move of {move.size * 1000:.1f} mm {what}",
            broken_m=move.broken_m,
            **room,
        )
        if move.kind == WALK or need > 0:
            # A walk pivots about a pinned hand, and the room before a replan is made for a
            # hand or foot inside the band the estimate cannot resolve: the tracker's feedback
            # nudges that hand deeper at the first step and its check cuts the move there.
            # Made as certified instead; the other moves as before, with the feedback.
            cut = follow(d, move)
            if cut is not None:
                d.rec.event(d.physics.time, "recovery-cut", cut)
        else:
            self.tracker.follow_moves(list(move.moves))
        d.stand_still(self.settle_s)
        return True

    def reposition(self, why: str) -> None:
        """Before the replan after a second refused command in a row on a hand or a foot
        (``why``): when a hand or foot is nearer its edge than the margin the replan widens
        to, a recovery move that gives it that room first (a hand at a sheet corner: the plans
        from there start pinned by two edges, and each is refused again within a second
        where the sheet lags the hands)."""
        if not self.o.recover_start or self.blocked_in_a_row < REPOSITION_AFTER:
            return
        if not any(f"{BLOCKED} {name} " in why for name in CONTACT_NAMES):
            return
        self.recover(self.o.plan_margin_m * (1 + min(self.blocked_in_a_row, 3)))

    def replan(self, why: str) -> PlanReference | None:
        """Plan again after ``why`` (a tube exit, a refused command, an error too large to
        correct); raises :class:`~mobipulator.control.drive.RunStopped` when the replans
        allowed are spent."""
        # A replan after which the sheet came replan_progress_m closer to its goal than at the
        # last one is not counted against max_replans (a plan the skid keeps leaving is still
        # worth replanning while it brings the sheet on); at most max_total_replans in all.
        o = self.o
        _, ep, ea = self.drive.estimated_error()
        distance = ep + 0.1 * ea
        progress = self.replan_distance - distance >= o.replan_progress_m
        if self.replans >= o.max_total_replans:
            self.can_retreat = True
            raise RunStopped(
                f"{why}, and the {o.max_total_replans} replans allowed in all are spent"
            )
        if progress:
            self.replan_distance = distance
        else:
            if self.counted_replans >= o.max_replans:
                self.can_retreat = True
                raise RunStopped(f"{why}, and the {o.max_replans} replans allowed are spent")
            self.counted_replans += 1
            self.replan_distance = min(self.replan_distance, distance)
        self.replans += 1
        self.blocked_in_a_row = self.blocked_in_a_row + 1 if why.startswith(BLOCKED) else 0
        if LEFT_TUBE in why:
            # The plan was not followed, most likely a held turn that skidded: the next plans
            # carry on wider arcs (a skid sets in above a curvature), up to radius_scale_max.
            self.radius_scale = min(self.radius_scale * o.radius_growth, o.radius_scale_max)
        self.drive.stand_still(self.settle_s)
        self.reposition(why)
        previous = None
        warm = o.warm_start and self.rejoins_in_a_row < o.max_rejoins_in_a_row
        r = self.tracker.ref
        if warm and r is not None:
            previous = PreviousPlan(r.plan, State(r.T[0].copy(), r.S[0].copy()), self.tracker.tau)
        # A replan that finds nothing or only a partial plan in its short budget (a loaded
        # machine expands few nodes in it) is made again with the first plan's budget.
        bo = self.options.budget
        longer = bo.plan_budget_s if bo.plan_budget_s > bo.replan_budget_s else None
        ref = self.plan(bo.replan_budget_s, why, previous, retry_budget=longer)
        events = self.drive.rec.events
        last = events[-1] if events else None
        rejoined = (
            last is not None and last.kind == "replan" and last.data.get("warm_start") == "rejoin"
        )
        self.rejoins_in_a_row = self.rejoins_in_a_row + 1 if rejoined else 0
        return ref

    def plan_back(self, back: Scenario, start: State) -> tuple[Plan | None, str, float]:
        """The retreat's plan from ``start`` (the plan, the planner's reason, the wall time
        [s] spent), with the
        margins widened by ``plan_margin_m`` or, when that finds nothing, the scenario's (as
        :meth:`attempt`: a recovery move leaves the wheels only 2 mm inside)."""
        budget = self.options.budget.plan_budget_s
        plan, why, spent = plan_once(back, start, self.options, budget, self.o.plan_margin_m)
        if plan is None and self.o.plan_margin_m > 0:
            plan, why, again = plan_once(back, start, self.options, budget, 0.0)
            spent += again
        self.planning_time += spent
        return plan, why, spent

    def retreat(self) -> None:
        """After giving up farther from the goal than at the start: one plan back to the best
        state seen, or to the sheet's start, followed once (see ``ReplanOptions.retreat``)."""
        d = self.drive
        _, ep, ea = d.estimated_error()
        if self.start_sheet is None or ep + 0.1 * ea <= self.start_distance:
            return
        start = d.est.state
        plan, why, spent, to = None, "", 0.0, ""
        for label, back in self.retreat_targets():
            to = label
            plan, why, spent = self.plan_back(back, start)
            for _ in range(RECOVERIES):
                if not self.recovered(plan, why):
                    break
                # The run often gives up because the estimate broke a constraint (a hand past
                # the sheet's edge): the same small move that saves a replan lets the retreat
                # plan.
                start = d.est.state
                plan, why, spent = self.plan_back(back, start)
            if plan is not None:
                break
        now = d.physics.time
        if plan is None:
            d.rec.event(now, "retreat-failed", f"no plan back to the start: {why}")
            return
        d.rec.plan(now, plan, start)
        d.rec.event(
            now,
            "retreat",
            f"giving up farther from the goal than at the start: back to {to}",
            duration_s=plan.duration,
            planning_time_s=spent,
        )
        d.deadline = max(d.deadline, now + 2.0 * plan.duration + 5.0)
        cut = self.tracker.track(PlanReference(plan, start))
        if cut is not None:
            d.rec.event(d.physics.time, "retreat-cut", cut)
        d.stand_still(self.settle_s)

    def retreat_targets(self) -> list[tuple[str, Scenario]]:
        """The tasks the retreat plans, in turn: back to the best state seen when it is
        nearer the goal than the start by more than the tolerance the plan may miss by, then
        back to the start, moved towards the goal by twice that tolerance (at most half the
        way): either way the sheet ends no farther from the goal than it started."""
        assert self.start_sheet is not None
        goal = np.asarray(self.sc.sheet_goal, dtype=float)
        delta = goal - self.start_sheet
        delta[2] = float(se2.wrap_angle(delta[2]))
        tp, ta = self.sc.tolerance
        dist = float(np.hypot(delta[0], delta[1]))
        k = min(0.5, max(2 * tp / dist if dist > 0 else 0.0, 2 * ta / max(abs(delta[2]), 1e-9)))
        out = []
        if self.best_sheet is not None and self.best_distance + tp + 0.1 * ta < self.start_distance:
            out.append(("the best state seen", replace(self.sc, sheet_goal=self.best_sheet)))
        out.append(("the start", replace(self.sc, sheet_goal=self.start_sheet + k * delta)))
        return out

    def note_best(self) -> None:
        """Keep the estimated sheet when it is the nearest its goal so far (position plus
        0.1 m per radian), for the retreat: called where the estimate has settled (the start,
        every plan)."""
        _, ep, ea = self.drive.estimated_error()
        if ep + 0.1 * ea < self.best_distance:
            self.best_distance = ep + 0.1 * ea
            self.best_sheet = self.drive.est.x[SHEET].copy()
