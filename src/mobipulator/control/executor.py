"""The executor: run a task on any Physics, open loop or closed through a Sensor.

One loop serves every world. It runs on the world's clock (``physics.time``): a simulator
advances in simulated time and nothing sleeps; the robot link advances in wall time. Each control
step of ``control_step_s`` it

1. computes the command: the plan's wheel speeds corrected by the feedback law of
   :mod:`~mobipulator.control.tracking` from the estimate (closed loop), or the plan's speeds
   alone (open loop);
2. refuses a command the constraints forbid at the estimate plus its uncertainty: every
   clearance predicted after the step must exceed ``safety_sigmas`` standard deviations of the
   estimate, or at least not shrink (a plan may graze a boundary; it must not go deeper into the
   band the estimate cannot resolve);
3. steps the Physics, predicts the estimate, polls the Sensor and fuses what arrived
   (:class:`~mobipulator.control.estimator.PoseEstimator` compensates the latency);
4. watches the camera: no pose fused for ``camera_timeout_s`` is reported (predicting only) and
   the run stops once the estimate's uncertainty passes ``uncertainty_bound_m`` /
   ``uncertainty_bound_rad``; a world time past ``max_time_s`` stops it too.

Closed loop, the task is: settle (the estimate takes the first frames), plan from the estimate
with the search planner, track the plan; when the estimate leaves the tube around the plan
(``tube_position_m``, ``tube_angle_rad``, robot or sheet) or a command is refused, stop and plan
again from the estimate under ``replan_budget_s``. At the end of the plan, the fine corrective
phase: stand still for ``settle_s``, compare the estimated sheet with its goal; within the finish
tolerance (the scenario's, tightened to ``finish_tolerance``) the run is done; otherwise one
small move from the inverse kinematics (KINEMATICS.md §8: the least-norm four-wheel solution for
the remaining sheet error, plus the null-space slide that keeps the hands and feet furthest from
their limits), then settle and judge again, at most ``max_corrections`` times. An error beyond
``correction_radius_m`` / ``correction_angle_rad`` is planned for instead.

The planner runs while the robot stands still; its wall-clock time is reported apart from the
world time. The result's status is judged on the TRUE final state of the world
(:class:`~mobipulator.control.result.RunStatus`).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.control.estimator import (
    N_WITH_SERVO,
    ROBOT,
    SHEET,
    EstimatorOptions,
    FusionOutcome,
    PoseEstimator,
    predict_mean,
)
from mobipulator.control.gating import FrameGate, GateOptions
from mobipulator.control.identification import (
    IdentificationOptions,
    ServoDynamics,
    ServoIdentifier,
)
from mobipulator.control.observer import RunObserver
from mobipulator.control.result import (
    MEASUREMENT_FATES,
    EventKind,
    RunEvent,
    RunResult,
    RunStatus,
    RunTrace,
    sheet_goal_error,
)
from mobipulator.control.sensor import Measurement, Sensor
from mobipulator.control.slip import SlipPredictor
from mobipulator.control.tracking import (
    PlanReference,
    TrackingGains,
    limit_speeds,
    tracking_wheel_speeds,
)
from mobipulator.errors import (
    InvalidValueError,
    PlanFormatError,
    check_counts,
    check_numbers,
    is_finite_number,
)
from mobipulator.kinematics import (
    NULL_SPACE,
    r_RP_of,
    sheet_twist_request,
    wheel_speeds_for_sheet_velocity,
)
from mobipulator.physics import Physics, physics_model
from mobipulator.planning.base import PLANNERS, PlanningStatus, make_planner
from mobipulator.planning.budget import SECONDS_PER_UNIT
from mobipulator.planning.search import SearchOptions
from mobipulator.planning.warm import PreviousPlan, warm_replan
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: Accepted control step [s]: a 1 kHz loop at most, one step a second at least.
CONTROL_STEP_RANGE_S = (1e-3, 1.0)
#: Longest planning budget [s] of a first plan or a replan.
MAX_BUDGET_S = 3600.0
#: Longest world time [s] of one run (``max_time_s``): with the shortest control step, 3.6
#: million steps.
MAX_WORLD_TIME_S = 3600.0


@dataclass(frozen=True)
class ExecutorOptions:
    """Options of :func:`run_closed_loop` and :func:`run_open_loop` (SI units).

    Attributes:
        control_step_s: [s] one control step.
        plan_budget_s, replan_budget_s: [s] budget of the first plan and of a replan: with
            ``budget_kind`` "work" (default) planned as that many seconds' worth of work units
            (``budget_s / SECONDS_PER_UNIT``, :mod:`mobipulator.planning.budget`), so a seeded
            run gives the same plans, hence the same result, at any load; with "time" as
            wall-clock seconds.
        budget_kind: "work" or "time", see above.
        wall_cap_s: [s] with work budgets, the wall-clock safety cap of each plan (at least
            its budget).
        planner_name: the registered planner (:data:`~mobipulator.planning.base.PLANNERS`)
            the first plan and the cold replans use.
        max_replans: replans allowed before the run stops, not counting those after which
            the sheet had come ``replan_progress_m`` closer to its goal (position plus 0.1 m
            per radian) than at the plan before.
        replan_progress_m: [m] see ``max_replans``.
        max_total_replans: replans allowed in all, progress or not.
        radius_growth: after each exit from the tube the planner's turning radius is
            multiplied by this (a held turn that skids is most likely why the plan was left),
            up to ``radius_scale_max`` times the configured one; a plan that cannot be found
            with the wider arcs is made with the configured radius. 1: off.
        speed_fraction: the plans run the wheels at this fraction of ``max_wheel_speed``,
            leaving the feedback room to catch up.
        plan_margin_m: [m] added to the scenario's margins for planning closed loop, so the plan
            keeps away from the boundaries the estimate cannot resolve.
        tube_position_m, tube_angle_rad: how far the estimate (robot or sheet) may leave the
            plan before the executor plans again.
        safety_sigmas: a predicted clearance must exceed this many standard deviations of the
            estimate (or not shrink).
        uncertainty_bound_m, uncertainty_bound_rad: the run stops when the estimate's standard
            deviation passes them (the camera is lost).
        camera_timeout_s: [s] without a fused pose before "predicting only" is reported.
        settle_s: [s] standing still before the estimate is judged (start, after each move).
        finish_tolerance: (position [m], angle [rad]) the corrective phase aims for; the
            scenario's tolerance when that is tighter.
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
        predict_slip: "friction": the estimator predicts with the slip of the nominal friction
            model (:meth:`~mobipulator.control.slip.SlipPredictor.twist_offsets`: a held turn
            that skids turns less) and takes the spread between friction worlds as process
            noise, so the camera is not gated out while the feet skid; "none": the ideal
            kinematics; "auto" (default): "friction" when the world says it is the friction
            model (its ``model`` attribute, as the simulators have) or the scenario's
            [physics] table does, else "none".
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
        warm_start: a replan first tries to rejoin the plan being followed a little ahead
            (a Reeds-Shepp carry onto it, then its rest), checked in the exact simulator,
            before the search planner plans from scratch (:mod:`mobipulator.planning.warm`).
        max_rejoins_in_a_row: (warm_start) after this many replans in a row that rejoined,
            the next one plans from scratch: a carry that skidded once skids again when the
            robot is brought back onto it.
        max_time_s: [s] world-time limit; None: 5 times the first plan plus 30 s.
        identify_servos: fit the servos' lag and dead band online from the camera
            (:mod:`~mobipulator.control.identification`) and predict and command through them.
        identification: the fit's options.
        gate_frames: hold back a pose that jumps for one frame and drop it when the next
            frame says it was an outlier; report a run of them as a camera fault
            (:mod:`~mobipulator.control.gating`).
        gate: the frame gate's options.
        honest_finish: claim arrival only when the estimated sheet AND the median of the
            sheet poses the camera took since the robot stood still are within the
            scenario's tolerance by ``finish_sigmas`` standard deviations of the estimate (the
            poses' capture times cover the camera's latency), from at least
            ``finish_frames`` such poses; otherwise stand still for more frames, up to
            ``finish_waits`` times, and end saying that arrival is not confirmed.
        finish_sigmas, finish_frames, finish_waits: see ``honest_finish``.
        recover_start: when no plan is found because the estimated start breaks a hand, foot
            or wheel-on-desk constraint by less than 2 cm (the robot slid over a sheet the
            desk held back, a foot skidded to the desk's edge), one short straight move of the
            hands or of the feet first puts them back (:meth:`_ClosedLoop.recover`), and the
            planner is asked again.
        retreat: a run that gives up (its replans spent, no plan found) with the estimated
            sheet farther from its goal than at the start (position plus 0.1 m per radian)
            plans once back to where the sheet started and follows that plan, so that giving
            up never leaves the sheet worse off than it was.
        tracking: the feedback gains.
        estimator: the estimator's options.
        planner: options of the planner (the search planner's ``SearchOptions`` fields); by
            default carry arcs of 0.25 m radius (:data:`DEFAULT_PLANNER_OPTIONS`).
    """

    control_step_s: float = 0.02
    plan_budget_s: float = 10.0
    replan_budget_s: float = 3.0
    max_replans: int = 8
    replan_progress_m: float = 0.02
    max_total_replans: int = 24
    radius_growth: float = 1.6
    radius_scale_max: float = 2.6
    speed_fraction: float = 0.8
    plan_margin_m: float = 0.003
    tube_position_m: float = 0.02
    tube_angle_rad: float = math.radians(10.0)
    safety_sigmas: float = 2.0
    uncertainty_bound_m: float = 0.02
    uncertainty_bound_rad: float = math.radians(10.0)
    camera_timeout_s: float = 0.5
    settle_s: float = 0.4
    finish_tolerance: tuple[float, float] = (0.001, math.radians(0.5))
    max_corrections: int = 10
    correction_radius_m: float = 0.05
    correction_angle_rad: float = math.radians(20.0)
    correction_speed: float = 1.5
    min_move_s: float = 0.2
    correction_moves: str = "hands"
    slip_check: bool = True
    predict_slip: str = "auto"
    slip_tolerance: float = 0.3
    hand_side_tolerance: float = 0.3
    hand_max_slide_m: float = 0.05
    hand_max_turn_rad: float = 0.3
    correction_room_m: float = 0.01
    skid_std_fraction: float = 1.0
    correction_gain_max: float = 3.0
    warm_start: bool = False
    max_rejoins_in_a_row: int = 1
    max_time_s: float | None = None
    identify_servos: bool = True
    identification: IdentificationOptions = field(default_factory=IdentificationOptions)
    gate_frames: bool = True
    gate: GateOptions = field(default_factory=GateOptions)
    honest_finish: bool = True
    finish_sigmas: float = 3.0
    finish_frames: int = 3
    finish_waits: int = 3
    retreat: bool = True
    recover_start: bool = True
    tracking: TrackingGains = field(default_factory=TrackingGains)
    estimator: EstimatorOptions = field(default_factory=EstimatorOptions)
    planner: Mapping[str, Any] = field(default_factory=lambda: dict(DEFAULT_PLANNER_OPTIONS))
    budget_kind: str = "work"
    wall_cap_s: float = 120.0
    planner_name: str = "search"

    def __post_init__(self) -> None:
        if self.budget_kind not in BUDGET_KINDS:
            raise InvalidValueError("budget_kind", self.budget_kind, " or ".join(BUDGET_KINDS))
        PLANNERS.entry(self.planner_name)  # refuses an unknown planner, naming the choices
        positive = (
            "control_step_s",
            "plan_budget_s",
            "replan_budget_s",
            "wall_cap_s",
            "tube_position_m",
            "tube_angle_rad",
            "uncertainty_bound_m",
            "uncertainty_bound_rad",
            "camera_timeout_s",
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
        check_numbers(self, positive, positive=True, note=" (SI units)")
        check_numbers(
            self,
            (
                "plan_margin_m",
                "safety_sigmas",
                "settle_s",
                "skid_std_fraction",
                "replan_progress_m",
                "finish_sigmas",
            ),
            note=" (SI units)",
        )
        # The work a run implies: world time / control step steps, each one a tracker update
        # and an estimator step; a 1e-9 s step would never reach the end of a 10 s plan.
        lo, hi = CONTROL_STEP_RANGE_S
        if not lo <= self.control_step_s <= hi:
            raise InvalidValueError(
                "control_step_s", self.control_step_s, f"a step in [{lo:g}, {hi:g}] s"
            )
        for name in ("plan_budget_s", "replan_budget_s"):
            if getattr(self, name) > MAX_BUDGET_S:
                raise InvalidValueError(
                    name, getattr(self, name), f"a finite number > 0 and <= {MAX_BUDGET_S:g} s"
                )
        f = self.speed_fraction
        if not is_finite_number(f) or not (0 < f <= 1):
            raise InvalidValueError("speed_fraction", f, "a number in (0, 1]")
        counts = (
            "max_replans",
            "max_corrections",
            "max_total_replans",
            "max_rejoins_in_a_row",
            "finish_frames",
            "finish_waits",
        )
        check_counts(self, counts)
        ft = self.finish_tolerance
        if len(ft) != 2 or not all(is_finite_number(v) and v > 0 for v in ft):
            raise InvalidValueError("finish_tolerance", ft, "(position_m, angle_rad) > 0")
        for name in ("radius_growth", "radius_scale_max"):
            v = getattr(self, name)
            if not is_finite_number(v) or v < 1:
                raise InvalidValueError(name, v, "a finite number >= 1")
        g = self.correction_gain_max
        if not is_finite_number(g) or g < 1:
            raise InvalidValueError("correction_gain_max", g, "a finite number >= 1")
        if self.predict_slip not in SLIP_MODELS:
            raise InvalidValueError("predict_slip", self.predict_slip, " or ".join(SLIP_MODELS))
        if self.correction_moves not in CORRECTION_MOVES:
            raise InvalidValueError(
                "correction_moves", self.correction_moves, " or ".join(CORRECTION_MOVES)
            )
        mt = self.max_time_s
        if mt is not None and (not is_finite_number(mt) or not 0 < mt <= MAX_WORLD_TIME_S):
            raise InvalidValueError(
                "max_time_s", mt, f"None or a number of seconds > 0 and <= {MAX_WORLD_TIME_S:g}"
            )


#: Carry arcs of 0.25 m radius at the rear axle instead of the planner's 0.10 m: in the friction
#: model a carry that turns tighter than about 0.2 m skids its feet (the robot turns at a third
#: of the commanded rate at 0.1 m), and no feedback recovers a turn the wheels cannot make.
DEFAULT_PLANNER_OPTIONS: dict[str, Any] = {"turning_radius": 0.25}


#: How the corrective phase moves: by the hands alone (the feet stand still), falling back on
#: the four-wheel inverse kinematics when no hand-only sequence is safe; or always four wheels.
CORRECTION_MOVES = ("hands", "four-wheel")

#: What bounds the executor's plans (ExecutorOptions.budget_kind).
BUDGET_KINDS = ("work", "time")

#: How the estimator predicts slip (ExecutorOptions.predict_slip).
SLIP_MODELS = ("auto", "friction", "none")

_BLOCKED = "the next step would break"
_LEFT_TUBE = "left the tube around the plan"
_BROKEN_START = "the start breaks a constraint"
_TIMEOUT = PlanningStatus.TIMEOUT.value


def _timed_out(reason: str) -> bool:
    """Whether :func:`_plan`'s reason is a timeout's (a partial plan), warm-started or not."""
    head = reason.split(": ", 1)[0]  # "timeout" or "<warm start>, timeout"
    return head == _TIMEOUT or head.endswith(f", {_TIMEOUT}")


_FATE = {name: i for i, name in enumerate(MEASUREMENT_FATES)}


class RunStopped(Exception):
    """The run must stop now; the message is the reason.

    The executor raises it itself (camera lost, no plan, time limit); a Physics or a Sensor may
    raise it too (the robot link when the board resets or the link fails, a camera that is
    gone): the run then ends like any other safe stop, with a FAILED result that names it.
    """


_Stop = RunStopped


class _Recorder:
    """The trace and events of a run, told to ``observer`` as they are recorded."""

    def __init__(self, observer: RunObserver | None = None) -> None:
        self.observer = observer
        self.times: list[float] = []
        self.true_robot: list[FloatArray] = []
        self.true_sheet: list[FloatArray] = []
        self.est_robot: list[FloatArray] = []
        self.est_sheet: list[FloatArray] = []
        self.cov_robot: list[FloatArray] = []
        self.cov_sheet: list[FloatArray] = []
        self.commands: list[FloatArray] = []
        self.measurements: list[list[float]] = []
        self.fates: list[tuple[int, int]] = []
        self.events: list[RunEvent] = []
        self.plans: list[tuple[float, Plan]] = []
        self.plan_starts: list[State] = []

    def sample(
        self, t: float, true: State, est_x: FloatArray, est_P: FloatArray, w: FloatArray
    ) -> None:
        self.times.append(t)
        self.true_robot.append(np.asarray(true.T_desk_robot, dtype=float))
        self.true_sheet.append(np.asarray(true.T_desk_sheet, dtype=float))
        self.est_robot.append(est_x[ROBOT].copy())
        self.est_sheet.append(est_x[SHEET].copy())
        self.cov_robot.append(est_P[0:2, 0:2].copy())
        self.cov_sheet.append(est_P[3:5, 3:5].copy())
        self.commands.append(np.asarray(w, dtype=float).copy())
        if self.observer is not None:
            self.observer.sample(t, true, est_x, est_P, w)

    def measurement(
        self, m: Measurement, out: FusionOutcome, dropped: tuple[str, ...] = ()
    ) -> None:
        """Record ``m`` as the camera gave it; ``dropped``: parts the frame gate refused."""
        nan3 = [math.nan] * 3
        r = nan3 if m.robot is None else [float(v) for v in m.robot]
        s = nan3 if m.sheet is None else [float(v) for v in m.sheet]
        self.measurements.append([m.time, *r, *s])
        gated = {name for name, _ in out.rejected} | set(dropped)

        def fate(name: str, pose: FloatArray | None) -> int:
            if pose is None:
                return _FATE["unseen"]
            if out.dropped:
                return _FATE["late"]
            if name in out.reacquired:
                return _FATE["reacquired"]
            return _FATE["gated"] if name in gated else _FATE["fused"]

        fates = (fate("robot", m.robot), fate("sheet", m.sheet))
        self.fates.append(fates)
        if self.observer is not None:
            self.observer.measurement(m, (MEASUREMENT_FATES[fates[0]], MEASUREMENT_FATES[fates[1]]))

    def event(self, t: float, kind: EventKind | str, detail: str, **data: Any) -> None:
        self.events.append(RunEvent(t, EventKind(kind), detail, data))
        if self.observer is not None:
            self.observer.event(self.events[-1])

    def plan(self, t: float, plan: Plan, start: State) -> None:
        self.plans.append((t, plan))
        self.plan_starts.append(start)
        if self.observer is not None:
            self.observer.plan(t, plan, start)

    def trace(self, sensor: object = None) -> RunTrace:
        """The samples; ``sensor``'s ``lost_frame_times`` when it has them."""

        def arr(xs: list[FloatArray], shape: tuple[int, ...]) -> FloatArray:
            return np.stack(xs) if xs else np.zeros((0, *shape))

        meas = np.array(self.measurements, dtype=float).reshape(-1, 7)
        return RunTrace(
            np.array(self.times, dtype=float),
            arr(self.true_robot, (3,)),
            arr(self.true_sheet, (3,)),
            arr(self.est_robot, (3,)),
            arr(self.est_sheet, (3,)),
            arr(self.cov_robot, (2, 2)),
            arr(self.cov_sheet, (2, 2)),
            arr(self.commands, (4,)),
            meas,
            np.array(self.fates, dtype=int).reshape(-1, 2),
            np.array(getattr(sensor, "lost_frame_times", ()), dtype=float),
        )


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
    if options.planner_name != "search":
        return dict(options.planner)
    return {"speed_fraction": options.speed_fraction, **dict(options.planner)}


def plan_budget(options: ExecutorOptions, budget_s: float) -> tuple[float, int | None]:
    """(wall-clock seconds, work units or None) of a plan with budget ``budget_s`` [s]."""
    if options.budget_kind == "time":
        return budget_s, None
    return max(options.wall_cap_s, budget_s), max(1, round(budget_s / SECONDS_PER_UNIT))


def _plan(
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
    if radius_scale != 1.0 and options.planner_name == "search":
        base = float(opts.get("turning_radius", SearchOptions.turning_radius))
        opts["turning_radius"] = base * radius_scale
    t0 = wallclock.perf_counter()
    wall, work = plan_budget(options, budget)
    name = options.planner_name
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


def _tolerance(scenario: Scenario, options: ExecutorOptions) -> tuple[float, float]:
    tp, ta = scenario.tolerance
    fp, fa = options.finish_tolerance
    return min(tp, fp), min(ta, fa)


class _ClosedLoop:
    """One closed-loop run (see the module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        physics: Physics,
        sensor: Sensor,
        options: ExecutorOptions,
        observer: RunObserver | None = None,
    ) -> None:
        self.sc = scenario
        self.robot = scenario.robot
        self.physics = physics
        self.sensor = sensor
        self.o = options
        self.dt = options.control_step_s
        start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
        mode = options.predict_slip
        if mode == "auto":
            told = (physics_model(physics), scenario.physics.model)
            mode = "friction" if "friction" in told else "none"
        self.slip = (
            SlipPredictor(self.robot, scenario.world.sheet_size, scenario.physics)
            if options.slip_check or mode == "friction"
            else None
        )
        slip = self.slip
        model = None
        if slip is not None and mode == "friction":

            def model(state: State, u: FloatArray) -> tuple[FloatArray, FloatArray]:
                return slip.twist_offsets(state.T_sheet_robot, u)

        est_options = options.estimator
        if model is not None:
            # The friction model's slip prediction already moves the sheet under the hands; a
            # learnt follow factor on top takes the feet's skid for the sheet's (fig5-parallel-
            # park seed 29 of the friction benchmark: 89 mm with it, 0.58 mm without).
            est_options = replace(est_options, estimate_sheet_follow=False)
        self.est = PoseEstimator(
            self.robot, start, est_options, time=physics.time, slip_model=model
        )
        # A camera that sees the sheet by its outline knows its heading only modulo a half
        # turn: it takes the candidate nearest the estimate.
        set_prior = getattr(sensor, "set_sheet_prior", None)
        if callable(set_prior):
            set_prior(lambda: self.est.x[SHEET].copy())
        self.rec = _Recorder(observer)
        # The servos' lag and dead band, as the run's identification says (none until then).
        self.servo = ServoDynamics()
        self.ident = ServoIdentifier(self.robot, options.identification)
        self.gate = FrameGate(options.gate) if options.gate_frames else None
        self.replans = 0
        self.counted_replans = 0
        self.radius_scale = 1.0
        self.replan_distance = math.inf  # the sheet's distance to its goal at the last plan
        self.corrections = 0
        self.planning_time = 0.0
        self.deadline = math.inf
        self.t_begin = physics.time
        self.lost_reported = False
        self.seen = {"robot": False, "sheet": False}
        self.blocked_in_a_row = 0
        self.hands_slip = False
        # The sheet poses fused whose frames were taken since the robot last stood still.
        self.still_since = math.inf
        self.still_sheet: list[FloatArray] = []
        self.arrival = "none"  # "confirmed", "unconfirmed" (RunResult.arrival)
        self.start_sheet: FloatArray | None = None  # the estimated sheet after the first settle
        self.start_distance = math.inf
        self.can_retreat = False  # the stop is the planner's (the estimate is still good)
        self.ref: PlanReference | None = None  # the plan being followed, and how far
        self.tau = 0.0
        self.rejoins_in_a_row = 0
        self.given: Plan | None = None

    # ------------------------------------------------------------------------------------
    # One control step

    def clearances(
        self, w: FloatArray, duration: float, start: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Clearances at the estimate (C,), their minimum (C,) over the states predicted from it
        under ``w`` held for ``duration`` (sampled at most every control step), and (C,) [m]
        what the estimate cannot resolve of each: ``safety_sigmas`` standard deviations, by
        linearising the clearance in the estimated poses. One batched evaluation. ``start``:
        a state predicted from the estimate to start from instead (its uncertainty is taken as
        the estimate's)."""
        x = self.est.x if start is None else start
        n = max(1, math.ceil(duration / self.dt - 1e-9))
        h = 1e-6
        xs = [x[:6] + h * e for e in np.eye(6)]
        xi = x
        wt = self.servo.target(w)  # through the identified dead band (the lag left out)
        for _ in range(n):
            xi = predict_mean(self.robot, xi, wt, duration / n)
            xs.append(xi[:6])
        X = np.vstack([x[None, :6], np.stack(xs)])
        T = X[:, 0:3]
        S = se2.compose(se2.inverse(X[:, 3:6]), T)
        M = clearance_matrix(self.sc.world, self.robot, T, S)
        now = M[0]
        finite = np.where(np.isfinite(M[:7]), M[:7], 0.0)  # no obstacles: +inf, no uncertainty
        J = ((finite[1:7] - finite[0]) / h).T  # (C, 6)
        var = np.einsum("ci,ij,cj->c", J, self.est.P[:6, :6], J)
        margin = self.o.safety_sigmas * np.sqrt(np.maximum(var, 0.0))
        return now, M[7:].min(0), margin

    def forbidden(
        self, w: FloatArray, duration: float, start: FloatArray | None = None
    ) -> str | None:
        """The constraint a command would break at the estimate plus its uncertainty, or None."""
        now, ahead, margin = self.clearances(w, duration, start)
        bad = (ahead < margin) & (ahead < now - 1e-9)
        if not bad.any():
            return None
        i = int(np.argmin(np.where(bad, ahead, np.inf)))
        return CONSTRAINTS[i].name

    def tick(self, w: FloatArray) -> None:
        if self.physics.time >= self.deadline:
            raise _Stop(f"the world-time limit of {self.deadline - self.t_begin:.1f} s was reached")
        w = np.asarray(w, dtype=float)
        self.rec.sample(self.physics.time, self.physics.state, self.est.x, self.est.P, w)
        t = self.physics.time
        self.physics.step(w, self.dt)
        self.est.predict(self.servo.advance(w, self.dt), self.dt)
        # The estimator's clock follows the world's (they may differ by rounding).
        self.est.time = self.physics.time
        if self.o.identify_servos:
            self.ident.command(t, w, self.dt)
        for m, seen, dropped in self.gated(self.sensor.poll()):
            out = self.est.fuse(m)
            self.rec.measurement(seen, out, dropped)
            if "robot" in out.accepted and m.robot is not None:
                self.ident.frame(m.time, m.robot)
            if "sheet" in out.accepted and m.sheet is not None and m.time >= self.still_since:
                self.still_sheet.append(np.asarray(m.sheet, dtype=float))
            for name in out.accepted + out.reacquired:
                self.seen[name] = True
            for name, d2 in out.rejected:
                self.rec.event(m.time, "outlier", f"{name} pose rejected by the gate", d2=d2)
            for name in out.reacquired:
                self.rec.event(m.time, "reacquired", f"{name} estimate reset to the camera's pose")
            if out.dropped:
                self.rec.event(m.time, "frame-dropped", out.dropped)
        self.watch_camera()
        if self.o.identify_servos:
            self.identify()

    def gated(
        self, frames: list[Measurement]
    ) -> list[tuple[Measurement, Measurement, tuple[str, ...]]]:
        """The frames through the frame gate (when on), its outliers and faults reported:
        (the measurement to fuse, the one the camera gave, the parts the gate dropped)."""
        if self.gate is None:
            return [(m, m, ()) for m in frames]
        ready: list[tuple[Measurement, Measurement, tuple[str, ...]]] = []
        # How fast a pose can have moved: the peak commanded wheel speed of the last second
        # (times 1.5 for the servos' errors, plus 1 cm/s of offsets and slip).
        recent = self.rec.commands[-round(1.0 / self.dt) :]
        peak = max((float(np.abs(w).max()) for w in recent), default=self.robot.max_wheel_speed)
        speed = 1.5 * peak * self.robot.c + 0.01
        rate = speed / self.robot.b
        for m in frames:
            g = self.gate.push(m, speed, rate)
            for t, part in g.outliers:
                self.rec.event(
                    t, "outlier", f"{part} pose jumped for one frame: dropped by the frame gate"
                )
            for t, part in g.faults:
                self.rec.event(
                    t,
                    "camera-fault",
                    f"the camera's {part} poses jumped {self.o.gate.fault_after} frames in a row "
                    "and disagree with each other: not used until they agree again",
                )
            for fuse, seen in zip(g.ready, g.originals, strict=True):
                dropped = tuple(
                    p
                    for p in ("robot", "sheet")
                    if getattr(fuse, p) is None and getattr(seen, p) is not None
                )
                ready.append((fuse, seen, dropped))
        return ready

    def identify(self) -> None:
        """Take the servos' newest lag and dead band from the online fit."""
        before = self.ident.result
        fit = self.ident.maybe_fit(self.physics.time)
        if fit is None or fit is before:
            return
        changed = (fit.lag_s, fit.dead_band) != (self.servo.lag_s, self.servo.dead_band)
        self.servo.lag_s, self.servo.dead_band = fit.lag_s, fit.dead_band
        if changed:
            self.rec.event(
                self.physics.time,
                "identified",
                f"servo lag {fit.lag_s * 1000:.0f} ms, dead band {fit.dead_band:.2f} rad/s",
                lag_s=fit.lag_s,
                dead_band=fit.dead_band,
                residual_rad=fit.residual,
                plain_residual_rad=fit.plain_residual,
                intervals=fit.intervals,
            )

    def invert(self, u: FloatArray) -> FloatArray:
        """The command that turns the wheels at ``u``: through the estimated gains, offsets
        and turn efficiencies, then the identified dead band."""
        return self.servo.compensate(self.est.command_for(u))

    def watch_camera(self) -> None:
        now = self.physics.time
        silent = now - max(self.est.last_accepted_time, self.t_begin)
        if silent > self.o.camera_timeout_s:
            if not self.lost_reported:
                self.rec.event(
                    now, "camera-lost", f"no pose fused for {silent:.2f} s: predicting only"
                )
                self.lost_reported = True
        elif self.lost_reported:
            self.rec.event(now, "camera-back", "poses fused again")
            self.lost_reported = False
        e = self.est
        sp = max(e.position_std(ROBOT), e.position_std(SHEET))
        sa = max(e.angle_std(ROBOT), e.angle_std(SHEET))
        if sp > self.o.uncertainty_bound_m or sa > self.o.uncertainty_bound_rad:
            raise _Stop(
                f"the estimate's uncertainty ({sp * 1000:.1f} mm, {math.degrees(sa):.1f} deg) "
                f"passed its bound ({self.o.uncertainty_bound_m * 1000:.1f} mm, "
                f"{math.degrees(self.o.uncertainty_bound_rad):.1f} deg)"
                + (": the camera stopped delivering frames" if self.lost_reported else "")
            )

    def command(self, u: FloatArray) -> FloatArray:
        """The command that turns the wheels at ``u`` under the estimated servo errors."""
        return limit_speeds(self.invert(u), self.robot.max_wheel_speed)

    def stand_still(self, duration: float) -> None:
        """Hold the estimated pose for ``duration`` [s]: the servos' offsets make a wheel
        commanded 0 creep, so the feedback law holds robot and shape where they are."""
        hold = self.est.state
        for _ in range(max(1, round(duration / self.dt))):
            u = tracking_wheel_speeds(
                self.robot, self.est.state, hold, np.zeros(4), self.o.tracking
            )
            w = self.command(u)
            if self.forbidden(w, self.dt) is not None:
                w = np.zeros(4)
            self.tick(w)

    # ------------------------------------------------------------------------------------
    # Phases

    def attempt(
        self, start: State, budget: float, previous: PreviousPlan | None = None
    ) -> tuple[Plan | None, str, float, float, bool, float]:
        """One planning attempt from ``start``: with the carry arcs widened by
        ``radius_scale``, falling back on the planner's own radius when that finds nothing or
        only a partial plan (timeout), and on the scenario's margins when nothing is found.
        (plan, reason, wall time, radius scale used, timed out, margin)."""
        margin = self.o.plan_margin_m * (1 + min(self.blocked_in_a_row, 3))
        scale = self.radius_scale
        plan, reason, spent = _plan(self.sc, start, self.o, budget, margin, previous, scale)
        partial = _timed_out(reason)
        if scale > 1.0 and (plan is None or partial):
            plan2, reason2, spent2 = _plan(self.sc, start, self.o, budget, margin, previous)
            spent += spent2
            if plan2 is not None and (plan is None or not _timed_out(reason2)):
                plan, reason, scale = plan2, reason2, 1.0
                partial = _timed_out(reason)
        if plan is None and margin > 0:
            margin = 0.0
            plan, reason, spent2 = _plan(self.sc, start, self.o, budget, 0.0, previous)
            spent += spent2
            partial = _timed_out(reason)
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
        start = self.est.state
        plan, reason, spent, scale, partial, margin = self.attempt(start, budget, previous)
        if plan is None and _BROKEN_START in reason and self.o.recover_start and self.recover():
            # A small hand move put the hands back on the sheet (or the feet off it): plan
            # from there instead of giving up.
            start = self.est.state
            plan, reason, spent2, scale, partial, margin = self.attempt(start, budget, previous)
            spent += spent2
            why = f"{why} (after a recovery move)"
        if retry_budget is not None and (plan is None or partial):
            plan2, reason2, spent2, scale2, _, margin2 = self.attempt(start, retry_budget)
            spent += spent2
            if plan2 is not None:
                plan, reason, scale, margin, previous = plan2, reason2, scale2, margin2, None
            why = f"{why} (again, with {retry_budget:g} s)"
            retry = True
        self.planning_time += spent
        now = self.physics.time
        if plan is None:
            self.rec.event(
                now,
                "plan-failed",
                f"{why}: {reason}",
                replan=bool(self.rec.plans),
                retry=retry,
                margin_m=margin,
                progress_s=self.tau,
                start_robot=[float(v) for v in start.T_desk_robot],
                start_sheet=[float(v) for v in start.T_desk_sheet],
            )
            return None
        self.rec.plan(now, plan, start)
        self.rec.event(
            now,
            "plan" if not self.rec.plans[:-1] else "replan",
            why,
            duration_s=plan.duration,
            segments=len(plan.segments),
            planning_time_s=spent,
            margin_m=margin,
            retry=retry,
            warm_start=reason.split(",")[0] if previous is not None else None,
            progress_s=self.tau if self.rec.plans[:-1] else None,
            radius_scale=scale,
        )
        return PlanReference(plan, start)

    def recover(self) -> bool:
        """A start that breaks a contact constraint or a wheel's place on the desk by a little
        (the robot slid over the sheet, a foot skidded to the desk's edge): one short straight
        move, of the hands alone (the feet stand still, the sheet slides under the robot) or of
        the feet alone (the robot carries the sheet), that leaves every hand, foot and wheel
        2 mm on its side of the edges (the hands and feet ``correction_room_m / 2`` when they
        were the broken ones); the smallest of those tried. False when none does (or nothing
        is broken)."""
        now, _, _ = self.clearances(np.zeros(4), self.dt)
        worst = float(now[:9].min())  # hands, feet, wheels on the desk, the sheet on the desk
        if worst >= 0 or worst < -0.02 or not np.isfinite(worst):
            return False
        room = self.o.correction_room_m
        contact = float(now[:4].min()) < 0
        c = self.robot.c
        for extra in (room, 2 * room):
            for kind in ("hand", "feet"):
                for sign in (1.0, -1.0):
                    f = sign * (extra - worst)
                    turns = (
                        self.hand_turns(f, 0.0)
                        if kind == "hand"
                        else np.array([0, 0, f / c, f / c])
                    )
                    moves = [self.paced(turns)]
                    w, duration = self.command(moves[0][0]), moves[0][1]
                    x = self.est.x
                    wt = self.servo.target(w)
                    n = max(1, round(duration / self.dt))
                    for _ in range(n):
                        x = predict_mean(self.robot, x, wt, duration / n)
                    after, _, _ = self.clearances(np.zeros(4), self.dt, start=x)
                    if float(after[:9].min()) < 0.002 or float(after[9:].min()) < 0:
                        continue
                    if contact and float(after[:4].min()) < 0.5 * room:
                        continue
                    self.rec.event(
                        self.physics.time,
                        "recovery",
                        f"a {kind} move of {f * 1000:.1f} mm puts the wheels back on their "
                        "sides of the sheet's and the desk's edges",
                        broken_m=worst,
                    )
                    self.run_moves(moves)
                    self.stand_still(self.o.settle_s)
                    return True
        return False

    def replan(self, why: str) -> PlanReference | None:
        # A replan after which the sheet came replan_progress_m closer to its goal than at the
        # last one is not counted against max_replans (a plan the skid keeps leaving is still
        # worth replanning while it brings the sheet on); at most max_total_replans in all.
        _, ep, ea = self.estimated_error()
        distance = ep + 0.1 * ea
        progress = self.replan_distance - distance >= self.o.replan_progress_m
        if self.replans >= self.o.max_total_replans:
            self.can_retreat = True
            raise _Stop(
                f"{why}, and the {self.o.max_total_replans} replans allowed in all are spent"
            )
        if progress:
            self.replan_distance = distance
        else:
            if self.counted_replans >= self.o.max_replans:
                self.can_retreat = True
                raise _Stop(f"{why}, and the {self.o.max_replans} replans allowed are spent")
            self.counted_replans += 1
            self.replan_distance = min(self.replan_distance, distance)
        self.replans += 1
        self.blocked_in_a_row = self.blocked_in_a_row + 1 if why.startswith(_BLOCKED) else 0
        if _LEFT_TUBE in why:
            # The plan was not followed, most likely a held turn that skidded: the next plans
            # carry on wider arcs (a skid sets in above a curvature), up to radius_scale_max.
            self.radius_scale = min(
                self.radius_scale * self.o.radius_growth, self.o.radius_scale_max
            )
        self.stand_still(self.o.settle_s)
        previous = None
        warm = self.o.warm_start and self.rejoins_in_a_row < self.o.max_rejoins_in_a_row
        if warm and self.ref is not None:
            r = self.ref
            previous = PreviousPlan(r.plan, State(r.T[0].copy(), r.S[0].copy()), self.tau)
        # A replan that finds nothing or only a partial plan in its short budget (a loaded
        # machine expands few nodes in it) is made again with the first plan's budget.
        longer = self.o.plan_budget_s if self.o.plan_budget_s > self.o.replan_budget_s else None
        ref = self.plan(self.o.replan_budget_s, why, previous, retry_budget=longer)
        last = self.rec.events[-1] if self.rec.events else None
        rejoined = (
            last is not None and last.kind == "replan" and last.data.get("warm_start") == "rejoin"
        )
        self.rejoins_in_a_row = self.rejoins_in_a_row + 1 if rejoined else 0
        return ref

    def deviation(self, ref: State) -> str | None:
        o, e = self.o, self.est.state
        for name, a, b in (
            ("robot", e.T_desk_robot, ref.T_desk_robot),
            ("sheet", e.T_desk_sheet, ref.T_desk_sheet),
        ):
            dp, da = se2.distance(a, b)
            if dp > o.tube_position_m or da > o.tube_angle_rad:
                return (
                    f"the {name} {_LEFT_TUBE} "
                    f"({float(dp) * 1000:.1f} mm, {math.degrees(float(da)):.1f} deg)"
                )
        return None

    def track(self, ref: PlanReference) -> str | None:
        """Follow the plan to its end; the reason to replan, or None when it ended.

        The plan's clock ``tau`` advances with the world's, slowed by the factor the command was
        scaled down by to respect the servos' limit (time-scaling: a drive that slips needs a
        larger command, and the plan waits for it rather than running ahead)."""
        tau = 0.0
        self.ref, self.tau = ref, 0.0
        limit = self.robot.max_wheel_speed
        while tau < ref.duration - 1e-9:
            why = self.deviation(ref.at(tau)[0])
            if why is not None:
                return why
            ref_state, w_ff = ref.at(tau + self.dt)  # where the plan is after the step
            u = tracking_wheel_speeds(self.robot, self.est.state, ref_state, w_ff, self.o.tracking)
            raw = self.invert(u)
            peak = float(np.abs(raw).max())
            scale = min(1.0, limit / peak) if peak > 0 else 1.0
            w = raw * scale
            bad = self.forbidden(w, self.dt)
            if bad is not None:
                return f"{_BLOCKED} {bad} at the estimate"
            self.tick(w)
            tau += self.dt * scale
            self.tau = tau
        return None

    def estimated_error(self) -> tuple[FloatArray, float, float]:
        P = self.est.x[SHEET]
        d = np.asarray(self.sc.sheet_goal, dtype=float) - P
        d[2] = float(se2.wrap_angle(d[2]))
        return d, float(np.hypot(d[0], d[1])), abs(float(d[2]))

    def timed(self, turns: FloatArray) -> tuple[FloatArray, float]:
        """The command and duration that turn the wheels by ``turns`` [rad] at no more than
        ``correction_speed``, in whole control steps of at least ``min_move_s``."""
        peak = float(np.abs(turns).max())
        duration = max(peak / self.o.correction_speed, self.o.min_move_s)
        duration = math.ceil(duration / self.dt - 1e-9) * self.dt
        return self.command(turns / duration), duration

    def corrective_move(self, delta: FloatArray) -> tuple[FloatArray, float] | None:
        """Wheel speeds and duration of the safest small four-wheel move that removes ``delta``."""
        e = self.est.state
        r_RP = r_RP_of(e.T_sheet_robot)
        base = wheel_speeds_for_sheet_velocity(self.robot, e.T_desk_robot, r_RP, delta)
        c = self.robot.c
        best: tuple[float, FloatArray, float] | None = None
        for slide in (0.0, 0.005, -0.005, 0.01, -0.01, 0.02, -0.02):
            turns = base + (slide / c) * NULL_SPACE  # [rad] each wheel turns over the move
            if float(np.abs(turns).max()) <= 0:
                continue
            w, duration = self.timed(turns)
            if self.forbidden(w, duration) is not None:
                continue
            _, ahead, _ = self.clearances(w, duration)
            score = float(ahead[:4].min())  # room of hands and feet on the sheet
            if self.o.correction_moves == "hands" and score >= self.o.correction_room_m:
                # The smallest slide that leaves room: a slide of the robot over the sheet
                # drags the sheet when a foot skids, so the move is no longer than it must be.
                return w, duration
            if best is None or score > best[0] + 1e-4:
                best = (score, w, duration)
        return None if best is None else (best[1], best[2])

    def hand_turns(self, forward: float, turn: float) -> FloatArray:
        """Wheel turns [rad] of a move by the hands alone (feet still): the sheet moves by
        ``forward`` [m] along the robot's axis and turns by ``turn`` [rad] about H, the centre
        of the hands' axle (the only sheet motions the hands make: nothing sideways at H)."""
        c, k = self.robot.c, self.robot.c / (2 * self.robot.b)
        total, diff = -2.0 * forward / c, -turn / k  # w1 + w2, w2 - w1
        return np.array([(total - diff) / 2, (total + diff) / 2, 0.0, 0.0])

    def safe_sequence(self, moves: list[tuple[FloatArray, float]], room: float) -> bool:
        """No move of the sequence is refused at the state predicted from the estimate, and
        the hands keep ``room`` [m] inside the sheet and the feet outside it (a foot near the
        sheet's edge pins the sheet where the hands must turn it)."""
        x = self.est.x
        for w, duration in moves:
            if self.forbidden(w, duration, start=x) is not None:
                return False
            _, ahead, _ = self.clearances(w, duration, start=x)
            if float(ahead[:4].min()) < room:
                return False
            n = max(1, round(duration / self.dt))
            wt = self.servo.target(w)
            for _ in range(n):
                x = predict_mean(self.robot, x, wt, duration / n)
        return True

    def hand_candidates(self, delta: FloatArray) -> list[list[FloatArray]]:
        """Sequences of wheel turns [rad] of hand-only moves that remove ``delta``, best first.

        In robot axes at H the error is (forward, sideways, turn). Forward and turn take one
        hand move. Sideways takes a parallel park of the sheet under the standing robot: turn it
        by ``theta`` about H, slide it by ``s`` along the robot's axis, turn it back: every point
        moves by ``(s cos theta, -s sin theta)``; the last move also takes forward and turn."""
        e = self.est.state
        xi = sheet_twist_request(e.T_desk_robot, r_RP_of(e.T_sheet_robot), delta)
        forward, turn = float(xi[0]), float(xi[2])
        side = float(xi[1] + self.robot.a * xi[2])
        tol_p, _ = _tolerance(self.sc, self.o)
        candidates: list[list[FloatArray]] = []
        if abs(side) <= self.o.hand_side_tolerance * tol_p:
            candidates.append([self.hand_turns(forward, turn)])
        else:
            # Parks of turns up to hand_max_turn_rad and slides up to hand_max_slide_m, those
            # that leave the least sideways error first, the gentlest turn among equals (a
            # partial park: the next move does the rest); then no park (forward and turn).
            smax = self.o.hand_max_slide_m
            parks: list[tuple[float, float, float]] = []
            for mag in (0.05, 0.1, 0.15, 0.2, 0.3):
                theta_abs = min(mag, self.o.hand_max_turn_rad)
                for sign in (1.0, -1.0):
                    theta = sign * theta_abs
                    full = -side / math.sin(theta)
                    top = math.copysign(min(abs(full), smax), full)
                    for frac in (1.0, 0.5, 0.25):
                        slide = frac * top
                        left = abs(side + slide * math.sin(theta))
                        parks.append((round(left / 2e-4), theta, slide))
            parks.sort(key=lambda p: (p[0], abs(p[1]), abs(p[2])))
            seen: set[tuple[float, float]] = set()
            for _, theta, slide in parks:
                key = (round(theta, 6), round(slide, 6))
                if key in seen:
                    continue
                seen.add(key)
                candidates.append(
                    [
                        self.hand_turns(0.0, theta),
                        self.hand_turns(slide, 0.0),
                        self.hand_turns(0.0, -theta),
                        self.hand_turns(forward - slide * math.cos(theta), turn),
                    ]
                )
            candidates.append([self.hand_turns(forward, turn)])
        return [[t for t in c if float(np.abs(t).max()) > 1e-9] for c in candidates]

    def paced(self, turns: FloatArray) -> tuple[FloatArray, float]:
        """The wheel speeds [rad/s] (what the wheels should turn at, not a command) and the
        duration that turn the wheels by ``turns`` at no more than ``correction_speed``."""
        peak = float(np.abs(turns).max())
        duration = max(peak / self.o.correction_speed, self.o.min_move_s)
        duration = math.ceil(duration / self.dt - 1e-9) * self.dt
        return turns / duration, duration

    def hand_moves(self, delta: FloatArray) -> list[tuple[FloatArray, float]] | None:
        """Moves by the hands alone (the feet stand still, so nothing skids) that remove
        ``delta`` as (wheel speeds, duration), or None when none is safe (and, with
        ``slip_check``, reliable in the nominal friction model).

        Safe: no move of the sequence is refused at the state predicted from the estimate,
        and the hands keep ``correction_room_m`` inside the sheet and the feet outside it.
        Reliable: in each friction world of :class:`~mobipulator.control.slip.SlipPredictor`
        the sheet ends within ``slip_tolerance`` of the finish tolerance of where the ideal
        kinematics puts it (a hand turn can slip, e.g. with a foot on the sheet's edge)."""
        tol_p, tol_a = _tolerance(self.sc, self.o)
        k = self.o.slip_tolerance
        unsafe = 0
        for turns_list in self.hand_candidates(delta):
            moves = [self.paced(t) for t in turns_list]
            if not moves:
                continue
            commands = [(self.command(u), d) for u, d in moves]
            if not self.safe_sequence(commands, self.o.correction_room_m):
                unsafe += 1
                continue
            if self.slip is not None and self.o.slip_check:
                mp, ma = self.slip.miss(self.est.state, moves)
                if mp > k * tol_p or ma > k * tol_a:
                    self.rec.event(
                        self.physics.time,
                        "slip-predicted",
                        "a hand sequence would slip in the friction model: not used",
                        position_m=mp,
                        angle_rad=ma,
                    )
                    continue
            return moves
        self.rec.event(
            self.physics.time,
            "no-hand-move",
            f"no hand sequence is safe and reliable ({unsafe} unsafe)",
        )
        return None

    def run_moves(self, moves: list[tuple[FloatArray, float]]) -> None:
        """Follow ``moves`` (wheel speeds, duration) as a small plan, with the tracking
        feedback (the servos' errors, the feet held where they stand); a refused command or a
        tube exit ends it early."""
        segments = [Segment(u, d, "corrective hand move") for u, d in moves]
        ref = PlanReference(Plan(self.robot, tuple(segments)), self.est.state)
        why = self.track(ref)
        if why is not None:
            self.rec.event(self.physics.time, "correction-cut", why)

    def sure_of_arrival(self) -> tuple[bool, str]:
        """Whether the sheet is within the scenario's tolerance by a margin that covers the
        estimate's uncertainty, on the estimate and on the median of the camera's poses since
        the robot stood still; and why not."""
        o = self.o
        n = len(self.still_sheet)
        if n < o.finish_frames:
            return False, f"{n} sheet poses seen standing still (needs {o.finish_frames})"
        tp, ta = self.sc.tolerance
        goal = np.asarray(self.sc.sheet_goal, dtype=float)
        poses = np.stack(self.still_sheet)
        d = poses - goal
        d[:, 2] = se2.wrap_angle(d[:, 2])
        med = np.median(d, axis=0)
        mp, ma = float(np.hypot(med[0], med[1])), abs(float(med[2]))
        _, ep, ea = self.estimated_error()
        k = o.finish_sigmas
        sp, sa = self.est.position_std(SHEET), self.est.angle_std(SHEET)
        need_p, need_a = max(ep, mp) + k * sp, max(ea, ma) + k * sa
        if need_p <= tp and need_a <= ta:
            return True, ""
        return False, (
            f"the estimate or the camera's median ({max(ep, mp) * 1000:.2f} mm, "
            f"{math.degrees(max(ea, ma)):.2f} deg) plus {k:g} sigma ({sp * 1000:.2f} mm, "
            f"{math.degrees(sa):.2f} deg) is not within the tolerance"
        )

    def correct(self) -> str | None:
        """The fine corrective phase; the reason to replan, or None when it is over."""
        tol_p, tol_a = _tolerance(self.sc, self.o)
        last: tuple[str, float] | None = None  # the last move's kind and the error before it
        asked: tuple[FloatArray, FloatArray] | None = None  # last four-wheel move: before, asked
        gain = 1.0
        weight = np.array([1.0, 1.0, 0.1])  # [m/rad]: an angle counts as a 0.1 m lever
        waits = 0
        wait = False
        while True:
            if not wait:
                self.still_since, self.still_sheet = self.physics.time, []
            wait = False
            self.stand_still(self.o.settle_s)
            while self.lost_reported:
                # No pose fused lately: the estimate cannot judge the end; wait for the camera
                # (the uncertainty bound or the world-time limit ends a wait that lasts).
                self.stand_still(self.o.settle_s)
            delta, ep, ea = self.estimated_error()
            now = self.physics.time
            size = ep / tol_p + ea / tol_a
            if asked is not None:
                # The share of the last four-wheel move the sheet made (the feet skid): ask the
                # next one for that much more, up to correction_gain_max times the error.
                before, req = asked
                got = (before - delta) * weight
                want = req * weight
                share = float(got @ want) / max(float(want @ want), 1e-18)
                gmax = self.o.correction_gain_max
                gain = min(max(1.0 / max(share, 1.0 / gmax), 1.0), gmax)
                asked = None
            missed = last is not None and last[0] == "hands" and size > 0.5 * last[1]
            if missed and not self.o.slip_check:
                # The hands slipped (they cannot turn the sheet when its friction's moment
                # about H is too large): four wheels for the rest of the run. With the slip
                # check the friction model has already dropped the sequences that slip; a
                # miss there is the servos' or the camera's, and the feedback takes it.
                self.hands_slip = True
                self.rec.event(now, "hands-slipped", "a hand move missed: four-wheel moves now")
            if ep <= tol_p and ea <= tol_a and self.o.honest_finish:
                sure, why = self.sure_of_arrival()
                if not sure and waits < self.o.finish_waits:
                    waits += 1
                    wait = True  # stand still for more frames, keeping those seen
                    continue
                if not sure:
                    self.arrival = "unconfirmed"
                    self.rec.event(
                        now,
                        "unconfirmed",
                        f"arrival not confirmed: {why}",
                        position_m=ep,
                        angle_rad=ea,
                    )
                    return None
            if ep <= tol_p and ea <= tol_a:
                self.arrival = "confirmed"
                self.rec.event(
                    now,
                    "done",
                    "the estimated sheet is within the finish tolerance",
                    position_m=ep,
                    angle_rad=ea,
                )
                return None
            if ep > self.o.correction_radius_m or ea > self.o.correction_angle_rad:
                return (
                    f"the sheet is {ep * 1000:.1f} mm, {math.degrees(ea):.1f} deg from its goal: "
                    "too far for a corrective move"
                )
            if self.corrections >= self.o.max_corrections:
                self.rec.event(
                    now,
                    "corrections-spent",
                    f"{self.o.max_corrections} corrective moves made",
                    position_m=ep,
                    angle_rad=ea,
                )
                return None
            hands = self.o.correction_moves == "hands" and not self.hands_slip
            moves = self.hand_moves(delta) if hands else None
            kind = "hands"
            if moves is None:
                move = self.corrective_move(gain * delta)
                if move is None and gain > 1.0:
                    gain = 1.0
                    move = self.corrective_move(delta)
                if move is None:
                    return "no corrective move is safe at the estimate"
                moves, kind = [move], "four-wheel"
                asked = (delta.copy(), gain * delta)
            last = (kind, size)
            self.corrections += 1
            self.rec.event(
                now,
                "correction",
                f"corrective move {self.corrections} ({kind})",
                position_m=ep,
                angle_rad=ea,
                duration_s=sum(d for _, d in moves),
                moves=len(moves),
            )
            if kind == "hands":
                self.run_moves(moves)
            else:
                for w, duration in moves:
                    for _ in range(round(duration / self.dt)):
                        if self.forbidden(w, self.dt) is not None:
                            break
                        self.tick(w)
            if kind == "four-wheel" and self.o.skid_std_fraction > 0:
                # A four-wheel move may have skidded by as much as it was meant to move: let
                # the camera, not the prediction, say where the sheet went.
                # At most a quarter of the uncertainty bound, which stops the run.
                k = self.o.skid_std_fraction
                self.est.inflate(
                    min(k * max(ep, tol_p), 0.25 * self.o.uncertainty_bound_m),
                    min(k * max(ea, tol_a), 0.25 * self.o.uncertainty_bound_rad),
                )

    def run(self) -> RunResult:
        stopped: str | None = None
        reason = ""
        try:
            self.stand_still(self.o.settle_s)
            unseen = [k for k, v in self.seen.items() if not v]
            if unseen:
                raise _Stop(
                    f"the camera never saw the {' and the '.join(unseen)} "
                    f"in the first {self.o.settle_s:.2f} s"
                )
            _, ep0, ea0 = self.estimated_error()
            self.replan_distance = ep0 + 0.1 * ea0
            self.start_distance = self.replan_distance
            self.start_sheet = self.est.x[SHEET].copy()
            ref: PlanReference | None
            if self.given is not None:
                now = self.physics.time
                self.rec.plan(now, self.given, self.est.state)
                self.rec.event(
                    now,
                    "plan",
                    "the given plan, from the estimate",
                    duration_s=self.given.duration,
                    segments=len(self.given.segments),
                    planning_time_s=0.0,
                )
                ref = PlanReference(self.given, self.est.state)
            else:
                ref = self.plan(
                    self.o.plan_budget_s,
                    "initial plan from the estimate",
                    retry_budget=2.0 * self.o.plan_budget_s,
                )
            if ref is None:
                raise _Stop("no plan from the estimated start")
            limit = self.o.max_time_s
            self.deadline = self.physics.time + (
                limit if limit is not None else min(5.0 * ref.duration + 30.0, MAX_WORLD_TIME_S)
            )
            while True:
                why = self.track(ref)
                if why is None:
                    why = self.correct()
                    if why is None:
                        reason = "the corrective phase ended"
                        break
                new = self.replan(why)
                if new is None:
                    self.can_retreat = True
                    raise _Stop(f"{why}; the planner found no plan from the estimate")
                ref = new
        except _Stop as exc:
            stopped = str(exc)
            self.rec.event(self.physics.time, "stop", stopped)
            if self.o.retreat and self.can_retreat:
                try:
                    self.retreat_to_start()
                except _Stop as again:
                    self.rec.event(self.physics.time, "stop", f"retreat: {again}")
        # Every exit path leaves the wheels still.
        self.physics.step(np.zeros(4), 0.0)
        return self.result(stopped, reason)

    def retreat_to_start(self) -> None:
        """After giving up farther from the goal than at the start: one plan back to the
        sheet's start, followed once (see ``ExecutorOptions.retreat``)."""
        _, ep, ea = self.estimated_error()
        if self.start_sheet is None or ep + 0.1 * ea <= self.start_distance:
            return
        # Back to the start, moved towards the goal by twice the tolerance the plan may miss
        # by (at most half the way): the sheet ends no farther from the goal than it started.
        goal = np.asarray(self.sc.sheet_goal, dtype=float)
        d = goal - self.start_sheet
        d[2] = float(se2.wrap_angle(d[2]))
        tp, ta = self.sc.tolerance
        dist = float(np.hypot(d[0], d[1]))
        k = min(0.5, max(2 * tp / dist if dist > 0 else 0.0, 2 * ta / max(abs(d[2]), 1e-9)))
        back = replace(self.sc, sheet_goal=self.start_sheet + k * d)
        start = self.est.state
        plan, why, spent = _plan(back, start, self.o, self.o.plan_budget_s, self.o.plan_margin_m)
        self.planning_time += spent
        now = self.physics.time
        if plan is None:
            self.rec.event(now, "retreat-failed", f"no plan back to the start: {why}")
            return
        self.rec.plan(now, plan, start)
        self.rec.event(
            now,
            "retreat",
            "giving up farther from the goal than at the start: back to the start",
            duration_s=plan.duration,
            planning_time_s=spent,
        )
        self.deadline = max(self.deadline, now + 2.0 * plan.duration + 5.0)
        cut = self.track(PlanReference(plan, start))
        if cut is not None:
            self.rec.event(self.physics.time, "retreat-cut", cut)
        self.stand_still(self.o.settle_s)

    def result(self, stopped: str | None, reason: str) -> RunResult:
        final = self.physics.state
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
        if stopped is None and self.arrival == "unconfirmed":
            reason = f"{reason}, arrival not confirmed by the estimate"
        text = f"{stopped}; {summary}" if stopped else f"{reason}; {summary}"
        return RunResult(
            status=status,
            reason=text,
            mode="closed",
            final=final,
            estimate=self.est.state,
            goal_error=err,
            tolerance=tol,
            replans=self.replans,
            corrections=self.corrections,
            time_s=self.physics.time - self.t_begin,
            planning_time_s=self.planning_time,
            events=tuple(self.rec.events),
            plans=tuple(self.rec.plans),
            trace=self.rec.trace(self.sensor),
            plan_starts=tuple(self.rec.plan_starts),
            arrival=self.arrival if stopped is None else "none",
            camera_faults=0 if self.gate is None else self.gate.faults,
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
    rec = _Recorder(observer)
    start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    spent = 0.0
    t_begin = physics.time
    if plan is None:
        plan, why, spent = _plan(scenario, start, o, o.plan_budget_s, 0.0)
    stopped: str | None = None
    if plan is None:
        stopped = f"no plan from the start ({why})"
        rec.event(physics.time, "stop", stopped)
        ref = None
    else:
        rec.plan(physics.time, plan, start)
        rec.event(physics.time, "plan", "plan from the scenario's start", duration_s=plan.duration)
        ref = PlanReference(plan, start)
        n_state = N_WITH_SERVO if o.estimator.estimate_servo_errors else 6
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
