"""The executor: run a task on any Physics, open loop or closed through a Sensor.

One loop serves every world. It runs on the world's clock (``physics.time``): a simulator
advances in simulated time and nothing sleeps; the robot link advances in wall time. Each control
step of ``control_step_s`` (:meth:`~mobipulator.control.drive.Drive.tick`) it

1. computes the command: the plan's wheel speeds corrected by the feedback law of
   :mod:`~mobipulator.control.tracking` from the estimate (closed loop), or the plan's speeds
   alone (open loop);
2. refuses a command the constraints forbid at the estimate plus its uncertainty
   (:class:`~mobipulator.control.drive.SafetyFilter`): every clearance predicted after the step
   must exceed ``safety_sigmas`` standard deviations of the estimate, or at least not shrink (a
   plan may graze a boundary; it must not go deeper into the band the estimate cannot resolve);
3. steps the Physics, predicts the estimate, polls the Sensor and fuses what arrived
   (:class:`~mobipulator.control.estimator.PoseEstimator` compensates the latency);
4. watches the camera: no pose fused for ``camera_timeout_s`` is reported (predicting only) and
   the run stops once the estimate's uncertainty passes ``uncertainty_bound_m`` /
   ``uncertainty_bound_rad``; a world time past ``max_time_s`` stops it too.

Closed loop, the task is: settle (the estimate takes the first frames), plan from the estimate
with the registered planner ``planner_name``, track the plan; when the estimate leaves the tube
around the plan (``tube_position_m``, ``tube_angle_rad``, robot or sheet) or a command is
refused, stop and plan again from the estimate under ``replan_budget_s``. At the end of the
plan, the fine corrective phase: stand still for ``settle_s``, compare the estimated sheet with
its goal; within the finish tolerance (the scenario's, tightened to ``finish_tolerance``) the
arrival judge decides whether the run is done; otherwise one small move (by the hands alone, or
from the inverse kinematics: KINEMATICS.md §8), then settle and judge again, at most
``max_corrections`` times. An error beyond ``correction_radius_m`` / ``correction_angle_rad`` is
planned for instead.

The closed loop is a coordinator (:class:`_ClosedLoop`) of roles with one job each
(docs/layout.md): the :class:`~mobipulator.control.drive.Drive` (one control step, the
estimate, the safety filter, the record), the :class:`~mobipulator.control.tracker.Tracker`
(following a plan), the :class:`~mobipulator.control.replanning.Replanner` (plans through the
planner registry, recovery, retreat), the :class:`~mobipulator.control.correction.Corrector`
(the corrective moves) and the :class:`~mobipulator.control.arrival.ArrivalJudge` (the honest
finish). Their options are grouped the same way (:mod:`~mobipulator.control.options`).

The planner runs while the robot stands still; its wall-clock time is reported apart from the
world time. A plan cancelled by the caller (inside
:func:`~mobipulator.planning.budget.cancellable`: the console's Stop) ends at its next budget
check and the run stops as on any :class:`RunStopped`, without the retreat: the wheels still,
the result, events and trace kept. The result's status is judged on the TRUE final state of
the world (:class:`~mobipulator.control.result.RunStatus`).
"""

from __future__ import annotations

import math

import numpy as np

from mobipulator.control.arrival import ArrivalJudge
from mobipulator.control.correction import Corrector
from mobipulator.control.drive import Drive, RunStopped
from mobipulator.control.estimator import N_WITH_SERVO, ROBOT, SHEET
from mobipulator.control.observer import RunObserver
from mobipulator.control.options import (
    BUDGET_KINDS,
    CONTROL_STEP_RANGE_S,
    CORRECTION_MOVES,
    DEFAULT_PLANNER_OPTIONS,
    MAX_BUDGET_S,
    MAX_WORLD_TIME_S,
    SLIP_MODELS,
    BudgetOptions,
    CorrectionOptions,
    EstimationOptions,
    ExecutorOptions,
    FinishOptions,
    ReplanOptions,
    SafetyOptions,
    TrackingOptions,
)
from mobipulator.control.recorder import Recorder
from mobipulator.control.replanning import (
    Replanner,
    plan_budget,
    plan_once,
    planner_options,
    planning_scenario,
)
from mobipulator.control.result import RunResult, RunStatus, sheet_goal_error
from mobipulator.control.sensor import Sensor
from mobipulator.control.tracker import Tracker
from mobipulator.control.tracking import PlanReference
from mobipulator.physics import Physics
from mobipulator.planning.budget import PlanningCancelled
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan
from mobipulator.state import State

__all__ = [
    "BUDGET_KINDS",
    "CONTROL_STEP_RANGE_S",
    "CORRECTION_MOVES",
    "DEFAULT_PLANNER_OPTIONS",
    "MAX_BUDGET_S",
    "MAX_WORLD_TIME_S",
    "SLIP_MODELS",
    "BudgetOptions",
    "CorrectionOptions",
    "EstimationOptions",
    "ExecutorOptions",
    "FinishOptions",
    "ReplanOptions",
    "RunStopped",
    "SafetyOptions",
    "TrackingOptions",
    "plan_budget",
    "planner_options",
    "planning_scenario",
    "run_closed_loop",
    "run_open_loop",
]


