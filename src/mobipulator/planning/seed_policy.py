"""The seed paper's control policy (Husain and Mann, Section IV), labelled as theirs.

This is the paper's policy, kept as a baseline beside the search planner; see docs/seed-policy.md.

1. **Points P.** A Reeds-Shepp path of the rigidly carried robot+sheet (the robot as a car,
   :mod:`mobipulator.planning.seed_path`) from the current sheet pose to the goal, cut into points
   P every ``step_length`` metres (the paper's Section VII-B proposal for generating P).
2. **Translation Mode** (IV-A). For each step one signed pattern of W and its duration
   (:func:`mobipulator.kinematics.translation_mode_step`), towards the next point P from where the
   sheet actually is: the exact model (:func:`mobipulator.kinematics.step`) gives the true state
   after each step, and the next step starts from it. Patterns that turn the robot run at
   ``slow_speed`` (the paper's omega = 0.1 rad/s), the others at ``fast_speed`` (omega = 1).
3. **Control Switch Mode** (IV-B). When a trigger fires (:func:`mobipulator.constraints.
   switch_triggers` within ``trigger_threshold``): a hand at a sheet corner -> parallel park; a hand
   and a foot at the same edge -> sweep. Then the path is planned again from the new state.
4. **Checked.** Every step and maneuver is run through the exact simulator from the current state
   before it is appended, so the plan never breaks a constraint. When the next step would, and no
   maneuver applies, the policy stops: STUCK, with the constraint, the wheel and the place.

After the last point P the policy re-plans while the error is large and then takes direct
Translation-Mode steps towards the goal; EXACT when the sheet is within the scenario's tolerance.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.constraints import Trigger, switch_triggers
from mobipulator.errors import InvalidValueError, check_counts, check_numbers, is_finite_number
from mobipulator.kinematics import r_RP_of, run_segments, translation_mode_step
from mobipulator.planning.base import (
    PlanningResult,
    PlanningStatus,
    budget_clock,
    check_options,
    finish_result,
)
from mobipulator.planning.budget import describe_budget, now
from mobipulator.planning.feasibility import check_task
from mobipulator.planning.metrics import segment_counts
from mobipulator.planning.seed_maneuvers import (
    Candidate,
    choose,
    maneuver_for,
    min_trigger_clearance,
    parallel_park_candidates,
    sweep_candidates,
)
from mobipulator.planning.seed_path import PathPoints, path_points
from mobipulator.robot import WHEEL_NAMES
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.sim.exact import simulate
from mobipulator.sim.result import SimResult
from mobipulator.state import State

#: The paper's wheel speeds [rad/s]: slow while the robot turns (wheel slip), fast otherwise.
PAPER_SLOW_SPEED = 0.1
PAPER_FAST_SPEED = 1.0
#: Clearance [m] every checked step keeps at its sampled states, against rounding between the
#: step-by-step check here and the simulation of the whole plan.
CHECK_SAFETY = 1e-9


@dataclass(frozen=True)
class SeedPolicyOptions:
    """Options of the seed policy (all SI).

    Attributes:
        step_length: spacing [m] of the points P along the path of the rear-axle midpoint.
        fast_speed: wheel speed [rad/s] of patterns that do not turn the robot (paper: 1).
        slow_speed: wheel speed [rad/s] of patterns that turn it (paper: 0.1). Both are clamped
            to the robot's ``max_wheel_speed``.
        turning_radius: Reeds-Shepp radius [m] of the rear-axle midpoint; None = the half track
            ``b``, the radius of the one-foot patterns of W, so every arc is one pattern.
        trigger_threshold: a trigger fires within this distance [m] of its edges (on top of the
            wheel width and margins that the clearances already keep).
        reverse_cost_per_m, cusp_cost: Reeds-Shepp cost weights (m of path per m reversed, m per
            gear change) passed to the path search; 0 = shortest path, as in the paper.
        length_scale: [m] weight of a rotation against a translation when Translation Mode
            matches a pattern to a step; None = the half length ``a``.
        max_maneuvers: at most this many maneuvers per run.
        max_replans: at most this many Reeds-Shepp paths after the first.
        max_correction_steps: at most this many direct steps towards the goal after the path.
        max_steps: at most this many Translation-Mode steps in all.
    """

    step_length: float = 0.005
    fast_speed: float = PAPER_FAST_SPEED
    slow_speed: float = PAPER_SLOW_SPEED
    turning_radius: float | None = None
    trigger_threshold: float = 0.01
    reverse_cost_per_m: float = 0.0
    cusp_cost: float = 0.0
    length_scale: float | None = None
    max_maneuvers: int = 8
    max_replans: int = 4
    max_correction_steps: int = 40
    max_steps: int = 20000

    def __post_init__(self) -> None:
        positive = ("step_length", "fast_speed", "slow_speed")
        check_numbers(self, positive, positive=True, prefix="seed.")
        for name in ("turning_radius", "length_scale"):
            if getattr(self, name) is not None:
                _check_number(
                    name, getattr(self, name), "None or a number > 0 [m]", lambda v: v > 0
                )
        check_numbers(
            self, ("trigger_threshold", "reverse_cost_per_m", "cusp_cost"), prefix="seed."
        )
        counts = ("max_maneuvers", "max_replans", "max_correction_steps", "max_steps")
        check_counts(self, counts, prefix="seed.")


def _check_number(name: str, value: Any, accepted: str, ok: Any) -> None:
    if not is_finite_number(value) or not ok(float(value)):
        raise InvalidValueError(f"seed.{name}", value, accepted)


class _Stop(Exception):
    """Ends a run with a status and a reason."""

    def __init__(self, status: PlanningStatus, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


def _pose_text(T: np.ndarray) -> str:
    x, y, th = (float(v) for v in T)
    return f"({x:.3f} m, {y:.3f} m, {math.degrees(float(se2.wrap_angle(th))):.1f} deg)"


def _trigger_text(t: Trigger) -> str:
    who = " and ".join(f"wheel {w} ({WHEEL_NAMES[w]})" for w in t.wheels)
    where = "corner" if t.kind == "hand_at_corner" else "edge"
    return f"{t.kind} ({who} at sheet {where} {t.where})"


class _Run:
    """One planning run: the state, the emitted segments and the statistics."""

    def __init__(self, scenario: Scenario, opts: SeedPolicyOptions, deadline: float) -> None:
        self.scenario = scenario
        self.robot = scenario.robot
        self.world = scenario.world
        self.opts = opts
        self.deadline = deadline
        limit = self.robot.max_wheel_speed
        self.fast = min(opts.fast_speed, limit)
        self.slow = min(opts.slow_speed, limit)
        self.radius = self.robot.b if opts.turning_radius is None else opts.turning_radius
        self.state = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
        self.segments: list[Segment] = []
        self.steps = 0
        self.replans = 0
        self.corrections = 0
        self.maneuvers: Counter[str] = Counter()
        self.patterns: Counter[str] = Counter()
        self.triggers: list[dict[str, Any]] = []
        self.first_path: PathPoints | None = None
        self.last_attempt_shape: np.ndarray | None = None
        # Longest exact check so far [s] (a typical one to begin with), to stop before the deadline.
        self.check_cost = 0.002

    # -- checks --------------------------------------------------------------------------

    def time_left(self) -> bool:
        """True while the longest check seen so far still fits before the deadline."""
        return now() + self.check_cost < self.deadline

    def check_time(self) -> None:
        if not self.time_left():
            raise _Stop(
                PlanningStatus.TIMEOUT,
                f"{describe_budget(0.0)} used up after {self.steps} steps with the sheet at "
                f"{_pose_text(self.sheet())}",
            )

    def simulate(self, segs: tuple[Segment, ...]) -> SimResult:
        t = now()
        plan = Plan(self.robot, segs)
        res = simulate(self.scenario, plan, sample_step=1e9, start=self.state)
        self.check_cost = max(self.check_cost, now() - t)
        return res

    def valid(self, segs: tuple[Segment, ...]) -> bool:
        res = self.simulate(segs)
        if not res.ok:
            return False
        return all(v >= CHECK_SAFETY for v, _ in res.min_clearance.values())

    def append(self, segs: tuple[Segment, ...]) -> None:
        T, S = run_segments(self.robot, self.state.T_desk_robot, self.state.T_sheet_robot, segs)
        self.state = State(T, S)
        self.segments.extend(segs)

    # -- the policy ----------------------------------------------------------------------

    def sheet(self) -> np.ndarray:
        return self.state.T_desk_sheet

    def goal_error(self) -> tuple[float, float]:
        dpos, dth = se2.distance(self.sheet(), self.scenario.sheet_goal)
        return float(dpos), float(dth)

    def in_tolerance(self) -> bool:
        dpos, dth = self.goal_error()
        return dpos <= self.scenario.tolerance[0] and dth <= self.scenario.tolerance[1]

    def plan_path(self) -> PathPoints:
        o = self.opts
        return path_points(
            self.robot,
            self.sheet(),
            self.state.T_sheet_robot,
            self.scenario.sheet_goal,
            self.radius,
            o.step_length,
            o.reverse_cost_per_m,
            o.cusp_cost,
        )

    def control_switch(self, fired: list[Trigger]) -> bool:
        """Run the paper's maneuver for the most deeply fired trigger; True when one was used."""
        S = np.asarray(self.state.T_sheet_robot, float)
        if self.last_attempt_shape is not None:
            dpos, dth = se2.distance(S, self.last_attempt_shape)
            if dpos < 1e-6 and dth < 1e-6:
                return False  # nothing changed since the last attempt: it would fail again
        if sum(self.maneuvers.values()) >= self.opts.max_maneuvers:
            return False
        self.last_attempt_shape = S
        trig = fired[0]
        kind = maneuver_for(trig)
        thr = self.opts.trigger_threshold
        make = parallel_park_candidates if kind == "parallel_park" else sweep_candidates
        cands = make(self.world, self.robot, self.state, self.slow, self.fast, thr, self.time_left)
        current = min_trigger_clearance(self.world, self.robot, S, thr)
        chosen: Candidate | None = choose(cands, current, thr, self.valid, self.time_left)
        record: dict[str, Any] = {
            "kind": trig.kind,
            "wheels": list(trig.wheels),
            "where": trig.where,
            "clearance": trig.clearance,
            "step": self.steps,
            "sheet": se2.wrap_pose(self.sheet()).tolist(),
            "maneuver": kind,
            "used": chosen is not None,
        }
        if chosen is not None:
            record["parameters"] = chosen.description
            self.append(chosen.segments)
            self.maneuvers[kind] += 1
        self.triggers.append(record)
        return chosen is not None

    def translation_step(self, target: np.ndarray, label: str) -> Segment | None:
        """One Translation-Mode step towards the sheet pose ``target``; None when already there."""
        d = np.asarray(target, float) - self.sheet()
        d[2] = float(se2.wrap_angle(d[2]))
        ps = translation_mode_step(
            self.robot,
            self.state.T_desk_robot,
            r_RP_of(self.state.T_sheet_robot),
            d,
            self.fast,
            self.slow,
            self.opts.length_scale,
        )
        if ps.duration <= 1e-12:
            return None
        return Segment(ps.wheel_speeds, ps.duration, f"translation ({label}): {ps.pattern}")

    def stuck(self, seg: Segment, fired: list[Trigger]) -> _Stop:
        res = self.simulate((seg,))
        pattern = seg.label.rsplit(": ", 1)[-1]
        if res.events:
            e = res.events[0]
            wheel = f"wheel {e.wheel} ({WHEEL_NAMES[e.wheel]})" if e.wheel else "the sheet"
            why = (
                f"{e.description} would fail (constraint {e.constraint}, {wheel}) "
                f"{e.time:.2f} s into it, with the robot at {_pose_text(e.T_desk_robot)} and "
                f"the sheet at {_pose_text(e.T_desk_sheet)}"
            )
        else:
            worst = min(res.min_clearance.items(), key=lambda kv: kv[1][0])
            why = f"it would leave constraint {worst[0]} only {worst[1][0]:.2e} m"
        trig = (
            "; triggers fired: " + ", ".join(_trigger_text(t) for t in fired) + " (maneuver "
            "not possible there)"
            if fired
            else "; no control-switch trigger fired, so no maneuver applies"
        )
        return _Stop(
            PlanningStatus.STUCK,
            f"stuck after {self.steps} steps with the sheet at {_pose_text(self.sheet())}: the "
            f"next Translation-Mode step ({pattern}) {why}{trig}",
        )

    def run(self) -> None:
        o = self.opts
        path: PathPoints | None = None
        k = 0
        while True:
            self.check_time()
            path_done = path is not None and k >= len(path.sheet_poses)
            if (path is None or path_done) and self.in_tolerance():
                return
            thr = o.trigger_threshold
            fired = switch_triggers(self.world, self.robot, self.state.T_sheet_robot, thr)
            if fired and self.control_switch(fired):
                path = None  # the paper resumes from the new state: re-plan the path
                continue
            if path is None or path_done:
                dpos, dth = self.goal_error()
                large = (
                    dpos > 2 * self.scenario.tolerance[0] or dth > 2 * self.scenario.tolerance[1]
                )
                if path is None or (large and self.replans < o.max_replans):
                    self.check_time()
                    if path is not None:
                        self.replans += 1
                    path = self.plan_path()
                    if self.first_path is None:
                        self.first_path = path
                    k = 0
                    if len(path.sheet_poses):
                        continue
                if self.corrections >= o.max_correction_steps:
                    raise _Stop(
                        PlanningStatus.APPROXIMATE,
                        f"the path ended {dpos * 1000:.1f} mm and {math.degrees(dth):.2f} deg "
                        f"from the goal and {self.corrections} direct Translation-Mode steps "
                        f"did not bring the sheet within the tolerance",
                    )
                self.corrections += 1
                target, label = np.asarray(self.scenario.sheet_goal, float), "correction"
            else:
                target = path.sheet_poses[k]
                label = f"{path.word} segment {int(path.segment[k]) + 1}"
            if self.steps >= o.max_steps:
                raise _Stop(PlanningStatus.APPROXIMATE, f"stopped after {o.max_steps} steps")
            seg = self.translation_step(target, label)
            if seg is None:
                k += 1
                continue
            self.check_time()
            if not self.valid((seg,)):
                raise self.stuck(seg, fired)
            self.append((seg,))
            self.patterns[seg.label.rsplit(": ", 1)[-1]] += 1
            self.steps += 1
            k += 1


