"""The search planner (default): Hybrid A* over carries and regrasps, with Reeds-Shepp expansion.

The state is the pair ``(T_desk_robot, shape)``. Carrying the sheet with the hands still is a plain
car motion of the rigid robot+sheet (its rear-axle midpoint ``Q`` follows Reeds-Shepp segments);
changing the shape (where the robot stands on the sheet) is a *regrasp*: hands-only motions along
the regrasp graph of :mod:`mobipulator.planning.grasps`, during which the robot stays put and the
sheet moves under it. The planner

1. rejects tasks that are infeasible at once (:func:`~mobipulator.planning.feasibility.check_task`);
2. picks the *goal grasps*: shapes that put the robot on the desk and clear of obstacles when the
   sheet is at its goal (near a desk edge or in a corner only the grasps on the inner side do), or
   the one shape fixed by ``scenario.robot_goal``;
3. runs Hybrid A* (Dolgov, Thrun, Montemerlo, Diebel 2008) over (robot pose, grasp): children are
   carry arcs (left, straight, right; forwards and backwards) and regrasps along the graph; at
   every expanded node it tries the *analytic expansion* — regrasp to a goal grasp where the robot
   stands, then the Reeds-Shepp carry of the robot+sheet straight to the goal — and the heuristic
   is the batched Reeds-Shepp length to the goal grasps' robot poses plus the regrasp cost;
4. keeps expanding a little after the first solution and returns the cheapest one found;
5. where that fails -- first of all on a cramped desk, where the coarse search runs out of
   states -- moves the sheet with all four wheels driving, which turns it about its own centre
   as no carry can: by tracking sheet waypoints
   (:mod:`~mobipulator.planning.sheet_track`) and by a best-first search in the sheet's space
   (:mod:`~mobipulator.planning.sheet_search`), each finished by the search above.

Every candidate motion is checked with the certified validator
(:class:`~mobipulator.planning.motion_check.MotionChecker`), so the exact simulator reports no
violation; every segment runs at constant wheel speeds with no wheel above
``speed_fraction * robot.max_wheel_speed``; the predicted final state is the exact model stepped
over the emitted segments.
"""

from __future__ import annotations

import abc
import dataclasses
import gc
import heapq
import itertools
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.errors import InvalidValueError, check_counts, check_numbers, is_finite_number
from mobipulator.kinematics import desk_sheet
from mobipulator.planning import reeds_shepp
from mobipulator.planning.base import (
    PlanningResult,
    PlanningStatus,
    budget_clock,
    check_options,
    finish_result,
)
from mobipulator.planning.budget import counts_work, describe_budget, now
from mobipulator.planning.feasibility import check_task
from mobipulator.planning.grasps import (
    BudgetExceeded,
    GraspGraph,
    connect,
    deep_grasp_graph,
    random_standings,
    with_extra_grasps,
)
from mobipulator.planning.metrics import CostWeights, cost_of, plan_metrics
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.primitives import (
    KINDS,
    carry,
    carry_speed,
    null_slide,
    rear_axle_pose,
    reverse,
    run,
    turn_in_place,
)
from mobipulator.planning.reeds_shepp_words import GENERATORS
from mobipulator.planning.sheet_search import SheetSearchResult, cost_to_go, sheet_search
from mobipulator.planning.sheet_track import track, turn_at_centre, turning_points
from mobipulator.planning.shortcut import shortcut
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: Fraction of the time budget the search may use; the rest covers assembling the result.
_SEARCH_SHARE = 0.75
#: [m] step and reach of the search's robot-only repositioning (null-space slides).
_NULL_STEP = 0.01
_NULL_REACH = 0.03
#: [m] longest null-space slide joining two shape nodes of the roadmap.
_NULL_LINK_REACH = 0.05
#: [s] what the sheet-space stage allows for its cost-to-go grid, and for importing scipy's graph
#: routines the first time (measured: 0.08-0.25 s and 0.3-0.45 s of CPU); it is skipped when its
#: time is less than twice that.
_GRID_SECONDS = 0.25
_SCIPY_IMPORT_SECONDS = 0.45
#: Sheet steps of the sheet-space stage ([m], [rad]), coarse first, and the share of the stage's
#: time each may use (of what is left when it starts): the coarse steps solve the cramped turns
#: of the hard suite in a third of the expansions or less and may use all of it; the fine ones
#: search on where the coarse ones run out of states (a fit tighter than a coarse step).
_SHEET_SEARCH_STEPS = ((0.015, math.radians(6.0), 1.0), (0.005, math.radians(2.0), 1.0))
#: Share of the budget after which the shortcut pass stops (the simulator's check of its plan
#: and assembling the result fit in the rest).
_SHORTCUT_END = 0.85
#: ... and by which share of the budget the shortened plan must be ready for the simulator.
_SIMULATE_BY = 0.95
#: [s] kept for the exact simulator's run of the shortened plan (measured: 0.02-0.16 s for the
#: hard suite's plans on a loaded machine; most of it on cluttered desks).
_SIMULATOR_SECONDS = 0.2
#: Candidate steps per sheet move of the sheet-first stage.
_TRACK_CANDIDATES = 120
#: [rad] the sheet-first stage searches on from where the sheet moves ended only when the
#: sheet's heading is this close to the goal's (the search's carries and regrasps turn it little
#: on a cramped desk); else it makes a new attempt at once.
_SEARCH_TURN = math.radians(40.0)


@dataclass(frozen=True)
class SearchOptions:
    """Options of :class:`SearchPlanner` (all SI).

    Attributes:
        weights: cost weights (:class:`~mobipulator.planning.metrics.CostWeights`).
        turning_radius: [m] of the carry arcs and Reeds-Shepp paths, at the rear-axle midpoint.
        step_length: [m] travelled by the rear-axle midpoint in one carry primitive.
        speed_fraction: wheels run at this fraction of ``robot.max_wheel_speed``, in (0, 1].
        xy_resolution: [m] cell size of the closed set.
        heading_resolution: [rad] of the closed set.
        check_resolution: [m] sampling bound of the motion validator.
        expansion_candidates: goal grasps tried by the analytic expansion at each node.
        extra_expansions: nodes expanded at least after the first solution, looking for a
            cheaper one.
        improve_ratio: after the first solution the search goes on looking for a cheaper one
            for this multiple of the expansions the first one took (within the budget). Counted
            in expansions, not seconds, so that a run's result does not depend on the machine.
            Measured: on the hard suite's easier categories the search stops sooner anyway
            (the cheapest open node costs more than the plan, or ``extra_expansions``): the
            same plans at 0.25 and 1.0; on a tight cluttered goal 1.0 doubles the time of a
            plan found after a thousand expansions, which the shortcut pass improves anyway.
        verify: run the exact simulator on the result before returning it (when at least 10 %
            of the budget is left).
        shortcut_checks: candidate motions the shortcut pass
            (:func:`~mobipulator.planning.shortcut.shortcut`) may check on the plan found (runs
            of segments replaced by cheaper exact junctions, each certified by the validator,
            the whole plan then run by the exact simulator); 0 turns the pass off. Counted in
            motions, not seconds, so that the result does not depend on the machine.
    """

    weights: CostWeights = field(default_factory=CostWeights)
    turning_radius: float = 0.10
    step_length: float = 0.06
    speed_fraction: float = 1.0
    xy_resolution: float = 0.02
    heading_resolution: float = math.radians(15.0)
    check_resolution: float = 0.008
    expansion_candidates: int = 3
    extra_expansions: int = 40
    improve_ratio: float = 0.25
    verify: bool = True
    shortcut_checks: int = 3000

    def inner(self) -> SearchOptions:
        """These options for a search inside a run (backward, after sheet moves): its plan is
        part of the run's, which is simulated and shortened as a whole."""
        return dataclasses.replace(self, verify=False, shortcut_checks=0)

    def __post_init__(self) -> None:
        positive = (
            "turning_radius",
            "step_length",
            "xy_resolution",
            "heading_resolution",
            "check_resolution",
        )
        r = self.improve_ratio
        if not is_finite_number(r) or r < 0:
            raise InvalidValueError("improve_ratio", r, "a finite number >= 0")
        check_numbers(self, positive, positive=True, note=" (SI units)")
        f = self.speed_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not (0 < f <= 1):
            raise InvalidValueError("speed_fraction", f, "a number in (0, 1]")
        check_counts(self, ("expansion_candidates", "extra_expansions", "shortcut_checks"))
        if self.expansion_candidates < 1:
            raise InvalidValueError("expansion_candidates", self.expansion_candidates, ">= 1")


@dataclass(frozen=True)
class _Level:
    """One resolution of the search: carry step and radius [m], closed-set cells [m], [rad]."""

    step: float
    radius: float
    xy: float
    heading: float
    #: also half-length carries where full ones fail, single-wheel sweeps and turns in place
    rich: bool
    #: also the deep and tilted grasps, sheet-still regrasps and robot-only repositioning
    moves: bool = False


def _levels(o: SearchOptions, b: float) -> list[_Level]:
    """The options' resolution, then two finer ones for the restarts (shorter steps, tighter
    arcs down to the single-wheel sweep radius ``b``, smaller cells, and the single-wheel sweeps
    and turns in place as extra children); the finest also with the wider move set (deep and
    tilted grasps, sheet-still regrasps, robot-only repositioning). Measured on the hard suite's
    small desks at the 5 s default: the wider set at the middle level too solved fewer tasks
    (55 % against 65 %: more children per expansion), so it is kept to the finest."""
    r = o.turning_radius
    return [
        _Level(o.step_length, r, o.xy_resolution, o.heading_resolution, False),
        _Level(
            0.5 * o.step_length,
            max(b, 0.6 * r),
            0.5 * o.xy_resolution,
            o.heading_resolution,
            True,
            False,
        ),
        _Level(
            0.25 * o.step_length,
            max(b, 0.45 * r),
            0.25 * o.xy_resolution,
            0.5 * o.heading_resolution,
            True,
            True,
        ),
    ]


