"""The closed loop's options, grouped by the part of the loop that reads them (SI units).

:class:`ExecutorOptions` holds the loop's clock (``control_step_s``, ``settle_s``) and one
group per role (docs/layout.md, "The closed loop's roles"):

======================  =========================  ============================================
attribute               group                      read by
======================  =========================  ============================================
``budget``              :class:`BudgetOptions`     the replanner (plan budgets), the loop
                                                   (world-time limit)
``replanner``           :class:`ReplanOptions`     :class:`~.replanning.Replanner`
``tracker``             :class:`TrackingOptions`   :class:`~.tracker.Tracker`, standing still
``safety``              :class:`SafetyOptions`     :class:`~.drive.SafetyFilter`, the camera watch
``estimation``          :class:`EstimationOptions` :class:`~.drive.Drive` (estimator, servo fit,
                                                   frame gate)
``corrector``           :class:`CorrectionOptions` :class:`~.correction.Corrector`
``finish``              :class:`FinishOptions`     :class:`~.arrival.ArrivalJudge`
======================  =========================  ============================================

Every option keeps its flat name too: ``ExecutorOptions(max_replans=3)``,
``dataclasses.replace(options, warm_start=True)`` and ``options.max_replans`` work as before
(each flat name belongs to exactly one group; ``tracking`` is ``tracker.gains``). Each group
checks its own numbers with :func:`mobipulator.errors.check_numbers`, naming the flat option.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from mobipulator.control.estimator import EstimatorOptions
from mobipulator.control.gating import GateOptions
from mobipulator.control.identification import IdentificationOptions
from mobipulator.control.tracking import TrackingGains
from mobipulator.errors import InvalidValueError, check_counts, check_numbers, is_finite_number
from mobipulator.planning.registry import PLANNERS

#: Accepted control step [s]: a 1 kHz loop at most, one step a second at least.
CONTROL_STEP_RANGE_S = (1e-3, 1.0)
#: Longest planning budget [s] of a first plan or a replan.
MAX_BUDGET_S = 3600.0
#: Longest world time [s] of one run (``max_time_s``): with the shortest control step, 3.6
#: million steps.
MAX_WORLD_TIME_S = 3600.0

#: Carry arcs of 0.25 m radius at the rear axle instead of the planner's 0.10 m: in the friction
#: model a carry that turns tighter than about 0.2 m skids its feet (the robot turns at a third
#: of the commanded rate at 0.1 m), and no feedback recovers a turn the wheels cannot make.
DEFAULT_PLANNER_OPTIONS: dict[str, Any] = {"turning_radius": 0.25}

#: How the corrective phase moves: by the hands alone (the feet stand still), falling back on
#: the four-wheel inverse kinematics when no hand-only sequence is safe; or always four wheels.
CORRECTION_MOVES = ("hands", "four-wheel")

#: What bounds the executor's plans (BudgetOptions.budget_kind).
BUDGET_KINDS = ("work", "time")

#: How the estimator predicts slip (EstimationOptions.predict_slip).
SLIP_MODELS = ("auto", "friction", "none")

_SI = " (SI units)"


@dataclass(frozen=True)
class BudgetOptions:
    """How long the loop may plan and run.

    Attributes:
        plan_budget_s, replan_budget_s: [s] budget of the first plan and of a replan: with
            ``budget_kind`` "work" (default) planned as that many seconds' worth of work units
            (``budget_s / SECONDS_PER_UNIT``, :mod:`mobipulator.planning.budget`), so a seeded
            run gives the same plans, hence the same result, at any load; with "time" as
            wall-clock seconds.
        budget_kind: "work" or "time", see above.
        wall_cap_s: [s] with work budgets, the wall-clock safety cap of each plan (at least
            its budget).
        max_time_s: [s] world-time limit; None: 5 times the first plan plus 30 s.
    """

    plan_budget_s: float = 10.0
    replan_budget_s: float = 3.0
    budget_kind: str = "work"
    wall_cap_s: float = 120.0
    max_time_s: float | None = None

    def __post_init__(self) -> None:
        if self.budget_kind not in BUDGET_KINDS:
            raise InvalidValueError("budget_kind", self.budget_kind, " or ".join(BUDGET_KINDS))
        check_numbers(
            self, ("plan_budget_s", "replan_budget_s", "wall_cap_s"), positive=True, note=_SI
        )
        for name in ("plan_budget_s", "replan_budget_s"):
            if getattr(self, name) > MAX_BUDGET_S:
                raise InvalidValueError(
                    name, getattr(self, name), f"a finite number > 0 and <= {MAX_BUDGET_S:g} s"
                )
        mt = self.max_time_s
        if mt is not None and (not is_finite_number(mt) or not 0 < mt <= MAX_WORLD_TIME_S):
            raise InvalidValueError(
                "max_time_s", mt, f"None or a number of seconds > 0 and <= {MAX_WORLD_TIME_S:g}"
            )


@dataclass(frozen=True)
class ReplanOptions:
    """How the loop plans and plans again (:class:`~mobipulator.control.replanning.Replanner`).

    Attributes:
        planner_name: the registered planner (:data:`~mobipulator.planning.base.PLANNERS`)
            the first plan and the cold replans use.
        planner: options of the planner (the search planner's ``SearchOptions`` fields); by
            default carry arcs of 0.25 m radius (:data:`DEFAULT_PLANNER_OPTIONS`).
        speed_fraction: the plans run the wheels at this fraction of ``max_wheel_speed``,
            leaving the feedback room to catch up.
        plan_margin_m: [m] added to the scenario's margins for planning closed loop, so the plan
            keeps away from the boundaries the estimate cannot resolve.
        max_replans: replans allowed before the run stops, not counting those after which
            the sheet had come ``replan_progress_m`` closer to its goal (position plus 0.1 m
            per radian) than at the plan before.
        replan_progress_m: [m] see ``max_replans``.
        max_total_replans: replans allowed in all, progress or not.
        radius_growth: after each exit from the tube the planner's turning radius is
            multiplied by this (a held turn that skids is most likely why the plan was left),
            up to ``radius_scale_max`` times the configured one; a plan that cannot be found
            with the wider arcs is made with the configured radius. 1: off.
        warm_start: a replan first tries to rejoin the plan being followed a little ahead
            (a Reeds-Shepp carry onto it, then its rest), checked in the exact simulator,
            before the planner plans from scratch (:mod:`mobipulator.planning.warm`).
        max_rejoins_in_a_row: (warm_start) after this many replans in a row that rejoined,
            the next one plans from scratch: a carry that skidded once skids again when the
            robot is brought back onto it.
        recover_start: when no plan is found because the estimated start breaks a hand, foot
            or wheel-on-desk constraint by less than 2 cm (the robot slid over a sheet the
            desk held back, a foot skidded to the desk's edge), one short straight move of the
            hands or of the feet, or a hand turn, turn and slide or small park, first puts them
            back (:meth:`~mobipulator.control.replanning.Replanner.recover`,
            :mod:`~mobipulator.control.recovery`), and the planner is asked again; at the start,
            mid-plan and before the retreat.
        retreat: a run that gives up (its replans spent, no plan found) with the estimated
            sheet farther from its goal than at the start (position plus 0.1 m per radian)
            plans once back to where the sheet started and follows that plan, so that giving
            up never leaves the sheet worse off than it was.
    """

    planner_name: str = "search"
    planner: Mapping[str, Any] = field(default_factory=lambda: dict(DEFAULT_PLANNER_OPTIONS))
    speed_fraction: float = 0.8
    plan_margin_m: float = 0.003
    max_replans: int = 8
    replan_progress_m: float = 0.02
    max_total_replans: int = 24
    radius_growth: float = 1.6
    radius_scale_max: float = 2.6
    warm_start: bool = False
    max_rejoins_in_a_row: int = 1
    recover_start: bool = True
    retreat: bool = True

    def __post_init__(self) -> None:
        PLANNERS.entry(self.planner_name)  # refuses an unknown planner, naming the choices
        check_numbers(self, ("plan_margin_m", "replan_progress_m"), note=_SI)
        f = self.speed_fraction
        if not is_finite_number(f) or not (0 < f <= 1):
            raise InvalidValueError("speed_fraction", f, "a number in (0, 1]")
        check_counts(self, ("max_replans", "max_total_replans", "max_rejoins_in_a_row"))
        for name in ("radius_growth", "radius_scale_max"):
            v = getattr(self, name)
            if not is_finite_number(v) or v < 1:
                raise InvalidValueError(name, v, "a finite number >= 1")


@dataclass(frozen=True)
class TrackingOptions:
    """How the plan is followed (:class:`~mobipulator.control.tracker.Tracker`).

    Attributes:
        tube_position_m, tube_angle_rad: how far the estimate (robot or sheet) may leave the
            plan before the executor plans again.
        gains: the feedback gains (flat name ``tracking``).
    """

    tube_position_m: float = 0.02
    tube_angle_rad: float = math.radians(10.0)
    gains: TrackingGains = field(default_factory=TrackingGains)

    def __post_init__(self) -> None:
        check_numbers(self, ("tube_position_m", "tube_angle_rad"), positive=True, note=_SI)


@dataclass(frozen=True)
class SafetyOptions:
    """The safety filter and the camera watch (:class:`~mobipulator.control.drive.Drive`).

    Attributes:
        safety_sigmas: a predicted clearance must exceed this many standard deviations of the
            estimate (or not shrink).
        uncertainty_bound_m, uncertainty_bound_rad: the run stops when the estimate's standard
            deviation passes them (the camera is lost).
        camera_timeout_s: [s] without a fused pose before "predicting only" is reported.
        first_sight_s: [s] how long the robot stands still at the start waiting for the
            camera's first poses of robot and sheet before the run stops (a camera that loses
            a quarter of its frames, late, shows neither in one settle now and then); at least
            one settle.
    """

    safety_sigmas: float = 2.0
    uncertainty_bound_m: float = 0.02
    uncertainty_bound_rad: float = math.radians(10.0)
    camera_timeout_s: float = 0.5
    first_sight_s: float = 2.0

    def __post_init__(self) -> None:
        positive = (
            "uncertainty_bound_m",
            "uncertainty_bound_rad",
            "camera_timeout_s",
            "first_sight_s",
        )
        check_numbers(self, positive, positive=True, note=_SI)
        check_numbers(self, ("safety_sigmas",), note=_SI)


@dataclass(frozen=True)
class EstimationOptions:
    """What the loop knows of the world (:class:`~mobipulator.control.drive.Drive`).

    Attributes:
        estimator: the estimator's options.
        predict_slip: "friction": the estimator predicts with the slip of the nominal friction
            model (:meth:`~mobipulator.control.slip.SlipPredictor.twist_offsets`: a held turn
            that skids turns less) and takes the spread between friction worlds as process
            noise, so the camera is not gated out while the feet skid; "none": the ideal
            kinematics; "auto" (default): "friction" when the world says it is the friction
            model (its ``model`` attribute, as the simulators have) or the scenario's
            [physics] table does, else "none".
        identify_servos: fit the servos' lag and dead band online from the camera
            (:mod:`~mobipulator.control.identification`) and predict and command through them.
        identification: the fit's options.
        gate_frames: hold back a pose that jumps for one frame and drop it when the next
            frame says it was an outlier; report a run of them as a camera fault
            (:mod:`~mobipulator.control.gating`).
        gate: the frame gate's options.
    """

    estimator: EstimatorOptions = field(default_factory=EstimatorOptions)
    predict_slip: str = "auto"
    identify_servos: bool = True
    identification: IdentificationOptions = field(default_factory=IdentificationOptions)
    gate_frames: bool = True
    gate: GateOptions = field(default_factory=GateOptions)

    def __post_init__(self) -> None:
        if self.predict_slip not in SLIP_MODELS:
            raise InvalidValueError("predict_slip", self.predict_slip, " or ".join(SLIP_MODELS))


@dataclass(frozen=True)
class CorrectionOptions:
    """The corrective moves at the end (:class:`~mobipulator.control.correction.Corrector`).

    Attributes:
        max_corrections: corrective moves allowed.
        correction_radius_m, correction_angle_rad: an error beyond these is planned for.
        correction_speed: [rad/s] peak wheel speed of a corrective move.
        min_move_s: [s] shortest corrective move.
        correction_moves: "hands" (moves by the hands alone, feet still, with a parallel park
            of the sheet for a sideways error, followed with the tracking feedback; falls back
            on four wheels when no hand sequence is safe and reliable) or "four-wheel" (the
            inverse kinematics only).
        slip_check: run each hand sequence through the nominal friction model first
            (:class:`~mobipulator.control.slip.SlipPredictor`) and drop one that slips.
        slip_tolerance: a hand sequence slips when a friction world ends its sheet further
            than this share of the finish tolerance from the ideal kinematics' sheet.
        hand_side_tolerance: (hands) a sideways error below this share of the finish
            tolerance takes one hand move, no parallel park.
        hand_max_slide_m: [m] (hands) longest slide of a parallel park.
        hand_max_turn_rad: [rad] (hands) steepest turn of a parallel park; a sideways error
            that needs more takes a partial park (the next move does the rest).
        correction_room_m: [m] (hands) room the hands and feet keep from the sheet's edge; the
            fallback four-wheel move then takes the smallest null-space slide that leaves it.
        skid_std_fraction: after a four-wheel corrective move the estimate's poses get a
            standard deviation of this fraction of the error the move removes (at most a
            quarter of the uncertainty bounds): the feet may have skidded, so the next frames,
            not the prediction, say where the sheet is. 0: trust the prediction.
        correction_gain_max: a four-wheel corrective move asks for ``1 / share`` times the
            error, ``share`` the part of the last one the sheet made, at most this (>= 1;
            1: no gain).
        still_waits: after each settle of the corrective phase, stand still up to this many
            times ``still_wait_s`` more while the estimated sheet still moves (a sheet that
            lagged the hands catches up after they stop, and the camera shows it late): by
            more than ``still_share`` of the finish tolerance (at least 0.3 mm) in position
            or ``still_share`` of it in angle over one wait, or the noise of one frame when
            that is more (what the camera's noise alone moves it by is less). 0: off.
        still_wait_s, still_share: see ``still_waits``.
    """

    max_corrections: int = 10
    correction_radius_m: float = 0.05
    correction_angle_rad: float = math.radians(20.0)
    correction_speed: float = 1.5
    min_move_s: float = 0.2
    correction_moves: str = "hands"
    slip_check: bool = True
    slip_tolerance: float = 0.3
    hand_side_tolerance: float = 0.3
    hand_max_slide_m: float = 0.05
    hand_max_turn_rad: float = 0.3
    correction_room_m: float = 0.01
    skid_std_fraction: float = 1.0
    correction_gain_max: float = 3.0
    still_waits: int = 4
    still_wait_s: float = 0.2
    still_share: float = 0.3

    def __post_init__(self) -> None:
        positive = (
            "still_wait_s",
            "still_share",
            "correction_radius_m",
            "correction_angle_rad",
            "correction_speed",
            "min_move_s",
            "hand_side_tolerance",
            "hand_max_slide_m",
            "hand_max_turn_rad",
            "correction_room_m",
            "slip_tolerance",
        )
        check_numbers(self, positive, positive=True, note=_SI)
        check_numbers(self, ("skid_std_fraction",), note=_SI)
        check_counts(self, ("max_corrections", "still_waits"))
        g = self.correction_gain_max
        if not is_finite_number(g) or g < 1:
            raise InvalidValueError("correction_gain_max", g, "a finite number >= 1")
        if self.correction_moves not in CORRECTION_MOVES:
            raise InvalidValueError(
                "correction_moves", self.correction_moves, " or ".join(CORRECTION_MOVES)
            )


@dataclass(frozen=True)
class FinishOptions:
    """When the run may say the sheet arrived (:class:`~mobipulator.control.arrival.ArrivalJudge`).

    Attributes:
        finish_tolerance: (position [m], angle [rad]) the corrective phase aims for; the
            scenario's tolerance when that is tighter.
        honest_finish: claim arrival only when the estimated sheet AND the median of the
            sheet poses the camera took since the robot stood still are within the
            scenario's tolerance by ``finish_sigmas`` standard deviations of the estimate (the
            poses' capture times cover the camera's latency), from at least
            ``finish_frames`` such poses; otherwise stand still for more frames, up to
            ``finish_waits`` times, and end saying that arrival is not confirmed.
        finish_sigmas, finish_frames, finish_waits: see ``honest_finish``.
    """

    finish_tolerance: tuple[float, float] = (0.001, math.radians(0.5))
    honest_finish: bool = True
    finish_sigmas: float = 3.0
    finish_frames: int = 3
    finish_waits: int = 3

    def __post_init__(self) -> None:
        check_numbers(self, ("finish_sigmas",), note=_SI)
        check_counts(self, ("finish_frames", "finish_waits"))
        ft = self.finish_tolerance
        if len(ft) != 2 or not all(is_finite_number(v) and v > 0 for v in ft):
            raise InvalidValueError("finish_tolerance", ft, "(position_m, angle_rad) > 0")


#: ExecutorOptions' group attributes and their classes.
GROUPS: dict[str, type] = {
    "budget": BudgetOptions,
    "replanner": ReplanOptions,
    "tracker": TrackingOptions,
    "safety": SafetyOptions,
    "estimation": EstimationOptions,
    "corrector": CorrectionOptions,
    "finish": FinishOptions,
}

#: Flat option name -> (group attribute, field of the group).
FLAT_NAMES: dict[str, tuple[str, str]] = {
    ("tracking" if (g, f.name) == ("tracker", "gains") else f.name): (g, f.name)
    for g, cls in GROUPS.items()
    for f in fields(cls)
}


@dataclass(frozen=True, init=False)
class ExecutorOptions:
    """Options of :func:`~mobipulator.control.executor.run_closed_loop` and
    :func:`~mobipulator.control.executor.run_open_loop` (SI units).

    Attributes:
        control_step_s: [s] one control step.
        settle_s: [s] standing still before the estimate is judged (start, after each move).
        budget, replanner, tracker, safety, estimation, corrector, finish: the groups of the
            module docstring. Any of their options may also be given (and read) by its flat
            name: ``ExecutorOptions(max_replans=3)`` is
            ``ExecutorOptions(replanner=ReplanOptions(max_replans=3))``.
    """

    control_step_s: float
    settle_s: float
    budget: BudgetOptions
    replanner: ReplanOptions
    tracker: TrackingOptions
    safety: SafetyOptions
    estimation: EstimationOptions
    corrector: CorrectionOptions
    finish: FinishOptions

    def __init__(
        self,
        *,
        control_step_s: float = 0.02,
        settle_s: float = 0.4,
        budget: BudgetOptions | None = None,
        replanner: ReplanOptions | None = None,
        tracker: TrackingOptions | None = None,
        safety: SafetyOptions | None = None,
        estimation: EstimationOptions | None = None,
        corrector: CorrectionOptions | None = None,
        finish: FinishOptions | None = None,
        **flat: Any,
    ) -> None:
        given = {
            "budget": budget,
            "replanner": replanner,
            "tracker": tracker,
            "safety": safety,
            "estimation": estimation,
            "corrector": corrector,
            "finish": finish,
        }
        changes: dict[str, dict[str, Any]] = {g: {} for g in GROUPS}
        for name, value in flat.items():
            where = FLAT_NAMES.get(name)
            if where is None:
                raise TypeError(f"ExecutorOptions() got an unexpected keyword argument {name!r}")
            changes[where[0]][where[1]] = value
        object.__setattr__(self, "control_step_s", control_step_s)
        object.__setattr__(self, "settle_s", settle_s)
        for g, cls in GROUPS.items():
            group = given[g]
            if group is None:
                group = cls(**changes[g])
            elif not isinstance(group, cls):
                raise InvalidValueError(g, group, f"a {cls.__name__}")
            elif changes[g]:
                group = replace(group, **changes[g])
            object.__setattr__(self, g, group)
        self._check()

    def _check(self) -> None:
        check_numbers(self, ("control_step_s",), positive=True, note=_SI)
        check_numbers(self, ("settle_s",), note=_SI)
        # The work a run implies: world time / control step steps, each one a tracker update
        # and an estimator step; a 1e-9 s step would never reach the end of a 10 s plan.
        lo, hi = CONTROL_STEP_RANGE_S
        if not lo <= self.control_step_s <= hi:
            raise InvalidValueError(
                "control_step_s", self.control_step_s, f"a step in [{lo:g}, {hi:g}] s"
            )

    def __getattr__(self, name: str) -> Any:
        """An option by its flat name (``options.max_replans``)."""
        where = FLAT_NAMES.get(name)
        if where is None:
            raise AttributeError(f"'ExecutorOptions' object has no attribute {name!r}")
        return getattr(object.__getattribute__(self, where[0]), where[1])