def _pattern_key(w: np.ndarray) -> tuple[float, ...]:
    peak = float(np.abs(w).max())
    if peak == 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    return tuple(round(float(x) / peak, 9) for x in w)


def count_pattern_changes(segments: tuple[Segment, ...] | list[Segment]) -> int:
    """Changes of wheel pattern (wheel speeds up to a positive scale) between moving segments.

    Finer than a control switch (mobipulator.planning.metrics): every new pattern of W counts.
    """
    keys = [_pattern_key(s.wheel_speeds) for s in segments if s.duration > 0]
    return sum(1 for a, b in itertools.pairwise(keys) if a != b)


def _robot_goal_check(
    scenario: Scenario, final: State, status: PlanningStatus, reason: str
) -> tuple[PlanningStatus, str]:
    """The policy steers the sheet only: with a ``robot.goal`` it is EXACT only by chance."""
    if scenario.robot_goal is None:
        return status, reason
    rp, ra = se2.distance(final.T_desk_robot, scenario.robot_goal)
    tol_p, tol_a = scenario.tolerance
    if float(rp) <= tol_p and float(ra) <= tol_a:
        return status, reason
    return PlanningStatus.APPROXIMATE, (
        f"{reason}; the seed policy does not steer the robot to robot.goal: it ends "
        f"{float(rp) * 1000:.1f} mm and {math.degrees(float(ra)):.1f} deg from it"
    )