@dataclass(slots=True)
class _Node:
    T: FloatArray  # robot pose on the desk
    k: int  # shape node index
    g: float
    segs: tuple[Segment, ...]  # from the parent
    parent: _Node | None
    h: float = 0.0  # heuristic cost-to-go
    # A half-length carry to try instead when this (full-length) carry turns out invalid:
    # its end pose, segment, heuristic and goal-grasp order (computed with its siblings').
    alt: tuple[FloatArray, Segment, float, np.ndarray] | None = None
    # [m] how far the robot stands ahead of shape node k along its own axis, after null-space
    # slides (robot-only moves: the sheet stays): the shape is shapes[k] * (off, 0, 0).
    off: float = 0.0
    # its closed-set cell (_Run.key), made once
    key: tuple[int, int, int, int, int] | None = None


#: A child of an expanded node: robot pose, shape node, motion from the parent, the half-length
#: carry (pose, segment) to try where a full-length one is invalid, or None, and the offset.
_Kid = tuple[FloatArray, int, tuple[Segment, ...], tuple[FloatArray, Segment] | None, float]


@dataclass(frozen=True)
class _GoalGrasp:
    k: int
    T: FloatArray  # robot pose with the sheet at its goal
    Q: FloatArray  # its rear-axle midpoint


@dataclass(frozen=True)
class _GoalCarry:
    """One motion of the analytic expansion: the regrasp ``head`` to goal grasp ``goal``, then
    the carry of Reeds-Shepp ``word`` (kinds, signed lengths [m]) from the robot pose
    ``T_from`` (where the head leaves it) to the goal."""

    goal: _GoalGrasp
    head: tuple[Segment, ...]
    T_from: FloatArray
    word: tuple[str, tuple[float, ...]]


#: The analytic expansion's motions made and checked in the motion kernel where it is built
#: (MotionChecker.check_carries); False: made and checked in Python, the reference (tests).
_ANALYTIC_KERNEL = True
#: The heuristic (:meth:`_Run.heuristic`) and the analytic expansion's Reeds-Shepp words
#: (:meth:`_HybridAStar.carry_words`) in the Reeds-Shepp kernel where it is built and is the
#: batch backend; False: numpy and the public Reeds-Shepp functions, the reference (tests).
_HEURISTIC_KERNEL = True
#: The children's poses and closed-set cells in the motion kernel where it is built
#: (:meth:`_HybridAStar.compose`, :meth:`_HybridAStar.keys`); False: se2.compose and
#: :meth:`_HybridAStar.key`, the reference (tests).
_CHILD_KERNEL = True
_rs_c: Any
_mk: Any
try:  # the kernels' search entries are newer than the kernels: an older build has none
    from mobipulator.planning import _rs_kernel as _rs_c
except ImportError:
    _rs_c = None
if _rs_c is not None and not (hasattr(_rs_c, "heuristic") and hasattr(_rs_c, "words")):
    _rs_c = None
try:
    from mobipulator.planning import _motion_kernel as _mk
except ImportError:
    _mk = None
if _mk is not None and not hasattr(_mk, "cells"):
    _mk = None


#: What :meth:`_Run.prepare` may be given: the regrasp graph, the links from the start shape
#: and from the goal shape (or None) to its grasps.
_Prepared = tuple[
    GraspGraph, Mapping[int, tuple[Segment, ...]], Mapping[int, tuple[Segment, ...]] | None
]


@dataclass(frozen=True)
class Stage(abc.ABC):
    """One stage of the search planner: a way of searching, at a resolution level of
    :func:`_levels`, until ``share`` of the search time (counted from when the stages begin).

    Every stage has the one interface :meth:`run`: given the planning run (its tables, its
    deadline set to the stage's end) it returns an EXACT plan, another result (TIMEOUT says the
    time ran out), or None when it found nothing. Subclasses say how they search.
    """

    level: int
    share: float
    #: ``stats["direction"]`` of a plan the stage found
    name = "stage"
    #: it moves the sheet with all four wheels (no such stage runs inside another)
    moves_sheet = False
    #: its result is the run's fallback: the closest approach, reported when no stage succeeds
    fallback = False

    @abc.abstractmethod
    def run(self, run_: _Run, level: _Level) -> PlanningResult | None:
        """Search at ``level`` until ``run_.deadline`` (see the class docstring)."""

    def label(self) -> str:
        """How the reason names it: the name and, for the searches, the level."""
        return self.name if self.moves_sheet else f"{self.name} {self.level}"


class Forward(Stage):
    """Hybrid A* from the start (:meth:`_Run.search`) at the stage's level."""

    name = "forward"
    fallback = True

    def run(self, run_: _Run, level: _Level) -> PlanningResult | None:
        run_.set_level(level)
        return run_.search()


class Backward(Stage):
    """Hybrid A* from the goal back to the start, its plan reversed."""

    name = "backward"

    def run(self, run_: _Run, level: _Level) -> PlanningResult | None:
        """Search from the goal state of the most promising goal grasp back to the start state
        (the scenario reversed, with the start as the final robot pose), until the deadline;
        its plan reversed when it reaches it, else None (a TIMEOUT result when time ran out)."""
        sc, rm = run_.sc, run_.roadmap
        _, order = run_.heuristic(run_.start.T_desk_robot[None], [rm.start])
        gg = run_.goals[int(order[0][0])]
        rsc = dataclasses.replace(
            sc,
            name=f"{sc.name} (reversed)",
            robot_start=gg.T,
            sheet_start=np.asarray(sc.sheet_goal, float),
            sheet_goal=np.asarray(sc.sheet_start, float),
            robot_goal=np.asarray(sc.robot_start, float),
        )
        sub = _Run(run_.o.inner(), rsc, run_.budget, run_.t0)
        sub.deadline = run_.deadline
        # Reversed: the sub-run starts at graph grasp gg.k and ends at this run's start shape
        # (its goal links are this run's start links, both from that shape to the grasps).
        # With a final robot pose here, gg is that pose's shape node, not a graph grasp.
        if gg.k < len(run_.graph.grasps):
            early = sub.prepare((run_.graph, {gg.k: ()}, run_.start_links))
        else:
            early = sub.prepare()
        if early is None:
            sub.set_level(level)
            res = sub.search()
        else:
            res = early
        run_.expansions += sub.expansions
        run_.rejected += sub.rejected
        if res.status is not PlanningStatus.EXACT:
            return res if res.status is PlanningStatus.TIMEOUT else None
        return run_.finish(list(reverse(res.plan.segments)), rm.names[gg.k], {})


class SheetFirst(Stage):
    """Sheet moves to a turning point and a turn there, then a search."""

    name = "sheet-first"
    moves_sheet = True

    def run(self, run_: _Run, level: _Level) -> PlanningResult | None:
        """Move the sheet to a turning point and turn it there with all four wheels driving
        (:func:`~mobipulator.planning.sheet_track.track`), then search from where that ended
        to the goal; restarted until the deadline, turning the sheet at each of
        :func:`~mobipulator.planning.sheet_track.turning_points` in turn, with a new seed each
        round. The plan of the first attempt that reaches the goal, else None."""
        sc = run_.sc
        P0 = np.asarray(sc.sheet_start, float)
        points = turning_points(sc.world, P0, sc.sheet_goal)
        routes = [turn_at_centre(sc.world, P0, sc.sheet_goal, c) for c in points]
        T0, S0 = run_.start.T_desk_robot, run_.start.T_sheet_robot
        seed = 0
        moved = False
        tol_p, tol_a = sc.tolerance
        while now() + 0.05 < run_.deadline:
            ways = routes[seed % len(routes)]
            tr = track(
                run_.robot,
                sc.world,
                T0,
                S0,
                ways,
                run_.wheel,
                run_.deadline,
                run_.checker,
                seed=seed,
                candidates=_TRACK_CANDIDATES,
            )
            seed += 1
            run_.expansions += len(tr.segments)
            moved = moved or bool(tr.segments)
            if not tr.segments:
                if seed >= len(routes) and not moved:
                    return None  # not one step from the start towards any turning point
                continue
            dpos, dth = run_.goal_error(tr.T_desk_robot, tr.T_sheet_robot)
            if dpos <= tol_p and dth <= tol_a and sc.robot_goal is None:
                return run_.finish(list(tr.segments), _SHEET_END, {"sheet_moves": len(tr.segments)})
            if dth > _SEARCH_TURN:
                continue  # the search would have to turn the sheet on: a new attempt instead
            # Search on from where the tracking ended, else from where the sheet's turn ended
            # (the last leg's standing may have run out against an edge).
            starts = [len(tr.segments)]
            if len(tr.passed) >= len(ways) - 1 and tr.passed[len(ways) - 2] < starts[0]:
                starts.append(tr.passed[len(ways) - 2])
            for n_segs in starts:
                stats = {"sheet_moves": n_segs, "sheet_first_attempts": seed}
                res = _search_on(run_, list(tr.segments[:n_segs]), stats)
                if res is not None:
                    return res
        return None


