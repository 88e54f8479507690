"""Warm-started replanning: rejoin the plan being followed a little ahead, else plan cold.

A closed loop replans when the estimate leaves the tube around its plan. Most of the time the
robot and the sheet have skidded together (a turning carry under friction): the robot's
pose on the sheet, the *shape* ``S = T_sheet_robot``, is still close to the plan's. Then the rest
of the plan is still good, only the robot is in the wrong place. :func:`warm_replan` first
tries the rest of the previous plan from where the robot left it (its progress ``tau``) with a
*bridge* inserted at one of its segment boundaries ``tau_k`` a little ahead: the shortest
Reeds-Shepp carry (hands still, so the shape is kept) from where the robot will be at
``tau_k`` to where the plan has it there.

Why that works: the feet move ``T`` and the hands move ``S`` (``T' = T Exp(xi_R)``,
``S' = S Exp(xi_rel)``, KINEMATICS.md §2): each evolves on its own, so the estimated shape
``S_est = delta S_plan(tau)`` stays ``delta S_plan`` all along the rest, whatever ``T`` does;
once the bridge brings ``T`` exactly onto the plan's, the robot ends where planned and the
sheet at ``P_final delta^-1``: off its planned end by ``delta`` alone, not amplified. A
candidate is kept only when the exact simulator runs the whole plan from the estimated start
without a constraint violation and ends the sheet within the scenario's tolerance; otherwise
the planner (the search planner unless another registered one is named) plans from scratch (a
*cold* replan) with the rest of the budget. The
result's ``stats["warm_start"]`` says which it was (``"rejoin"`` or ``"cold"``),
``stats["rejoin_at_s"]`` where the plan was rejoined.

The search planner is used as it is (a black box): this module is the separate entry point.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.kinematics import segment_states
from mobipulator.planning import reeds_shepp
from mobipulator.planning.base import (
    PlanningResult,
    PlanningStatus,
    budget_clock,
    finish_result,
    make_planner,
)
from mobipulator.planning.budget import SECONDS_PER_UNIT, now
from mobipulator.planning.primitives import carry, rear_axle_pose
from mobipulator.planning.search import SearchOptions
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.state import State

#: [s] how far ahead of the robot's progress on the previous plan a rejoin is tried.
HORIZON_S = 8.0


@dataclass(frozen=True)
class PreviousPlan:
    """The plan being followed when the replan was asked for.

    Attributes:
        plan: the plan.
        start: the state it was planned from (its predicted path starts there).
        progress_s: [s] of the plan's own time reached (the executor's ``tau``).
    """

    plan: Plan
    start: State
    progress_s: float


@dataclass(frozen=True)
class _Candidate:
    at: float  # [s] of the previous plan where the bridge joins it
    segments: tuple[Segment, ...]
    duration: float
    bridge_m: float


def _rest(plan_segments: Sequence[Segment], starts: np.ndarray, tau: float) -> list[Segment]:
    """The segments of a plan from its time ``tau`` on (the one ``tau`` falls in, shortened)."""
    out: list[Segment] = []
    for seg, t0 in zip(plan_segments, starts[:-1], strict=True):
        t1 = t0 + seg.duration
        if t1 <= tau + 1e-12:
            continue
        left = t1 - max(t0, tau)
        out.append(seg if t0 >= tau else Segment(seg.wheel_speeds, left, seg.label))
    return out


def rejoin_candidates(
    scenario: Scenario,
    previous: PreviousPlan,
    options: SearchOptions,
    horizon_s: float = HORIZON_S,
) -> list[_Candidate]:
    """Rejoining plans from the scenario's start, shortest first, whose predicted sheet ends
    within the scenario's tolerance (not yet checked for constraints).

    Each is the rest of the previous plan from its progress ``tau`` with a bridge inserted at
    one of its segment boundaries ``tau_k`` (``tau`` itself first, then every boundary up to
    ``horizon_s`` ahead): the rest runs from the estimate up to ``tau_k`` (the hand moves keep
    the shape's offset, the carries move the robot wherever it is), the bridge carries the
    robot onto the plan's pose at ``tau_k``, and the rest of the plan goes on from there."""
    robot = scenario.robot
    segs = tuple(s for s in previous.plan.segments if s.duration > 0)
    starts = np.concatenate([[0.0], np.cumsum([s.duration for s in segs])])
    duration = float(starts[-1])
    tau = min(max(float(previous.progress_s), 0.0), duration)
    rest = _rest(segs, starts, tau)
    # the plan's own states at tau and at the boundaries of the rest
    T_plan, _ = segment_states(
        robot, previous.start.T_desk_robot, previous.start.T_sheet_robot, _head(segs, tau)
    )
    T_plan_rest, _ = segment_states(robot, T_plan[-1], _shape_at(previous, segs, tau), rest)
    # the same segments run from the estimate
    T0 = np.asarray(scenario.robot_start, dtype=float)
    S0 = np.asarray(scenario.shape_start, dtype=float)
    T_est_rest, _ = segment_states(robot, T0, S0, rest)
    wheel = options.speed_fraction * robot.max_wheel_speed
    r = options.turning_radius
    tol_p, tol_a = scenario.tolerance
    goal = np.asarray(scenario.sheet_goal, dtype=float)
    out: list[_Candidate] = []
    t_k = tau
    for k in range(len(rest) + 1):
        if k > 0:
            t_k += rest[k - 1].duration
            if t_k - tau > horizon_s:
                break
        path = reeds_shepp.shortest_path(
            rear_axle_pose(robot, T_est_rest[k]), rear_axle_pose(robot, T_plan_rest[k]), r
        )
        bridge = tuple(
            _relabel(carry(robot, kind, length, r, wheel), "rejoin")
            for kind, length in zip(path.word, path.lengths, strict=True)
            if abs(length) > 1e-9
        )
        plan_segs = tuple(rest[:k]) + bridge + tuple(rest[k:])
        T_end, S_end = segment_states(robot, T0, S0, plan_segs)
        sheet_end = se2.compose(T_end[-1], se2.inverse(S_end[-1]))
        dp, da = se2.distance(sheet_end, goal)
        if float(dp) > tol_p or float(da) > tol_a:
            continue
        out.append(
            _Candidate(
                t_k,
                plan_segs,
                float(sum(s.duration for s in plan_segs)),
                float(sum(abs(v) for v in path.lengths)),
            )
        )
    out.sort(key=lambda c: c.duration)
    return out


def _head(segs: Sequence[Segment], tau: float) -> list[Segment]:
    """The segments of a plan up to its time ``tau`` (the last one cut there)."""
    out: list[Segment] = []
    t = 0.0
    for seg in segs:
        if t >= tau - 1e-12:
            break
        d = min(seg.duration, tau - t)
        out.append(seg if d >= seg.duration else Segment(seg.wheel_speeds, d, seg.label))
        t += seg.duration
    return out


def _shape_at(previous: PreviousPlan, segs: Sequence[Segment], tau: float) -> Any:
    _, S = segment_states(
        previous.plan.robot,
        previous.start.T_desk_robot,
        previous.start.T_sheet_robot,
        _head(segs, tau),
    )
    return S[-1]


def _relabel(seg: Segment, label: str) -> Segment:
    return Segment(seg.wheel_speeds, seg.duration, label)


def _valid(scenario: Scenario, plan: Plan) -> tuple[bool, State]:
    """The exact simulator runs ``plan`` from the scenario's start without a violation and
    ends the sheet within the tolerance; and the final state."""
    from mobipulator.sim import simulate

    r = simulate(scenario, plan, sample_step=1.0)
    dp, da = r.goal_error()
    tp, ta = scenario.tolerance
    return (not r.events) and dp <= tp and da <= ta, r.final


class WarmStats:
    """Counts of what :func:`warm_replan` did (one object may serve a whole run)."""

    def __init__(self) -> None:
        self.rejoined = 0
        self.cold = 0
        self.candidates_checked = 0


def warm_replan(
    scenario: Scenario,
    previous: PreviousPlan | None,
    time_budget: float,
    planner_options: Mapping[str, Any] | None = None,
    *,
    max_checked: int = 3,
    stats: WarmStats | None = None,
    planner: str = "search",
    work_budget: int | None = None,
) -> PlanningResult:
    """Plan from ``scenario``'s start, first by rejoining ``previous`` (module docstring), else
    with the registered ``planner`` (:data:`~mobipulator.planning.base.PLANNERS`, options
    ``planner_options``) from scratch within what is left of the budget: ``time_budget`` [s]
    of wall-clock time or, with ``work_budget``, that many work units (``time_budget`` is then
    the wall-clock safety cap; :mod:`~mobipulator.planning.budget`)."""
    opts = dict(planner_options or {})
    cold_planner = make_planner(planner, **opts)
    clock = budget_clock(scenario, time_budget, work_budget)
    st = stats if stats is not None else WarmStats()
    with clock.active():
        t0 = now()
        if previous is not None:
            cands = rejoin_candidates(scenario, previous, _bridge_options(opts))
            for c in cands[:max_checked]:
                if now() - t0 > 0.5 * clock.seconds:
                    break
                st.candidates_checked += 1
                plan = Plan(
                    scenario.robot,
                    c.segments,
                    {"planner": planner, "warm_start": "rejoin", "scenario": scenario.name},
                )
                ok, final = _valid(scenario, plan)
                if ok:
                    st.rejoined += 1
                    found = PlanningResult(
                        PlanningStatus.EXACT,
                        f"rejoined the previous plan at {c.at:.2f} s by a "
                        f"{c.bridge_m * 1000:.0f} mm carry",
                        plan,
                        final,
                        0.0,
                        {
                            "warm_start": "rejoin",
                            "rejoin_at_s": c.at,
                            "bridge_m": c.bridge_m,
                            "candidates": len(cands),
                        },
                    )
                    return finish_result(found, clock)
        st.cold += 1
        left = max(clock.seconds - (now() - t0), 0.05 * clock.seconds)
    wall_left = max(time_budget - clock.wall_elapsed(), 0.05 * time_budget)
    if work_budget is None:
        res = cold_planner.plan(scenario, time_budget=left)
    else:
        units = max(1, round(left / SECONDS_PER_UNIT))
        res = cold_planner.plan(scenario, time_budget=wall_left, work_budget=units)
    stats_out = dict(res.stats)
    stats_out["warm_start"] = "cold"
    return replace(res, planning_time=clock.wall_elapsed(), stats=stats_out)


def _bridge_options(planner_options: Mapping[str, Any]) -> SearchOptions:
    """The bridges' carry speed and radius: the planner's ``speed_fraction`` and
    ``turning_radius`` when it has them (every planner's plan is rejoined the same way)."""
    keep = {
        k: planner_options[k]
        for k in ("speed_fraction", "turning_radius")
        if planner_options.get(k) is not None
    }
    return SearchOptions(**keep)


def plan_is_exact_valid(scenario: Scenario, plan: Plan) -> bool:
    """The exact simulator's verdict on ``plan`` from the scenario's start: no violation and
    the sheet within the tolerance (for tests and benchmarks)."""
    return _valid(scenario, plan)[0]


__all__ = [
    "HORIZON_S",
    "PreviousPlan",
    "WarmStats",
    "plan_is_exact_valid",
    "rejoin_candidates",
    "warm_replan",
]