#: Poses of robot and sheet each the start waits for (within ``first_sight_s``): a camera
#: that loses a quarter of its frames, late, may show one pose of each in the first settle,
#: and when that one is a 2 cm outlier the estimate starts there, confidently wrong
#: (fig5-parallel-park, harsh unknown world 107: one frame, the robot 18 mm off, and the
#: planner refused the start, hand 1 "7 mm" off the sheet).
FIRST_POSES = 3


class _ClosedLoop:
    """One closed-loop run (see the module docstring): builds the roles and runs the task
    through them."""

    def __init__(
        self,
        scenario: Scenario,
        physics: Physics,
        sensor: Sensor,
        options: ExecutorOptions,
        observer: RunObserver | None = None,
    ) -> None:
        self.sc = scenario
        self.o = options
        self.drive = Drive(scenario, physics, sensor, options, observer)
        self.tracker = Tracker(self.drive, options.tracker)
        self.judge = ArrivalJudge(self.drive, scenario, options.finish)
        self.drive.on_sheet_pose = self.judge.saw_sheet
        self.corrector = Corrector(self.drive, self.tracker, self.judge, scenario, options)
        self.replanner = Replanner(self.drive, self.tracker, scenario, options)
        self.given: Plan | None = None

    def first_plan(self) -> PlanReference | None:
        """The given plan from the estimate, or a plan from the estimate."""
        d = self.drive
        if self.given is None:
            budget = self.o.budget.plan_budget_s
            return self.replanner.plan(
                budget, "initial plan from the estimate", retry_budget=2.0 * budget
            )
        now = d.physics.time
        d.rec.plan(now, self.given, d.est.state)
        d.rec.event(
            now,
            "plan",
            "the given plan, from the estimate",
            duration_s=self.given.duration,
            segments=len(self.given.segments),
            planning_time_s=0.0,
        )
        return PlanReference(self.given, d.est.state)

    def first_sight(self) -> None:
        """Stand still for a settle, and longer (up to ``first_sight_s``) until the camera
        has shown robot and sheet, :data:`FIRST_POSES` poses of each; then one more settle
        when it had to wait. Stops the run when they are still unseen. The longer wait
        commands the wheels still rather than holding an estimate no frame has confirmed."""
        d, settle = self.drive, self.o.settle_s
        start = d.physics.time
        d.stand_still(settle)
        waited = False
        while (
            min(d.poses.values()) < FIRST_POSES
            and d.physics.time - start < self.o.first_sight_s - 1e-9
        ):
            d.tick(np.zeros(4))
            waited = True
        unseen = [k for k, v in d.seen.items() if not v]
        if unseen:
            raise RunStopped(
                f"the camera never saw the {' and the '.join(unseen)} "
                f"in the first {d.physics.time - start:.2f} s"
            )
        if waited:
            d.stand_still(settle)

    def run(self) -> RunResult:
        d = self.drive
        stopped: str | None = None
        reason = ""
        try:
            self.first_sight()
            self.replanner.started()
            ref = self.first_plan()
            if ref is None:
                raise RunStopped("no plan from the estimated start")
            limit = self.o.budget.max_time_s
            d.deadline = d.physics.time + (
                limit if limit is not None else min(5.0 * ref.duration + 30.0, MAX_WORLD_TIME_S)
            )
            while True:
                why = self.tracker.track(ref)
                if why is None:
                    why = self.corrector.correct()
                    if why is None:
                        reason = "the corrective phase ended"
                        break
                new = self.replanner.replan(why)
                if new is None:
                    self.replanner.can_retreat = True
                    raise RunStopped(f"{why}; the planner found no plan from the estimate")
                ref = new
        except RunStopped as exc:
            stopped = str(exc)
            d.rec.event(d.physics.time, "stop", stopped)
            if self.o.replanner.retreat and self.replanner.can_retreat:
                try:
                    self.replanner.retreat()
                except RunStopped as again:
                    d.rec.event(d.physics.time, "stop", f"retreat: {again}")
                except PlanningCancelled as again:
                    self.replanner.planning_time += again.report.wall_s
                    d.rec.event(d.physics.time, "stop", f"retreat: {again}", checks=again.checks)
        except PlanningCancelled as exc:
            # The one who started the run cancelled its plans (planning.budget.cancellable):
            # the same safe stop, at the plan's next budget check, without waiting for the
            # planner. No retreat: it would plan, and whoever cancelled wants the wheels still.
            stopped = f"planning stopped: {exc}"
            self.replanner.planning_time += exc.report.wall_s
            d.rec.event(d.physics.time, "stop", stopped, checks=exc.checks)
        # Every exit path leaves the wheels still.
        d.physics.step(np.zeros(4), 0.0)
        return self.result(stopped, reason)

    def result(self, stopped: str | None, reason: str) -> RunResult:
        d = self.drive
        final = d.physics.state
        err = sheet_goal_error(final, self.sc.sheet_goal)
        tol = self.sc.tolerance
        within = err[0] <= tol[0] and err[1] <= tol[1]
        if within:
            status = RunStatus.EXACT
        elif stopped is not None:
            status = RunStatus.FAILED
        else:
            status = RunStatus.APPROXIMATE
        summary = (
            f"the sheet ends {err[0] * 1000:.2f} mm, {math.degrees(err[1]):.2f} deg from its goal"
        )
        arrival = self.judge.arrival
        if stopped is None and arrival == "unconfirmed":
            reason = f"{reason}, arrival not confirmed by the estimate"
        text = f"{stopped}; {summary}" if stopped else f"{reason}; {summary}"
        return RunResult(
            status=status,
            reason=text,
            mode="closed",
            final=final,
            estimate=d.est.state,
            goal_error=err,
            tolerance=tol,
            replans=self.replanner.replans,
            corrections=self.corrector.corrections,
            time_s=d.physics.time - d.t_begin,
            planning_time_s=self.replanner.planning_time,
            events=tuple(d.rec.events),
            plans=tuple(d.rec.plans),
            trace=d.rec.trace(d.sensor),
            plan_starts=tuple(d.rec.plan_starts),
            arrival=arrival if stopped is None else "none",
            camera_faults=0 if d.gate is None else d.gate.faults,
        )