class SheetSearch(Stage):
    """The best-first search in the sheet's space."""

    name = "sheet-search"
    moves_sheet = True

    def run(self, run_: _Run, level: _Level) -> PlanningResult | None:
        """The best-first search in the sheet's space
        (:func:`~mobipulator.planning.sheet_search.sheet_search`) until the deadline, with the
        coarse steps of :data:`_SHEET_SEARCH_STEPS` first and the fine ones next (over one
        cost-to-go grid); its plan when it reaches the goal, else the search of
        :func:`_search_on` from the state closest to it, else None."""
        sc = run_.sc
        T0, S0 = run_.start.T_desk_robot, run_.start.T_sheet_robot
        # The cost-to-go is one uninterruptible computation (about 0.1 CPU s on a 0.5 x 0.4 m
        # desk, 0.25 s at its largest, and scipy's import the first time): only with time for it.
        need = _GRID_SECONDS
        if not counts_work() and "scipy.sparse.csgraph" not in sys.modules:
            need += _SCIPY_IMPORT_SECONDS
        if run_.deadline - now() < 2.0 * need:
            return None
        goal = np.asarray(sc.sheet_goal, float)
        ctg = cost_to_go(sc.world, goal)
        # A tenth of the time is kept for the search on from the closest state.
        stop = run_.deadline - 0.1 * max(run_.deadline - now(), 0.0)
        expansions = 0
        best: SheetSearchResult | None = None
        for step_pos, step_ang, share in _SHEET_SEARCH_STEPS:
            t = now()
            res = sheet_search(
                run_.robot,
                sc.world,
                T0,
                S0,
                goal,
                sc.tolerance,
                run_.wheel,
                t + share * max(stop - t, 0.0),
                run_.checker,
                ctg=ctg,
                step_pos=step_pos,
                step_ang=step_ang,
            )
            expansions += res.expansions
            if best is None or res.reached or res.closest < best.closest:
                best = res
            if res.reached:
                break
        assert best is not None
        res = best
        run_.expansions += expansions
        stats = {"sheet_moves": len(res.segments), "sheet_search_expansions": expansions}
        if res.reached and sc.robot_goal is None:
            return run_.finish(list(res.segments), _SHEET_END, stats)
        if not res.segments:
            return None
        return _search_on(run_, list(res.segments), stats)


def _search_on(run_: _Run, head: list[Segment], stats: dict[str, Any]) -> PlanningResult | None:
    """The plan ``head`` (sheet moves from the start) followed by a search from where it
    ends to the goal (at most a share of the time left), or None."""
    sc = run_.sc
    T, S = run(run_.robot, run_.start.T_desk_robot, run_.start.T_sheet_robot, head)
    rsc = dataclasses.replace(
        sc,
        name=f"{sc.name} (after sheet moves)",
        robot_start=se2.wrap_pose(T),
        sheet_start=se2.wrap_pose(desk_sheet(T, S)),
    )
    sub = _Run(run_.o.inner(), rsc, run_.budget, run_.t0)
    sub.sheet_stages_allowed = False
    t = now()
    sub.deadline = min(run_.deadline, t + 0.1 * (run_.deadline - t) + 0.15)
    res = sub.solve()
    run_.expansions += sub.expansions
    run_.rejected += sub.rejected
    if res.status is not PlanningStatus.EXACT:
        return None
    segs = head + list(res.plan.segments)
    return run_.finish(segs, str(res.stats.get("goal_grasp", "?")), stats)


#: The search stages in turn. Forward at the options' resolution first, then backward from the
#: goal, then finer; "sheet-first" moves the sheet to a turning point and turns it there with
#: all four wheels driving (:mod:`mobipulator.planning.sheet_track`), then searches from where
#: that ended; "sheet-search" is the best-first search in the sheet's space of
#: :mod:`mobipulator.planning.sheet_search`. When the first stage runs out of states (a cramped
#: desk), the sheet stages run next, with the shares of :data:`_CRAMPED`; when the coarse
#: backward stage runs out of states (a tight goal), the finer backward stage runs next, until
#: :data:`_TIGHT_SHARE`. Measured on held-out seeds of the tight cluttered goals: the forward
#: stage at 45 % and the finer backward one at 76 % left it 0.2 s, against 1.2-2.3 s needed.
_STAGES: tuple[Stage, ...] = (
    Forward(0, 0.35),
    Backward(0, 0.5),
    Forward(1, 0.7),
    Backward(1, 0.76),
    SheetFirst(1, 0.86),
    SheetSearch(1, 0.96),
    Forward(2, 1.0),
)
#: ``stats["goal_grasp"]`` of a plan that ends with sheet moves (no grasp of the graph).
_SHEET_END = "where the sheet moves left it"
#: Ends (shares of the search time) of the sheet stages when they run second (cramped desks),
#: in the order they run then: the sheet-space search first (with its compiled kernel it
#: reaches held-out cramped half-turns in 0.1-0.8 CPU s; the tracker first cost 0.9 s each).
_CRAMPED = {"sheet-search": 0.75, "sheet-first": 0.95}
#: End (share of the search time) of the finer backward stage when it runs right after the
#: coarse one, which ran out of states (a tight goal).
_TIGHT_SHARE = 0.85


class _Roadmap:
    """Shape nodes (the graph's grasps, the start shape, the goal shape) and regrasp paths."""

    def __init__(
        self,
        graph: GraspGraph,
        start_links: Mapping[int, tuple[Segment, ...]],
        goal_links: Mapping[int, tuple[Segment, ...]] | None,
        start_shape: FloatArray,
        goal_shape: FloatArray | None,
        robot: Any,
        weights: CostWeights,
        wheel: float | None = None,
    ) -> None:
        n_g = len(graph.grasps)
        wheel = robot.max_wheel_speed if wheel is None else wheel
        self.start = n_g
        self.goal = n_g + 1 if goal_shape is not None else None
        shapes = [g.T_sheet_robot for g in graph.grasps] + [start_shape]
        names = [g.name for g in graph.grasps] + ["start"]
        if goal_shape is not None:
            shapes.append(goal_shape)
            names.append("goal")
        self.shapes = shapes
        self.names = names
        # Grasps of the deep layer and the tilted ones: children only at the finer (rich)
        # levels, so that the first level explores the small graph it always did.
        self.rich_only = [":deep" in nm or ":tilt" in nm for nm in names]
        self.links = links = self.regrasp_links(graph, start_links, goal_links, goal_shape)
        # The same regrasps with the robot moving instead of the sheet where it can: each hand
        # slide run as a null-space slide (all wheels equal; the sheet stays), with how far the
        # robot then moves along its axis on the desk (hand pivots leave it where it is).
        self.null_links: dict[tuple[int, int], tuple[tuple[Segment, ...], float]] = {}
        for ij, segs in links.items():
            variant = _null_variant(robot, segs)
            if variant is not None:
                self.null_links[ij] = variant
        n = len(shapes)
        self.neighbours: list[list[int]] = [[] for _ in range(n)]
        for i, j in links:
            self.neighbours[i].append(j)
        self.cost, self._next = self.cheapest_regrasps(robot, weights)
        #: joined[i][j]: some regrasp path leads from shape node i to j (a finite cost)
        self.joined: list[list[bool]] = np.isfinite(self.cost).tolist()
        self.add_axial_slides(robot, wheel)
        # Null-space links between nodes that no regrasp joins (children of their own).
        self.null_only: list[list[int]] = [[] for _ in range(n)]
        for i, j in self.null_links:
            if (i, j) not in links:
                self.null_only[i].append(j)
        # The heuristic's regrasp costs: through the sheet-still links too.
        hcost = self.cost.copy()
        for (i, j), (segs, _) in self.null_links.items():
            hcost[i, j] = min(hcost[i, j], _memo_cost(robot, segs, weights) + weights.switch)
        for m in range(n):
            hcost = np.minimum(hcost, hcost[:, m : m + 1] + hcost[m : m + 1, :])
        self.hcost = hcost

    def regrasp_links(
        self,
        graph: GraspGraph,
        start_links: Mapping[int, tuple[Segment, ...]],
        goal_links: Mapping[int, tuple[Segment, ...]] | None,
        goal_shape: FloatArray | None,
    ) -> dict[tuple[int, int], tuple[Segment, ...]]:
        """The regrasp paths between shape nodes: the graph's, to and from the start shape and
        the goal shape, and none at all from the start to an equal goal shape."""
        links: dict[tuple[int, int], tuple[Segment, ...]] = dict(graph.links)
        for i, segs in start_links.items():
            links[(self.start, i)] = segs
            links[(i, self.start)] = reverse(segs)
        if goal_links is not None and self.goal is not None:
            for i, segs in goal_links.items():  # goal shape -> grasp i
                links[(i, self.goal)] = reverse(segs)
                links[(self.goal, i)] = segs
        if goal_shape is not None and self.goal is not None:
            if np.allclose(goal_shape, self.shapes[self.start], atol=1e-12):
                links[(self.start, self.goal)] = ()
                links[(self.goal, self.start)] = ()
        return links

    def cheapest_regrasps(self, robot: Any, weights: CostWeights) -> tuple[FloatArray, np.ndarray]:
        """All-pairs cheapest regrasp costs over the links (a switch counted per link) and the
        next node on each cheapest path (Floyd-Warshall on a graph of a dozen nodes)."""
        n = len(self.shapes)
        cost = np.full((n, n), np.inf)
        nxt = -np.ones((n, n), dtype=int)
        for i in range(n):
            cost[i, i] = 0.0
            nxt[i, i] = i
        for (i, j), segs in self.links.items():
            c = _memo_cost(robot, segs, weights) + weights.switch * (1 if segs else 0)
            if c < cost[i, j]:
                cost[i, j] = c
                nxt[i, j] = j
        for m in range(n):
            via = cost[:, m : m + 1] + cost[m : m + 1, :]
            better = via < cost
            cost = np.where(better, via, cost)
            nxt = np.where(better, nxt[:, m : m + 1], nxt)
        return cost, nxt

    def add_axial_slides(self, robot: Any, wheel: float) -> None:
        """Join shape nodes one null-space slide apart (the same shape further along the
        robot's axis, by at most ``_NULL_LINK_REACH``: start and goal shapes, the deep layer)
        by that slide, the robot moving and the sheet still, where no null link joins them."""
        Sh = np.stack(self.shapes)
        rel = se2.relative(Sh[:, None, :], Sh[None, :, :])  # (n, n, 3)
        axial = (
            (np.abs(rel[..., 1]) < 1e-9)
            & (np.abs(se2.wrap_angle(rel[..., 2])) < 1e-9)
            & (np.abs(rel[..., 0]) <= _NULL_LINK_REACH)
            & (np.abs(rel[..., 0]) > 1e-9)
        )
        for i, j in zip(*np.nonzero(axial), strict=True):
            ij = (int(i), int(j))
            if ij not in self.null_links:
                step = float(rel[i, j, 0])
                self.null_links[ij] = (_memo_slide(robot, step, wheel), step)

    def path(self, i: int, j: int) -> tuple[Segment, ...]:
        """Segments of the cheapest regrasp from shape node i to j (empty when i == j)."""
        out: list[Segment] = []
        while i != j:
            n = int(self._next[i, j])
            out.extend(self.links[(i, n)])
            i = n
        return tuple(out)