class SeedPolicy:
    """The seed paper's policy as a planner: ``SeedPolicy(**options).plan(scenario, budget)``.

    Options are the fields of :class:`SeedPolicyOptions`; an unknown one raises
    :class:`~mobipulator.planning.base.UnknownOptionError` (a TypeError), as every planner does.
    """

    name = "seed"

    def __init__(self, **options: Any) -> None:
        check_options(self.name, options, {f.name for f in fields(SeedPolicyOptions)})
        self.options = SeedPolicyOptions(**options)

    def plan(
        self, scenario: Scenario, time_budget: float = 10.0, work_budget: int | None = None
    ) -> PlanningResult:
        """Plan with the paper's policy within ``time_budget`` [s] of wall-clock time or, with
        ``work_budget``, within that many work units (:mod:`~mobipulator.planning.budget`: one
        per exact check and per step's budget check; ``time_budget`` is then the safety cap).

        Returns EXACT (sheet within the tolerance), APPROXIMATE (valid plan, goal not reached),
        STUCK (the next step would break a constraint and no maneuver applies), TIMEOUT or
        INFEASIBLE (:func:`mobipulator.planning.feasibility.check_task`, before any search).
        """
        clock = budget_clock(scenario, time_budget, work_budget)
        with clock.active():
            return finish_result(self._plan(scenario, clock.seconds), clock)

    def _plan(self, scenario: Scenario, time_budget: float) -> PlanningResult:
        t0 = now()
        # Leave room for assembling the result inside the budget.
        run = _Run(scenario, self.options, t0 + 0.97 * time_budget)
        # The feasibility proofs may use half the budget (they give up, claiming nothing, then).
        reason = check_task(scenario, t0 + 0.5 * time_budget)
        if reason is not None:
            status = PlanningStatus.INFEASIBLE
        else:
            try:
                run.run()
                status = PlanningStatus.EXACT
                dpos, dth = run.goal_error()
                reason = (
                    f"the sheet is {dpos * 1000:.2f} mm and {math.degrees(dth):.2f} deg from the "
                    f"goal after {run.steps} steps and {sum(run.maneuvers.values())} maneuvers"
                )
                status, reason = _robot_goal_check(scenario, run.state, status, reason)
            except _Stop as stop:
                status, reason = stop.status, stop.reason
        segs = tuple(run.segments)
        counts = segment_counts(scenario.robot, segs)
        dpos, dth = run.goal_error()
        stats: dict[str, Any] = {
            "steps": run.steps,
            # One definition of switches and reversals for every planner (planning.metrics).
            "switches": counts["switches"],
            "reversals": counts["reversals"],
            "pattern_changes": count_pattern_changes(segs),
            "maneuvers": {
                "parallel_park": run.maneuvers["parallel_park"],
                "sweep": run.maneuvers["sweep"],
            },
            "parallel_parks": run.maneuvers["parallel_park"],
            "sweeps": run.maneuvers["sweep"],
            "triggers": run.triggers,
            "patterns": dict(run.patterns),
            "replans": run.replans,
            "correction_steps": run.corrections,
            "turning_radius": run.radius,
            "fast_speed": run.fast,
            "slow_speed": run.slow,
            "path_length": run.first_path.length if run.first_path else None,
            "path_word": run.first_path.word if run.first_path else None,
            "goal_error": {"position_m": dpos, "angle_rad": dth},
            "segments": len(segs),
        }
        plan = Plan(
            scenario.robot,
            segs,
            {"planner": self.name, "status": status.value, "scenario": scenario.name},
        )
        return PlanningResult(status, reason, plan, run.state, now() - t0, stats)