def run_closed_loop(
    scenario: Scenario,
    physics: Physics,
    sensor: Sensor,
    options: ExecutorOptions | None = None,
    plan: Plan | None = None,
    observer: RunObserver | None = None,
) -> RunResult:
    """Bring the sheet to ``scenario.sheet_goal`` on ``physics``, seen through ``sensor``.

    ``physics`` must hold the scenario's start (its state is the truth the result reports);
    see the module docstring for the procedure. ``plan``: track this plan first (from the
    estimate after the first settle) instead of planning; replans and the corrective phase
    are as usual. ``observer`` is told the run as it happens (samples, measurements, events,
    plans: :class:`~mobipulator.control.observer.RunObserver`).
    """
    loop = _ClosedLoop(scenario, physics, sensor, options or ExecutorOptions(), observer)
    loop.given = plan
    return loop.run()


def run_open_loop(
    scenario: Scenario,
    physics: Physics,
    options: ExecutorOptions | None = None,
    plan: Plan | None = None,
    observer: RunObserver | None = None,
) -> RunResult:
    """Plan from the scenario's start (or take ``plan``) and stream it without feedback;
    ``observer`` as for :func:`run_closed_loop`."""
    o = options or ExecutorOptions()
    rec = Recorder(observer)
    start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    spent = 0.0
    t_begin = physics.time
    stopped: str | None = None
    if plan is None:
        try:
            plan, why, spent = plan_once(scenario, start, o, o.budget.plan_budget_s, 0.0)
        except PlanningCancelled as exc:  # (cancellable: nothing moved yet)
            plan, spent = None, exc.report.wall_s
            stopped = f"planning stopped: {exc}"
    if stopped is not None:
        rec.event(physics.time, "stop", stopped)
        ref = None
    elif plan is None:
        stopped = f"no plan from the start ({why})"
        rec.event(physics.time, "stop", stopped)
        ref = None
    else:
        rec.plan(physics.time, plan, start)
        rec.event(physics.time, "plan", "plan from the scenario's start", duration_s=plan.duration)
        ref = PlanReference(plan, start)
        n_state = N_WITH_SERVO if o.estimation.estimator.estimate_servo_errors else 6
        P0 = np.zeros((n_state, n_state))
        for seg in ref.segments:
            left = seg.duration
            while left > 1e-12:
                dt = min(o.control_step_s, left)
                pred, _ = ref.at(physics.time - t_begin)
                x = np.zeros(n_state)
                x[ROBOT], x[SHEET] = pred.T_desk_robot, pred.T_desk_sheet
                rec.sample(physics.time, physics.state, x, P0, seg.wheel_speeds)
                physics.step(seg.wheel_speeds, dt)
                left -= dt
    physics.step(np.zeros(4), 0.0)
    final = physics.state
    err = sheet_goal_error(final, scenario.sheet_goal)
    tol = scenario.tolerance
    within = err[0] <= tol[0] and err[1] <= tol[1]
    status = RunStatus.EXACT if within else RunStatus.FAILED if stopped else RunStatus.APPROXIMATE
    summary = f"the sheet ends {err[0] * 1000:.2f} mm, {math.degrees(err[1]):.2f} deg from its goal"
    return RunResult(
        status=status,
        reason=f"{stopped or 'the plan was streamed open loop'}; {summary}",
        mode="open",
        final=final,
        estimate=ref.final if ref is not None else start,
        goal_error=err,
        tolerance=tol,
        replans=0,
        corrections=0,
        time_s=physics.time - t_begin,
        planning_time_s=spent,
        events=tuple(rec.events),
        plans=tuple(rec.plans),
        trace=rec.trace(),
        plan_starts=tuple(rec.plan_starts),
    )