def _weights(value: Any) -> CostWeights:
    if value is None:
        return CostWeights()
    if isinstance(value, CostWeights):
        return value
    if isinstance(value, str):
        return CostWeights.parse(value)
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(CostWeights().to_dict()))
        if unknown:
            raise InvalidValueError(
                f"weights.{unknown[0]}",
                value[unknown[0]],
                f"one of {list(CostWeights().to_dict())}",
            )
        return CostWeights(**dict(value))
    raise InvalidValueError("weights", value, "CostWeights, a mapping or 'name=value,...'")


class SearchPlanner:
    """Hybrid A* over carries and regrasps (see the module docstring).

    Keyword options are the fields of :class:`SearchOptions`; ``weights`` may also be a mapping
    or a ``"time=1,switch=0.5"`` string.
    """

    name = "search"

    def __init__(self, **options: Any) -> None:
        check_options(self.name, options, set(SearchOptions.__dataclass_fields__))
        opts = dict(options)
        opts["weights"] = _weights(opts.get("weights"))
        self.options = SearchOptions(**opts)

    # ------------------------------------------------------------------------------------
    def plan(
        self, scenario: Scenario, time_budget: float = 5.0, work_budget: int | None = None
    ) -> PlanningResult:
        """Plan for ``scenario`` within ``time_budget`` [s] of wall-clock time or, with
        ``work_budget``, within that many work units (:mod:`~mobipulator.planning.budget`;
        ``time_budget`` is then the wall-clock safety cap)."""
        clock = budget_clock(scenario, time_budget, work_budget)
        with clock.active():
            run_ = _Run(self.options, scenario, clock.seconds, now())
            return finish_result(run_.solve(), clock)


class _Run:
    """One planning run (keeps the per-scenario tables)."""

    def __init__(self, opts: SearchOptions, sc: Scenario, budget: float, t0: float) -> None:
        self.o = opts
        self.sc = sc
        self.robot = sc.robot
        self.budget = budget
        self.t0 = t0
        self.deadline = t0 + _SEARCH_SHARE * budget
        self.wheel = opts.speed_fraction * sc.robot.max_wheel_speed
        self.checker = MotionChecker(sc.world, sc.robot, opts.check_resolution)
        self.start = State(np.asarray(sc.robot_start, float), sc.shape_start)
        self.expansions = 0
        self.rejected = 0  # popped nodes whose motion from the parent was invalid
        self._step_cache: dict[tuple[int, int], tuple[float, Any, Any]] = {}
        self.set_level(_levels(opts, sc.robot.b)[0])
        #: May this run use the sheet stages (not a run inside one of them).
        self.sheet_stages_allowed = True

    def set_level(self, level: _Level) -> None:
        """Use the carry step and radius and the closed-set cells of ``level``."""
        self.level = level
        self.r = level.radius
        w = self.o.weights
        v_arc = carry_speed(self.robot, "L", self.r, self.wheel)
        # Cost per metre of carrying (time and moving together), the heuristic's scale.
        self.carry_cost_per_m = (w.time + w.together) / v_arc
        v_s = carry_speed(self.robot, "S", self.r, self.wheel)
        self.cusp_cost_m = min(10.0, w.reversal * v_s / max(w.time + w.together, 1e-9))
        if hasattr(self, "all_goals"):
            self.use_goals(self.level_goals())

    def use_goals(self, goals: list[_GoalGrasp]) -> None:
        """Search towards ``goals``, with the tables the heuristic reads on every expansion:
        their rear-axle poses, shape nodes, and which of them each shape stands at."""
        self.goals = goals
        self.goal_Q = np.ascontiguousarray(np.stack([g.Q for g in goals]), dtype=float)
        self.goal_ks = [g.k for g in goals]
        # The regrasp costs from every shape node to these goals' (a column per goal).
        self.goal_hcost = np.ascontiguousarray(self.roadmap.hcost[:, self.goal_ks], dtype=float)
        self._here: dict[tuple[int, int], list[_GoalGrasp]] = {}
        self._shapes: dict[tuple[int, int], FloatArray] = {}

    def level_goals(self) -> list[_GoalGrasp]:
        """The goal grasps of this level: the deep and tilted grasps only at the finer levels
        (or when nothing else fits at the goal)."""
        if self.level.moves:
            return self.all_goals
        rm = self.roadmap
        plain = [g for g in self.all_goals if not rm.rich_only[g.k]]
        return plain or self.all_goals

    # ------------------------------------------------------------------------------------
    def elapsed(self) -> float:
        return now() - self.t0

    def result(
        self,
        status: PlanningStatus,
        reason: str,
        segs: Sequence[Segment],
        stats: dict[str, Any] | None = None,
    ) -> PlanningResult:
        segs = tuple(s for s in segs if s.duration > 0)
        T, S = run(self.robot, self.start.T_desk_robot, self.start.T_sheet_robot, segs)
        meta = {"planner": "search", "scenario": self.sc.name, "status": status.value}
        plan = Plan(self.robot, segs, meta)
        st: dict[str, Any] = {"expansions": self.expansions, "rejected": self.rejected}
        st["states_checked"] = self.checker.states_checked
        st.update(stats or {})
        m = plan_metrics(plan, self.start.T_desk_robot, self.start.T_sheet_robot)
        st["metrics"] = m.to_dict()
        st["cost"] = m.cost(self.o.weights)
        st["weights"] = self.o.weights.to_dict()
        return PlanningResult(status, reason, plan, State(T, S), self.elapsed(), st)

    def goal_error(self, T: FloatArray, S: FloatArray) -> tuple[float, float]:
        dpos, dth = se2.distance(se2.compose(T, se2.inverse(S)), self.sc.sheet_goal)
        return float(dpos), float(dth)

    # ------------------------------------------------------------------------------------
    def solve(self) -> PlanningResult:
        early = self.prepare()
        return early if early is not None else self.search_stages()

    def prepare(self, given: _Prepared | None = None) -> PlanningResult | None:
        """Checks, regrasp graph, roadmap and goal grasps; a result when planning ends here.

        ``given`` (the backward stage, :class:`Backward`): the graph and the links to the
        start and goal shapes are already known, and the task was checked in the other
        direction (the same conditions), so they are not computed again.
        """
        sc = self.sc
        goal_shape = None if sc.robot_goal is None else se2.relative(sc.sheet_goal, sc.robot_goal)
        if given is None:
            built = self.build_graph(goal_shape)
            if isinstance(built, PlanningResult):
                return built
            given = built
        graph, start_links, goal_links = given
        self.graph, self.start_links, self.goal_links = graph, start_links, goal_links
        self.roadmap = self.make_roadmap(graph, goal_links, goal_shape)
        goals = self.goal_grasps()
        fitting = 0  # sampled standings that fit at the goal
        if not goals and start_links and sc.robot_goal is None:
            # No grasp of the graph fits at the goal (a tight corner, clutter): add standings
            # at any depth, lateral offset and tilt that fit there, joined to the graph.
            try:
                graph, fitting = self.goal_standings(graph)
            except BudgetExceeded:
                return self.timeout("looking for grasps that fit at the goal")
            self.graph = graph
            self.roadmap = self.make_roadmap(graph, None, None)
            goals = self.goal_grasps()
        if not goals:
            return self.no_goal_grasp(bool(start_links), fitting)
        self.all_goals = goals
        self.use_goals(self.level_goals())
        return None

    def build_graph(self, goal_shape: FloatArray | None) -> _Prepared | PlanningResult:
        """The task checked, the regrasp graph and the links from the start shape (and from
        ``goal_shape``, the final robot pose's, when there is one) to its grasps; a result
        when the task is infeasible or the time runs out first."""
        sc = self.sc
        reason = check_task(sc, self.deadline)
        if reason is not None:
            return self.result(PlanningStatus.INFEASIBLE, reason, ())
        try:
            graph = deep_grasp_graph(self.robot, sc.world, self.wheel, self.deadline)
        except BudgetExceeded:
            return self.timeout("building the regrasp graph")
        goal_links = None
        try:
            start_links = connect(
                self.robot, sc.world, sc.shape_start, graph, self.wheel, self.deadline
            )
            if goal_shape is not None:
                goal_links = connect(
                    self.robot, sc.world, goal_shape, graph, self.wheel, self.deadline
                )
        except BudgetExceeded:
            return self.timeout("connecting the start to the regrasp graph")
        return graph, start_links, goal_links

    def make_roadmap(
        self,
        graph: GraspGraph,
        goal_links: Mapping[int, tuple[Segment, ...]] | None,
        goal_shape: FloatArray | None,
    ) -> _Roadmap:
        """The roadmap of ``graph`` with this run's start links (and the goal's, if any)."""
        return _Roadmap(
            graph,
            self.start_links,
            goal_links,
            self.sc.shape_start,
            goal_shape,
            self.robot,
            self.o.weights,
            self.wheel,
        )

    def no_goal_grasp(self, joined: bool, fitting: int) -> PlanningResult:
        """The result when no goal grasp was found: why (``joined``: the start joins the
        regrasp graph; ``fitting``: sampled standings that fit at the goal). APPROXIMATE, never
        INFEASIBLE: the joining moves and the samples are finite sets, not a proof."""
        if not joined:
            why = (
                "the robot's start on the sheet could not be joined to the regrasp graph by "
                "the hand moves tried (turning square, sliding, pivots about either hand), and "
                "that standing does not fit at the goal; no plan was searched for"
            )
        elif self.sc.robot_goal is not None:
            why = (
                "the final robot pose could not be joined to the regrasp graph by the hand "
                "moves tried; no plan was searched for"
            )
        elif fitting:
            why = (
                f"{fitting} sampled standings of the robot fit with the sheet at its goal, but "
                "none could be joined to the regrasp graph by the hand moves tried"
            )
        else:
            # check_task found no proof that no standing fits (it would have said INFEASIBLE):
            # the grasps and samples tried are no proof either.
            why = (
                "no grasp of the sheet tried puts the robot on the desk and clear of obstacles "
                f"with the sheet at its goal ({len(self.roadmap.shapes)} grasps and 400 sampled "
                "standings tried; not a proof that none does); no plan was searched for"
            )
        return self.result(PlanningStatus.APPROXIMATE, why, ())

    def search_stages(self) -> PlanningResult:
        """Use the whole budget before giving up: the stages of :data:`_STAGES` in turn, each
        until its share of the search time (a stage that runs out of states early passes its
        time on). Forward stages search from the start; a backward stage searches from the
        goal state of the most promising goal grasp to the start state and returns its plan
        reversed (a motion run backwards visits the same states, so it is as valid): tight
        goals (corners, clutter) are easier to leave than to enter."""
        levels = _levels(self.o, self.robot.b)
        final = self.deadline
        begin = now()
        last: PlanningResult | None = None
        timed_out = False
        tried: list[str] = []
        stages = [st for st in _STAGES if self.sheet_stages_allowed or not st.moves_sheet]
        i = 0
        while i < len(stages):
            stage = stages[i]
            i += 1
            stage_end = begin + stage.share * (final - begin)
            if stage_end <= now() + 0.01 and last is not None:
                continue  # the first forward stage always runs (it reports its own timeout)
            self.deadline = stage_end
            tried.append(stage.label())
            res = stage.run(self, levels[stage.level])
            if stage.fallback:
                assert res is not None
                last = res
            self.deadline = final
            if res is not None and res.status is PlanningStatus.EXACT:
                res.stats["resolution_level"] = stage.level
                res.stats["direction"] = stage.name
                return res
            if res is not None and res.status is PlanningStatus.TIMEOUT:
                timed_out = True
            cramped = i == 1 and res is not None and res.status is PlanningStatus.APPROXIMATE
            moved = sorted(
                (st for st in stages[i:] if st.moves_sheet),
                key=lambda st: list(_CRAMPED).index(st.name),
            )
            if cramped and moved:
                # The coarse search ran out of states: the desk is cramped; move the sheet first.
                for st in moved:
                    stages.remove(st)
                stages[i:i] = [dataclasses.replace(st, share=_CRAMPED[st.name]) for st in moved]
            if isinstance(stage, Backward) and stage.level == 0 and res is None:
                # The coarse backward search ran out of states: the goal is tight (a standing
                # with a centimetre of room); the finer backward search leaves it, so it runs
                # next, with the time the coarse searches did not use.
                finer = [st for st in stages[i:] if isinstance(st, Backward) and st.level == 1]
                for st in finer:
                    stages.remove(st)
                stages[i:i] = [dataclasses.replace(st, share=_TIGHT_SHARE) for st in finer]
        assert last is not None
        # The stages used the whole search time (a sheet stage stops at its deadline without a
        # status of its own): a timeout, not a search that ran out of states.
        timed_out = timed_out or now() + 0.05 >= final
        why = (
            f"{last.reason} (search stages tried: {', '.join(tried)}; the plan is the forward "
            "search's closest approach)"
        )
        status = PlanningStatus.TIMEOUT if timed_out else PlanningStatus.APPROXIMATE
        if status is PlanningStatus.TIMEOUT and last.status is not PlanningStatus.TIMEOUT:
            why = f"{describe_budget(self.budget)} ran out; {why}"
        return dataclasses.replace(last, status=status, reason=why)

    def goal_standings(self, graph: GraspGraph, count: int = 4) -> tuple[GraspGraph, int]:
        """``graph`` with up to ``count`` extra grasps that fit with the sheet at its goal,
        drawn at random (seeded: the same task gives the same grasps), best clearance first;
        and how many of the sampled standings fit."""
        sc, robot = self.sc, self.robot
        rng = np.random.default_rng(13)
        S = random_standings(rng, robot, sc.world.sheet_half_extent, 400, sc.world.margins)
        C = clearance_matrix(sc.world, robot, se2.compose(sc.sheet_goal, S), S).min(-1)
        order = [int(i) for i in np.argsort(-C) if C[i] >= 0.0]
        picked: list[FloatArray] = []
        for i in order:
            if len(picked) >= count:
                break
            # Spread out: at least 2 cm (front axle) or 20 degrees from those already picked.
            if all(
                np.hypot(*(S[i, :2] - p[:2])) > 0.02
                or abs(float(se2.wrap_angle(S[i, 2] - p[2]))) > 0.35
                for p in picked
            ):
                picked.append(S[i])
        extended = with_extra_grasps(robot, sc.world, graph, picked, self.wheel, self.deadline)
        return extended, len(order)

    def timeout(self, during: str) -> PlanningResult:
        return self.result(
            PlanningStatus.TIMEOUT,
            f"{describe_budget(self.budget)} ran out while {during}, before any search",
            (),
        )

    def goal_grasps(self) -> list[_GoalGrasp]:
        rm = self.roadmap
        cand = [rm.goal] if rm.goal is not None else list(range(len(rm.shapes)))
        ks = [k for k in cand if k is not None and np.isfinite(rm.cost[rm.start, k])]
        if not ks:
            return []
        S = np.stack([rm.shapes[k] for k in ks])
        T = se2.compose(self.sc.sheet_goal, S)
        C = clearance_matrix(self.sc.world, self.robot, T, S)
        ok = C.min(-1) >= 0.0
        out = []
        for k, Tk, good in zip(ks, T, ok, strict=True):
            if good:
                out.append(_GoalGrasp(k, Tk, rear_axle_pose(self.robot, Tk)))
        # Tilted grasps only where no untilted one fits: every goal grasp costs the heuristic
        # a Reeds-Shepp length per state.
        square = [g for g in out if ":tilt" not in rm.names[g.k]]
        return square or out

    # ------------------------------------------------------------------------------------
    def heuristic(self, Ts: FloatArray, ks: Sequence[int]) -> tuple[FloatArray, np.ndarray]:
        """Cost-to-go estimates (n,) of the robot poses ``Ts`` (n, 3) on shape nodes ``ks``
        and each state's goal grasps, best first (n, m): the regrasp cost to each goal grasp
        plus ``carry_cost_per_m`` times the Reeds-Shepp length to its rear-axle pose. In one
        call of the Reeds-Shepp kernel where it is built (``_HEURISTIC_KERNEL``), else in
        numpy (the reference it is tested against, bit for bit)."""
        n, m = len(ks), len(self.goals)
        if _HEURISTIC_KERNEL and _rs_c is not None and reeds_shepp.BATCH_BACKEND == "c":
            hmin = np.empty(n)
            order = np.empty((n, m), dtype=np.int64)
            _rs_c.heuristic(
                np.ascontiguousarray(Ts, dtype=float),
                np.asarray(ks, dtype=np.int64),
                float(self.robot.a),
                self.goal_Q,
                self.goal_hcost,
                self.r,
                self.carry_cost_per_m,
                hmin,
                order,
            )
            return hmin, order
        Q = rear_axle_pose(self.robot, Ts)
        L = reeds_shepp.path_lengths(
            np.repeat(Q, m, axis=0), np.tile(self.goal_Q, (n, 1)), self.r
        ).reshape(n, m)
        R = self.goal_hcost[np.asarray(ks)]
        H = R + self.carry_cost_per_m * L
        # Stable: numpy's default sort orders ties by the machine's SIMD sort.
        return H.min(-1), H.argsort(-1, kind="stable")

    def goals_at(self, k: int, off: float) -> list[_GoalGrasp]:
        """The goal grasps whose shape is shape node ``k`` with the robot ``off`` [m] further
        along its axis (a multiple of the null-slide step)."""
        key = (k, round(off / _NULL_STEP))
        hit = self._here.get(key)
        if hit is None:
            shape = self.shape(k, off)
            hit = [g for g in self.goals if _same_shape(shape, self.roadmap.shapes[g.k])]
            self._here[key] = hit
        return hit

    def at_goal_shape(self, T: FloatArray, k: int, off: float) -> float:
        """Cost-to-go of a robot repositioned ``off`` [m] from shape node ``k`` that stands at
        a goal grasp's shape: the carry alone (no regrasp); inf when it stands at none."""
        here = self.goals_at(k, off)
        if not here:
            return math.inf
        Q = rear_axle_pose(self.robot, T[None])
        L = reeds_shepp.path_lengths(
            np.repeat(Q, len(here), axis=0), np.stack([g.Q for g in here]), self.r
        )
        return float(self.carry_cost_per_m * np.min(L))

    def shape(self, k: int, off: float) -> FloatArray:
        """The shape of node ``k`` with the robot ``off`` [m] further along its axis."""
        S = self.roadmap.shapes[k]
        if off == 0.0:
            return S
        key = (k, round(off / _NULL_STEP))
        hit = self._shapes.get(key)
        if hit is None:
            hit = self._shapes[key] = se2.compose(S, np.array([off, 0.0, 0.0]))
        return hit

    def search(self) -> PlanningResult:
        """Hybrid A* from the start at the current level (:class:`_HybridAStar`)."""
        return _HybridAStar(self).search()

    def polish(self, segs: list[Segment], stats: dict[str, Any]) -> list[Segment]:
        """``segs`` shortened by the shortcut pass when it makes them cheaper and the exact
        simulator finds the shortened plan valid; else ``segs``. ``stats["shortcut"]`` says
        what it did."""
        if self.o.shortcut_checks <= 0 or len(segs) < 2:
            return segs
        end = self.t0 + _SHORTCUT_END * self.budget - _SIMULATOR_SECONDS
        if now() >= end - 0.25 * _SIMULATOR_SECONDS:
            return segs  # too little time to shorten the plan and simulate it
        from mobipulator.sim import simulate

        before = tuple(s for s in segs if s.duration > 0)
        r = shortcut(
            self.robot,
            self.start.T_desk_robot,
            self.start.T_sheet_robot,
            before,
            self.wheel,
            self.checker,
            self.o.weights,
            max_checks=self.o.shortcut_checks,
            deadline=end,
        )
        info: dict[str, Any] = {
            "checks": r.checks,
            "replaced": r.replaced,
            "segments_before": len(before),
            "cost_before": r.cost_before,
            "used": False,
        }
        stats["shortcut"] = info
        if (len(r.segments) == len(before) and r.replaced == 0) or r.cost_after >= r.cost_before:
            return segs
        if now() > self.t0 + _SIMULATE_BY * self.budget:
            return segs  # no time left to simulate the shortened plan: the one found stays
        # Certified by the validator run by run; the exact simulator checks the whole plan.
        sim = simulate(self.sc, Plan(self.robot, r.segments), sample_step=1e9)
        T, S = run(self.robot, self.start.T_desk_robot, self.start.T_sheet_robot, r.segments)
        T0, S0 = run(self.robot, self.start.T_desk_robot, self.start.T_sheet_robot, before)
        same_end = float(np.abs(T - T0).max()) < 1e-7 and float(np.abs(S - S0).max()) < 1e-7
        if not (sim.ok and same_end):
            return segs
        info.update(used=True, cost_after=r.cost_after, segments_after=len(r.segments))
        return list(r.segments)

    def finish(self, segs: list[Segment], goal_name: str, stats: dict[str, Any]) -> PlanningResult:
        segs = self.polish(segs, stats)
        T, S = run(self.robot, self.start.T_desk_robot, self.start.T_sheet_robot, segs)
        dpos, dth = self.goal_error(T, S)
        tol_p, tol_a = self.sc.tolerance
        stats["goal_grasp"] = goal_name
        exact = dpos <= tol_p and dth <= tol_a
        if self.sc.robot_goal is not None:
            rp, ra = se2.distance(T, self.sc.robot_goal)
            exact = exact and float(rp) <= tol_p and float(ra) <= tol_a
        # The validator is certified; the simulator double-checks when the budget leaves room.
        spare = self.t0 + self.budget - now()
        stats["verified_by_simulator"] = bool(stats.get("shortcut", {}).get("used"))
        if self.o.verify and spare > 0.1 * self.budget and not stats["verified_by_simulator"]:
            from mobipulator.sim import simulate

            stats["verified_by_simulator"] = True

            plan = Plan(self.robot, tuple(s for s in segs if s.duration > 0))
            sim = simulate(self.sc, plan, sample_step=max(plan.duration, 1.0))
            if not sim.ok:
                ev = sim.events[0]
                return self.result(
                    PlanningStatus.APPROXIMATE,
                    f"the exact simulator found {ev.constraint} violated at {ev.time:.3f} s; "
                    "the plan is returned for inspection",
                    segs,
                    stats,
                )
        if exact:
            return self.result(
                PlanningStatus.EXACT,
                f"reached the goal (error {dpos * 1000:.3f} mm, {math.degrees(dth):.3f} deg) "
                "with the robot "
                + (goal_name if goal_name == _SHEET_END else f"at grasp {goal_name}"),
                segs,
                stats,
            )
        return self.result(
            PlanningStatus.APPROXIMATE,
            f"the plan ends {dpos * 1000:.1f} mm, {math.degrees(dth):.2f} deg from the goal, "
            "outside the tolerance",
            segs,
            stats,
        )


class _HybridAStar:
    """The Hybrid A* search of one planning run at the run's level (module docstring, steps
    3-4): the open and closed sets over (robot pose, shape node, offset), the children (carry
    primitives, regrasps, robot-only moves), the analytic expansion and the cheapest plan found.

    The run keeps what every stage shares: the roadmap, the goal grasps and the heuristic over
    them, the validator, the counters and the deadline, and assembles the result.
    """

    def __init__(self, run_: _Run) -> None:
        self.run = run_
        self.begin()

    def carry_words(
        self, Q0: FloatArray, Q_goal: FloatArray
    ) -> list[tuple[str, tuple[float, ...]]]:
        """Reeds-Shepp words (kinds and signed lengths [m]) from the rear-axle pose ``Q0`` to
        ``Q_goal``: the shortest, and the cheapest under the reversal weight when that is
        another path (it may collide where the shortest does not, or the other way round)."""
        run_ = self.run
        # Both from one evaluation of the candidate words: in the C kernel where it is built
        # (the frame change there too, without the public function's checks of its input),
        # else the public function (the reference, the same words and lengths bit for bit).
        both: tuple[tuple[str, tuple[float, ...]], ...]
        if _HEURISTIC_KERNEL and _rs_c is not None and reeds_shepp.BATCH_BACKEND == "c":
            x0, y0, th0 = Q0.tolist()
            x1, y1, th1 = Q_goal.tolist()
            i, p, j, q = _rs_c.words(
                x0, y0, th0, x1, y1, th1, run_.r, run_.cusp_cost_m, reeds_shepp.GEAR_TOL
            )
            both = ((GENERATORS[i].word, p), (GENERATORS[j].word, q))
        else:
            both = reeds_shepp.shortest_and_cheapest_words(
                Q0, Q_goal, run_.r, cusp_cost=run_.cusp_cost_m
            )
        return list(both[:1] if both[1] == both[0] else both)

    def carry_segments(self, word: tuple[str, tuple[float, ...]]) -> tuple[Segment, ...]:
        """The carry segments of a Reeds-Shepp word at this level (pieces of no length
        skipped)."""
        run_ = self.run
        return tuple(
            carry(run_.robot, kind, length, run_.r, run_.wheel)
            for kind, length in zip(word[0], word[1], strict=True)
            if abs(length) > 1e-12
        )

    def ends_at(self, T: FloatArray, segs: Sequence[Segment], Q_goal: FloatArray) -> bool:
        """The carry ``segs`` from ``T`` ends with the rear axle at ``Q_goal`` (1e-7 m, rad):
        false for a path that misses its goal (rounding of a degenerate word)."""
        x, y, th = _carry_end(self.run.robot, T, segs)
        a = self.run.robot.a
        dx = x - a * math.cos(th) - float(Q_goal[0])
        dy = y - a * math.sin(th) - float(Q_goal[1])
        dth = abs(float(se2.wrap_angle(th - float(Q_goal[2]))))
        return math.hypot(dx, dy) <= 1e-7 and dth <= 1e-7

    def step_cost(self, before: tuple[Segment, ...], segs: tuple[Segment, ...]) -> float:
        """Cost of ``segs`` run after ``before`` (its last segment sets switches and reversals).

        Cached by identity: the primitives and regrasp paths are shared objects.
        """
        run_ = self.run
        key = (id(before[-1]) if before else 0, id(segs))
        hit = run_._step_cache.get(key)
        if hit is not None:
            return hit[0]
        w = run_.o.weights
        c = cost_of(run_.robot, list(before) + list(segs), w) - cost_of(run_.robot, before, w)
        run_._step_cache[key] = (c, before, segs)  # keeps the keyed objects alive
        return c

    def key(self, T: FloatArray, k: int, off: float = 0.0) -> tuple[int, int, int, int, int]:
        run_ = self.run
        lv = run_.level
        n_h = max(1, round(2 * math.pi / lv.heading))
        x, y, th = T.tolist()  # scalar arithmetic: numpy's per-call cost on one pose is most of it
        h = round(math.remainder(th, 2 * math.pi) / (2 * math.pi) * n_h) % n_h
        return (round(x / lv.xy), round(y / lv.xy), h, k, round(off / _NULL_STEP))

    def chain(self, node: _Node) -> list[Segment]:
        parts: list[tuple[Segment, ...]] = []
        n: _Node | None = node
        while n is not None:
            parts.append(n.segs)
            n = n.parent
        return [s for p in reversed(parts) for s in p]

    def carry_primitives(self) -> tuple[list[Segment], list[Segment | None]]:
        """The carries of this level and their half-length versions (None: no half version).

        Arcs of the level's radius and straight lines, forwards and backwards; single-wheel
        sweeps (arcs of radius ``b``, one foot still) and turns in place by the heading cell.
        """
        run_ = self.run
        lv, robot, wheel = run_.level, run_.robot, run_.wheel
        full: list[Segment] = []
        half: list[Segment | None] = []
        for sgn in (1.0, -1.0):
            for kd in KINDS:
                full.append(carry(robot, kd, sgn * lv.step, lv.radius, wheel))
                half.append(carry(robot, kd, 0.5 * sgn * lv.step, lv.radius, wheel))
            if not lv.rich:
                continue
            if lv.radius > robot.b + 1e-9:
                for kd in ("L", "R"):
                    full.append(carry(robot, kd, sgn * lv.step, robot.b, wheel))
                    half.append(carry(robot, kd, 0.5 * sgn * lv.step, robot.b, wheel))
            full.append(turn_in_place(robot, sgn * lv.heading, wheel))
            half.append(None)
        return full, half

    def search(self) -> PlanningResult:
        """Search until a plan is found and the improvement phase ends, the open list is
        empty or the run's deadline passes: the run's EXACT result (assembled and shortened by
        :meth:`_Run.finish`), else its closest approach (APPROXIMATE or TIMEOUT)."""
        # The loop makes and drops nodes, tuples and arrays by the hundred thousand, none of them
        # in a reference cycle (a node points to its parent only): the cyclic collector would
        # only walk the growing open list over and over (measured: 5-20 % of a search). The
        # open and closed sets are emptied before it resumes: freed by reference counting,
        # their objects leave its allocation count where it was, so resuming starts no
        # collection over them either.
        collecting = gc.isenabled()
        gc.disable()
        try:
            self.loop()
            result = self.outcome()
            self.open.clear()
            self.closed.clear()
        finally:
            if collecting:
                gc.enable()
        return result

    def loop(self) -> None:
        """:meth:`search`'s loop: pop, admit, expand analytically, push the children."""
        run_ = self.run
        # Longest expansion so far [s]: the next one must fit before the deadline. The first
        # (with the analytic expansion to every goal grasp) takes about this long.
        exp_time = 0.01
        while self.open:
            t_exp = now()
            if t_exp + exp_time > run_.deadline:
                self.timed_out = True
                break
            f, _, node, order = heapq.heappop(self.open)
            best = self.best
            if best is not None and (f >= best[0] or self.after_first >= self.improve_after):
                break
            if not self.admit(node):
                continue
            self.analytic_expansion(node, order)
            if now() > run_.deadline:
                self.timed_out = self.best is None
                break
            if self.push_children(node, self.children(node)):
                exp_time = max(exp_time, now() - t_exp)

    def begin(self) -> None:
        """The open list with the start node alone, an empty closed set, and this level's
        children tables (the carry primitives, their pose changes, the null slides)."""
        run_ = self.run
        rm, robot = run_.roadmap, run_.robot
        self.counter = itertools.count()
        T0 = run_.start.T_desk_robot
        h0, order0 = run_.heuristic(T0[None], [rm.start])
        root = _Node(T0, rm.start, 0.0, (), None, float(h0[0]))
        self.open: list[tuple[float, int, _Node, np.ndarray]] = [
            (float(h0[0]), next(self.counter), root, order0[0])
        ]
        self.closed: set[tuple[int, int, int, int, int]] = set()
        #: cost, segments and goal grasp name of the cheapest plan found
        self.best: tuple[float, list[Segment], str] | None = None
        #: the expanded node of least heuristic (the closest approach) and its heuristic
        self.best_partial: tuple[float, _Node] = (float(h0[0]), root)
        self.after_first = 0  # expansions since the first plan was found
        self.improve_after = 0  # ... and how many the search goes on for
        self.timed_out = False
        self.nulls = {
            d: (null_slide(robot, d, run_.wheel, "reposition: null slide"),)
            for d in (-_NULL_STEP, _NULL_STEP)
        }
        self.carry_segs, self.half_segs = self.carry_primitives()
        # One tuple per primitive, shared by every child: step_cost caches by identity.
        self.carry_tuples = [(sg,) for sg in self.carry_segs]
        self.half_tuples = {id(sg): (sg,) for sg in self.half_segs if sg is not None}
        # The robot's pose change over each carry primitive, in its own frame at the start.
        self.carry_moves = np.stack(
            [run(robot, np.zeros(3), np.zeros(3), (sg,))[0] for sg in self.carry_segs]
        )
        self.half_moves = np.stack(
            [
                run(robot, np.zeros(3), np.zeros(3), (sg,))[0]
                for sg in self.half_segs
                if sg is not None
            ]
        )
        self.half_index = np.cumsum([sg is not None for sg in self.half_segs]) - 1
        # The carries' and the half carries' pose changes in one table: one compose a node.
        self.all_moves = np.concatenate([self.carry_moves, self.half_moves])
        self.rear_move = np.array([[-robot.a, 0.0, 0.0]])

    def admit(self, node: _Node) -> bool:
        """Close a popped node and count its expansion, when its cell is not closed yet and its
        motion from the parent is valid (lazy validation: a child's motion is checked when it
        is popped, not when it is made; most children are never popped before the search
        ends). An invalid full-length carry queues its half-length version instead."""
        run_ = self.run
        key = node.key if node.key is not None else self.key(node.T, node.k, node.off)
        if key in self.closed:
            return False
        parent = node.parent
        if parent is not None and not run_.checker.check_one(
            parent.T, run_.shape(parent.k, parent.off), node.segs
        ):
            run_.rejected += 1
            self.queue_half_carry(node, parent)
            return False
        self.closed.add(key)
        run_.expansions += 1
        if node.h < self.best_partial[0]:
            self.best_partial = (node.h, node)
        if self.best is not None:
            self.after_first += 1
        return True

    def queue_half_carry(self, node: _Node, parent: _Node) -> None:
        """Queue the half-length carry of ``node`` (whose full-length carry from ``parent`` is
        invalid), when it has one that leads somewhere and its cell is open."""
        alt_key = None if node.alt is None else self.key(node.alt[0], node.k, node.off)
        if node.alt is None or alt_key in self.closed:
            return
        T1, half, h1, od1 = node.alt
        if math.isfinite(h1):
            one = self.half_tuples[id(half)]
            g1 = parent.g + self.step_cost(parent.segs[-1:], one)
            short = _Node(T1, node.k, g1, one, parent, h1, None, node.off, alt_key)
            heapq.heappush(self.open, (g1 + h1, next(self.counter), short, od1))

    def analytic_expansion(self, node: _Node, order: np.ndarray) -> None:
        """Regrasp to a goal grasp at ``node``, then carry straight to the goal: keep the
        cheapest valid such plan (``order``: the goal grasps by the node's heuristic)."""
        run_ = self.run
        o, rm, robot = run_.o, run_.roadmap, run_.robot
        prefix = self.chain(node)
        for gg, segs in self.valid_goal_motions(node, order):
            full = prefix + list(segs)
            c = cost_of(robot, full, o.weights)
            if self.best is None:
                self.improve_after = max(
                    o.extra_expansions, math.ceil(o.improve_ratio * run_.expansions)
                )
            if self.best is None or c < self.best[0]:
                self.best = (c, full, rm.names[gg.k])

    def valid_goal_motions(
        self, node: _Node, order: np.ndarray
    ) -> list[tuple[_GoalGrasp, tuple[Segment, ...]]]:
        """The analytic expansion's valid motions from ``node`` (:meth:`goal_carries`), in
        order: made and checked in one call of the motion kernel where it is built, else (the
        reference the kernel is tested against) segments made here, carries that miss their
        goal dropped, and the rest checked by the validator (a coarse pass first)."""
        run_ = self.run
        specs = self.goal_carries(node, order)
        if not specs:
            return []
        shape = run_.shape(node.k, node.off)
        got = None
        if _ANALYTIC_KERNEL:
            got = run_.checker.check_carries(
                node.T,
                shape,
                [sp.head for sp in specs],
                np.array([sp.T_from for sp in specs]),
                np.array([sp.goal.Q for sp in specs]),
                [sp.word for sp in specs],
                run_.r,
                run_.wheel,
            )
        if got is not None:
            kept, ok = got
            return [
                (sp.goal, sp.head + self.carry_segments(sp.word))
                for sp, k, good in zip(specs, kept, ok, strict=True)
                if k and good
            ]
        motions = []
        for sp in specs:
            tail = self.carry_segments(sp.word)
            if self.ends_at(sp.T_from, tail, sp.goal.Q):
                motions.append((sp.goal, sp.head + tail))
        ok = run_.checker.check(
            [Candidate(node.T, shape, segs) for _, segs in motions], refute_first=True
        )
        return [m for m, good in zip(motions, ok, strict=True) if good]

    def goal_carries(self, node: _Node, order: np.ndarray) -> list[_GoalCarry]:
        """The analytic expansion's candidate motions from ``node``: to each of the best
        ``expansion_candidates`` goal grasps (and first those a repositioned robot already
        stands at), the regrasp there and the Reeds-Shepp carries of :meth:`carry_words` to
        the goal."""
        run_ = self.run
        rm, robot = run_.roadmap, run_.robot
        tries = [run_.goals[int(i)] for i in order[: run_.o.expansion_candidates]]
        # From a repositioned robot: back onto shape node k first (the sheet stays).
        back: tuple[Segment, ...] = ()
        T_k = node.T
        if node.off != 0.0:
            back = (null_slide(robot, -node.off, run_.wheel, "reposition: null slide"),)
            T_k = se2.compose(node.T, np.array([-node.off, 0.0, 0.0]))
        here: list[_GoalGrasp] = []  # goal grasps the repositioned robot already stands at
        if node.off != 0.0:
            here = run_.goals_at(node.k, node.off)
            tries = here + [t for t in tries if all(t is not h for h in here)]
        Q_from: dict[bool, FloatArray] = {}  # rear-axle poses of node.T and T_k, made once
        specs = []
        joined = rm.joined[node.k]
        for gg in tries:
            if not joined[gg.k]:
                continue
            at = any(gg is h for h in here)
            head = () if at else back + rm.path(node.k, gg.k)
            T_from = node.T if at else T_k
            if at not in Q_from:
                Q_from[at] = self.rear_axle(T_from)
            for word in self.carry_words(Q_from[at], gg.Q):
                specs.append(_GoalCarry(gg, head, T_from, word))
        return specs

    def children(self, node: _Node) -> list[_Kid]:
        """The children of ``node`` (validated when popped): carries, regrasps along the
        roadmap and robot-only repositioning."""
        return self.carry_kids(node) + self.regrasp_kids(node) + self.reposition_kids(node)

    def carry_kids(self, node: _Node) -> list[_Kid]:
        """Each carry primitive from ``node``, with its half-length version at rich levels."""
        rich = self.run.level.rich
        p = len(self.carry_tuples)
        T_all = self.compose(node.T, self.all_moves if rich else self.carry_moves)
        kids: list[_Kid] = []
        for i, one in enumerate(self.carry_tuples):
            half_seg = self.half_segs[i]
            alt = None
            if rich and half_seg is not None:
                alt = (T_all[p + self.half_index[i]], half_seg)
            kids.append((T_all[i], node.k, one, alt, node.off))
        return kids

    def compose(self, T: FloatArray, moves: FloatArray) -> FloatArray:
        """``se2.compose(T, moves)`` for one pose and (n, 3) moves: in the motion kernel where
        it is built (``_CHILD_KERNEL``), bit for bit."""
        if not (_CHILD_KERNEL and _mk is not None):
            return se2.compose(T, moves)
        out = np.empty(moves.shape)
        _mk.compose(np.ascontiguousarray(T, dtype=float), moves, out)
        return out

    def rear_axle(self, T: FloatArray) -> FloatArray:
        """``rear_axle_pose(robot, T)`` of one pose (``se2.compose(T, (-a, 0, 0))`` to the bit):
        in the motion kernel where it is built (``_CHILD_KERNEL``)."""
        if not (_CHILD_KERNEL and _mk is not None):
            return rear_axle_pose(self.run.robot, T)
        return self.compose(T, self.rear_move)[0]

    def keys(self, Ts: FloatArray, kids: Sequence[_Kid]) -> list[tuple[int, int, int, int, int]]:
        """The closed-set cells (:meth:`key`) of the ``kids`` at the poses ``Ts`` (n, 3): in
        the motion kernel where it is built (``_CHILD_KERNEL``), else one by one."""
        if not (_CHILD_KERNEL and _mk is not None):
            return [self.key(kd[0], kd[1], kd[4]) for kd in kids]
        lv = self.run.level
        n_h = max(1, round(2 * math.pi / lv.heading))
        out = np.empty((len(kids), 3), dtype=np.int64)
        _mk.cells(Ts, lv.xy, n_h, out)
        return [
            (x, y, h, kd[1], round(kd[4] / _NULL_STEP))
            for (x, y, h), kd in zip(out.tolist(), kids, strict=True)
        ]

    def regrasp_kids(self, node: _Node) -> list[_Kid]:
        """Regrasps from ``node``'s shape node to its roadmap neighbours (the deep and tilted
        grasps and the sheet-still variants only at the levels with the wider move set); none
        from a repositioned robot."""
        run_ = self.run
        rm = run_.roadmap
        kids: list[_Kid] = []
        if node.off != 0.0:
            return kids
        rich = run_.level.moves
        for j in rm.neighbours[node.k]:
            if rm.rich_only[j] and not rich:
                continue
            kids.append((node.T, j, rm.links[(node.k, j)], None, 0.0))
            null = rm.null_links.get((node.k, j)) if rich else None
            if null is not None:
                T1 = se2.compose(node.T, np.array([null[1], 0.0, 0.0]))
                kids.append((T1, j, null[0], None, 0.0))
        for j in rm.null_only[node.k] if rich else ():
            segs_j, advance = rm.null_links[(node.k, j)]
            T1 = se2.compose(node.T, np.array([advance, 0.0, 0.0]))
            kids.append((T1, j, segs_j, None, 0.0))
        return kids

    def reposition_kids(self, node: _Node) -> list[_Kid]:
        """Robot-only repositioning (levels with the wider move set): a null-space slide along
        the robot's axis (the sheet stays), up to ``_NULL_REACH`` [m] from the shape node."""
        kids: list[_Kid] = []
        for d, one in self.nulls.items() if self.run.level.moves else ():
            off1 = round((node.off + d) / _NULL_STEP) * _NULL_STEP
            if abs(off1) <= _NULL_REACH + 1e-12:
                T1 = se2.compose(node.T, np.array([d, 0.0, 0.0]))
                kids.append((T1, node.k, one, None, off1))
        return kids

    def push_children(self, node: _Node, kids: list[_Kid]) -> bool:
        """Queue the ``kids`` of ``node`` whose cells are open and whose heuristic is finite;
        False when every cell was closed already."""
        run_ = self.run
        # The half-length carries' poses and heuristics in the same batch (used where the
        # full-length carry turns out invalid, one by one they cost as much as the batch); the
        # heuristic of a state depends on nothing else in the batch, so closed kids' rows cost
        # a little work and change nothing.
        with_alt = [j for j, kd in enumerate(kids) if kd[3] is not None]
        n_kids = len(kids)
        Ts = np.stack([kd[0] for kd in kids] + [kids[j][3][0] for j in with_alt])  # type: ignore[index]
        keys = self.keys(Ts[:n_kids], kids)
        fresh = [j for j, kk in enumerate(keys) if kk not in self.closed]
        if not fresh:
            return False
        H, orders = run_.heuristic(Ts, [kd[1] for kd in kids] + [kids[j][1] for j in with_alt])
        alt_of = {j: n_kids + m for m, j in enumerate(with_alt)}
        last = node.segs[-1:]
        H_list = H.tolist()  # Python floats: the same values, without numpy scalars
        for j in fresh:
            T1, k1, segs, alt, off1 = kids[j]
            h = H_list[j]
            if off1 != 0.0:
                h = min(h, run_.at_goal_shape(T1, k1, off1))
            if not math.isfinite(h):
                continue
            alt_h = None
            if alt is not None:
                m = alt_of[j]
                alt_h = (alt[0], alt[1], H_list[m], orders[m])
            step_cost = self.step_cost(last, segs)
            child = _Node(T1, k1, node.g + step_cost, segs, node, h, alt_h, off1, keys[j])
            heapq.heappush(self.open, (child.g + h, next(self.counter), child, orders[j]))
        return True

    def outcome(self) -> PlanningResult:
        """The run's result: the cheapest plan found (EXACT, assembled by :meth:`_Run.finish`),
        else the closest approach, TIMEOUT or APPROXIMATE (the open list ran empty)."""
        run_ = self.run
        stats: dict[str, Any] = {"open": len(self.open), "closed": len(self.closed)}
        if self.best is not None:
            return run_.finish(self.best[1], self.best[2], stats)
        partial = self.chain(self.best_partial[1])
        if self.timed_out:
            return run_.result(
                PlanningStatus.TIMEOUT,
                f"{describe_budget(run_.budget)} ran out after {run_.expansions} "
                "expansions without reaching the goal; the plan ends at the explored state "
                "closest to it",
                partial,
                stats,
            )
        return run_.result(
            PlanningStatus.APPROXIMATE,
            f"the search ran out of states to expand after {run_.expansions} expansions; the "
            "plan ends at the explored state closest to the goal",
            partial,
            stats,
        )


def _carry_end(robot: Any, T: FloatArray, segs: Sequence[Segment]) -> tuple[float, float, float]:
    """Robot pose after carry segments (hands still), in scalar arithmetic: the same exact
    motion as :func:`~mobipulator.kinematics.step` (SE(2) exponential of the feet's twist),
    without numpy's per-call overhead on single poses."""
    a, b, c = robot.a, robot.b, robot.c
    x, y, th = (float(v) for v in T)
    for sg in segs:
        w3, w4 = float(sg.wheel_speeds[2]), float(sg.wheel_speeds[3])
        t = sg.duration
        u, om = 0.5 * c * (w3 + w4) * t, c / (2 * b) * (w4 - w3) * t
        v = a * om
        if abs(om) < 1e-6:
            p, q = 1.0 - om * om / 6.0, om / 2.0 - om**3 / 24.0
        else:
            h = math.sin(0.5 * om)
            p, q = math.sin(om) / om, 2.0 * h * h / om
        dx, dy = p * u - q * v, q * u + p * v
        cs, sn = math.cos(th), math.sin(th)
        x, y, th = x + cs * dx - sn * dy, y + sn * dx + cs * dy, th + om
    return x, y, th


def _is_hand_slide(seg: Segment, feet_too: bool = False) -> bool:
    """True for a hand slide ``(w, w, 0, 0)``, or with ``feet_too`` a null-space slide
    ``(w, w, w, w)``."""
    w = seg.wheel_speeds
    if w[0] == 0.0 or w[0] != w[1]:
        return False
    return bool(w[2] == w[3] == (w[0] if feet_too else 0.0))


def _as_null_slide(seg: Segment) -> Segment:
    """The hand slide run with the feet too: same shape change, the sheet stays still."""
    w = float(seg.wheel_speeds[0])
    return Segment(np.full(4, w), seg.duration, seg.label.replace("hand slide", "null slide"))


def _same_shape(a: FloatArray, b: FloatArray) -> bool:
    """Two shapes equal to rounding."""
    d = se2.relative(a, b)
    return (
        abs(float(d[0])) < 1e-9
        and abs(float(d[1])) < 1e-9
        and abs(float(se2.wrap_angle(d[2]))) < 1e-9
    )


# Per-process memos of what every roadmap of one regrasp graph recomputes (the graph and its
# links are cached objects, so their ids are stable while the memo keeps them alive).
_MEMO_LIMIT = 50_000
_COSTS: dict[tuple[int, Any, CostWeights], tuple[float, tuple[Segment, ...]]] = {}
_VARIANTS: dict[tuple[int, Any], tuple[tuple[tuple[Segment, ...], float] | None, object]] = {}
_SLIDES: dict[tuple[Any, float, float], tuple[Segment, ...]] = {}


def _memo_cost(robot: Any, segs: tuple[Segment, ...], weights: CostWeights) -> float:
    key = (id(segs), robot, weights)
    hit = _COSTS.get(key)
    if hit is not None and hit[1] is segs:
        return hit[0]
    c = cost_of(robot, segs, weights)
    if len(_COSTS) > _MEMO_LIMIT:
        _COSTS.clear()
    _COSTS[key] = (c, segs)
    return c


def _null_variant(
    robot: Any, segs: tuple[Segment, ...]
) -> tuple[tuple[Segment, ...], float] | None:
    """``segs`` with every hand slide run as a null-space slide and how far the robot then
    moves along its axis; None when ``segs`` has no hand slide."""
    key = (id(segs), robot)
    hit = _VARIANTS.get(key)
    if hit is not None and hit[1] is segs:
        return hit[0]
    out = None
    if any(_is_hand_slide(sg) for sg in segs):
        moved = tuple(_as_null_slide(sg) if _is_hand_slide(sg) else sg for sg in segs)
        advance = sum(
            robot.c * float(sg.wheel_speeds[0]) * sg.duration
            for sg in moved
            if _is_hand_slide(sg, feet_too=True)
        )
        out = (moved, advance)
    if len(_VARIANTS) > _MEMO_LIMIT:
        _VARIANTS.clear()
    _VARIANTS[key] = (out, segs)
    return out


def _memo_slide(robot: Any, step: float, wheel: float) -> tuple[Segment, ...]:
    key = (robot, round(step, 12), wheel)
    hit = _SLIDES.get(key)
    if hit is None:
        hit = (null_slide(robot, step, wheel, "reposition: null slide"),)
        if len(_SLIDES) > _MEMO_LIMIT:
            _SLIDES.clear()
        _SLIDES[key] = hit
    return hit
