"""Any :class:`~mobipulator.physics.Physics` run over a plan at a fixed step, into a SimResult.

Each plan segment is cut into steps of ``step`` seconds (the last one shorter, so segments end
exactly where the plan says). The constraint clearances are checked at every step end, in
batches of :data:`CHUNK` steps (a clearance costs about as much as a friction step, and one
batched call costs little more than one). A clearance that goes from >= 0 to < 0 over a step is
an event, located within the step by bisection to 1e-9 s on the motion inside it: the SE(2)
geodesic between the step's two end states (for the robot over the desk and the robot over the
sheet), which is exactly how both simulators move within a step (twists held for ``dt``). A dip
below zero and back within one step is not seen; at 5 ms steps a point moves less than 0.5 mm.

When stopping at the first event, the physics has been stepped to the end of the chunk that held
it (at most :data:`CHUNK` steps further); the result ends at the event.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import desk_sheet
from mobipulator.physics import SLIP_KINDS, Physics, physics_model
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.sim.events import TIME_TOLERANCE, constraint_event, min_clearances
from mobipulator.sim.result import Event, SimResult, SimStatus, Trajectory
from mobipulator.state import State
from mobipulator.world import World

#: Steps whose clearances are checked in one batched call.
CHUNK = 64


#: Most steps of one stepped simulation: every step end is kept (about 1 kB), so this bounds the
#: memory (a few hundred MB) and the time of a run; the default 5 ms step reaches it at 1000 s.
MAX_STEPS = 200_000


def check_step_count(plan: Plan, step: float, field: str = "physics.step") -> int:
    """The number of steps of ``plan`` at ``step`` [s]; refused (bad input) beyond MAX_STEPS.

    Checked before the first step, so a step of 1e-9 s is an error, not 7 GiB of memory.
    """
    if not (math.isfinite(step) and step > 0):
        raise InvalidValueError(field, step, "a finite number of seconds > 0")
    n = sum(math.ceil(s.duration / step - 1e-9) for s in plan.segments if s.duration > 0)
    if n > MAX_STEPS:
        raise InvalidValueError(
            field,
            step,
            f"a step giving at most {MAX_STEPS} steps over the plan's {plan.duration:.6g} s "
            f"(>= {plan.duration / MAX_STEPS:.3g} s)",
        )
    return n


def step_durations(duration: float, step: float) -> FloatArray:
    """The steps [s] that cut a segment of ``duration`` into pieces of ``step`` (last shorter)."""
    if duration <= 0:
        return np.zeros(0)
    n = max(1, math.ceil(duration / step - 1e-9))
    dts = np.full(n, step)
    dts[-1] = duration - (n - 1) * step
    return dts


def _crossing(
    world: World,
    robot: Robot,
    T0: FloatArray,
    S0: FloatArray,
    T1: FloatArray,
    S1: FloatArray,
    dt: float,
    ci: int,
    mode: int = 0,
) -> tuple[float, FloatArray, FloatArray]:
    """Time in (0, dt] where clearance ``ci`` goes below zero on the geodesic T0 -> T1, S0 -> S1.

    Returns (tau, T, S) at most TIME_TOLERANCE after the crossing (the clearance < 0 there).
    """
    xi = se2.log(se2.relative(T0, T1))
    xr = se2.log(se2.relative(S0, S1))

    def at(frac: float) -> tuple[FloatArray, FloatArray]:
        return se2.compose(T0, se2.exp(xi * frac)), se2.compose(S0, se2.exp(xr * frac))

    lo, hi = 0.0, dt
    # A few 16-way splits first (one batched call each), then plain bisection.
    for _ in range(3):
        if hi - lo <= TIME_TOLERANCE:
            break
        ts = np.linspace(lo, hi, 17)[1:-1]
        T = se2.compose(T0, se2.exp(xi * (ts / dt)[:, None]))
        S = se2.compose(S0, se2.exp(xr * (ts / dt)[:, None]))
        c = clearance_matrix(world, robot, T, S, mode)[:, ci]
        below = np.flatnonzero(c < 0)
        j = int(below[0]) if below.size else len(ts)
        lo = float(ts[j - 1]) if j > 0 else lo
        hi = float(ts[j]) if j < len(ts) else hi
    while hi - lo > TIME_TOLERANCE:
        mid = 0.5 * (lo + hi)
        T, S = at(mid / dt)
        if clearance_matrix(world, robot, T, S, mode)[ci] < 0:
            hi = mid
        else:
            lo = mid
    T, S = at(hi / dt)
    return hi, T, S


def simulate_stepped(
    scenario: Scenario,
    plan: Plan,
    physics: Physics,
    *,
    step: float,
    sample_step: float = 0.02,
    check_constraints: bool = True,
    stop_on_violation: bool = True,
    start: State | None = None,
    ideal_motion: Callable[[Scenario, Plan, State, float], SimResult] | None = None,
) -> SimResult:
    """Run ``plan`` on ``physics`` at a fixed ``step`` [s]; see :func:`mobipulator.sim.simulate`.

    ``ideal_motion(scenario, plan, start, sample_step)`` (the exact simulator's, which passes
    it) gives the ideal ghost of a run with slip; without it there is no ghost.

    The physics is reset to the start state first. The trajectory keeps the step ends closest
    after every multiple of ``sample_step``, every segment end and the end; ``slip_speed`` holds
    the slip of the step that ended at each sample.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError("scenario must be a mobipulator.scenario.Scenario")
    check_step_count(plan, step)
    # The scenario's robot is simulated (plans are checked to match).
    st = start or State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    physics.reset(st)
    model = physics_model(physics)
    log = _StepLog(st)
    watch = _EventWatch(scenario, plan, log, check_constraints, stop_on_violation)
    watch.check_start(st)
    if watch.stopped_at is None and not _run_steps(plan, physics, step, log, watch):
        watch.check_pending()
    rows = _result_rows(log, watch)
    keep = _sample_rows(rows.times, rows.segment, sample_step)
    traj = Trajectory(
        rows.times[keep],
        rows.T_desk_robot[keep],
        rows.T_sheet_robot[keep],
        desk_sheet(rows.T_desk_robot[keep], rows.T_sheet_robot[keep]),
        rows.segment[keep],
        rows.clearances[keep],
        slip_speed=rows.slip_speed[keep],
    )
    end_time = float(rows.times[-1])
    ideal = None
    if model != "ideal" and ideal_motion is not None:
        ideal = _ideal_ghost(ideal_motion(scenario, plan, st, sample_step), end_time)
    return SimResult(
        SimStatus.VIOLATED if watch.events else SimStatus.OK,
        tuple(watch.events),
        traj,
        State(rows.T_desk_robot[-1], rows.T_sheet_robot[-1]),
        min_clearances(rows.clearances, rows.times) if check_constraints else {},
        end_time,
        check_constraints,
        scenario,
        plan,
        physics=model,
        slip=rows.slip_total,
        ideal=ideal,
    )


class _StepLog:
    """Every step end of a stepped run so far, in time order (index 0 is the start).

    Attributes:
        times: [s] of each step end.
        segments: the plan segment each step belongs to (0 for the start).
        T_desk_robot, T_sheet_robot: (3,) [m, m, rad] poses at each step end.
        slip_speed: (5,) [m/s] of the step that ended there: each wheel's slip speed (wheels
            1..4), then the sheet's largest on the desk.
        slip_distance: [m] by slip kind (:data:`~mobipulator.physics.SLIP_KINDS`) of that step.
        dts: [s] that step's length (0 for the start).
    """

    def __init__(self, start: State) -> None:
        self.times = [0.0]
        self.segments = [0]
        self.T_desk_robot = [np.asarray(start.T_desk_robot, float)]
        self.T_sheet_robot = [np.asarray(start.T_sheet_robot, float)]
        self.slip_speed = [np.zeros(5)]
        self.slip_distance: list[dict[str, float]] = [dict.fromkeys(SLIP_KINDS, 0.0)]
        self.dts = [0.0]


def _run_steps(
    plan: Plan, physics: Physics, step: float, log: _StepLog, watch: _EventWatch
) -> bool:
    """Step ``physics`` through every segment of ``plan`` at ``step`` [s], logging each step
    end and checking them every :data:`CHUNK` steps; True when a check stopped the run."""
    # Local names: this loop runs once per physics step.
    times, segs, Ts, Ss = log.times, log.segments, log.T_desk_robot, log.T_sheet_robot
    slip_rows, step_slip, dts = log.slip_speed, log.slip_distance, log.dts
    t = 0.0
    for k, seg in enumerate(plan.segments):
        w = np.asarray(seg.wheel_speeds, float)
        # A physics that takes the contact mode is told it; one that finds contacts from the
        # geometry (FrictionPhysics) does not need it.
        by_mode = seg.mode != "dual" and getattr(physics, "takes_mode", False)
        for dt in step_durations(seg.duration, step):
            if by_mode:
                new = physics.step(w, float(dt), mode=seg.mode)  # type: ignore[call-arg]
            else:
                new = physics.step(w, float(dt))
            t += float(dt)
            s = physics.slip()
            times.append(t)
            segs.append(k)
            Ts.append(np.asarray(new.T_desk_robot, float))
            Ss.append(np.asarray(new.T_sheet_robot, float))
            slip_rows.append(np.append(s.wheel_slip_speed, s.sheet_slip_speed))
            step_slip.append(s.distance)
            dts.append(float(dt))
            if len(times) - watch.checked >= CHUNK and watch.check_pending():
                return True
    return False


class _EventWatch:
    """The constraint checks of a stepped run: which step ends broke a constraint, and when.

    A step end is checked with the contact constraints of the segment its step belongs to (the
    start with the first segment's); a clearance that goes from >= 0 to < 0 over a step, or is
    broken at a segment's mode switch, is an event located within the step by
    :func:`_crossing`.

    Attributes:
        events: every event found, in time order.
        clearances: (n, C) [m] blocks of the clearances at the step ends checked so far.
        stopped_at: (step index, time into that step [s], T_desk_robot, T_sheet_robot) of the
            event the run stops at, or None.
        checked: step ends [0, checked) have been checked.
    """

    def __init__(
        self,
        scenario: Scenario,
        plan: Plan,
        log: _StepLog,
        enabled: bool,
        stop_on_violation: bool,
    ) -> None:
        self.world = scenario.world
        self.robot = scenario.robot
        self.log = log
        self.enabled = enabled
        self.stop_on_violation = stop_on_violation
        #: Mode code per segment.
        self.seg_modes = plan.mode_codes() if plan.segments else np.zeros(1, dtype=int)
        self.events: list[Event] = []
        self.clearances: list[FloatArray] = []
        self.stopped_at: tuple[int, float, FloatArray, FloatArray] | None = None
        self.checked = 1

    def check_start(self, st: State) -> None:
        """Check the start state ``st`` (in dual mode): broken there is an event at 0 s."""
        if not self.enabled:
            return
        world, robot = self.world, self.robot
        C0 = clearance_matrix(world, robot, st.T_desk_robot, st.T_sheet_robot)
        self.clearances.append(C0[None])
        if C0.min() < 0:
            i = int(np.argmin(C0))
            self.events.append(
                constraint_event(world, robot, 0.0, 0, i, st.T_desk_robot, st.T_sheet_robot)
            )
            if self.stop_on_violation:
                self.stopped_at = (0, 0.0, self.log.T_desk_robot[0], self.log.T_sheet_robot[0])

    def check_pending(self) -> bool:
        """Check the step ends not yet checked, in one batched call; True when the run must
        stop (an event and ``stop_on_violation``)."""
        log, checked = self.log, self.checked
        if not self.enabled or checked >= len(log.times):
            return False
        world, robot = self.world, self.robot
        rows = self.seg_modes[np.array(log.segments[checked:])]
        T_w, S_w = (
            np.array(log.T_desk_robot[checked - 1 :]),
            np.array(log.T_sheet_robot[checked - 1 :]),
        )
        C = clearance_matrix(world, robot, T_w, S_w, np.concatenate([rows[:1], rows]))
        self.clearances.append(C[1:])
        # Each step's interval in its own segment's mode: its start in that mode too.
        C_prev = clearance_matrix(world, robot, T_w[:-1], S_w[:-1], rows)
        entered = (C_prev >= 0) & (C[1:] < 0)
        switched = (C_prev < 0) & (C[:-1] >= 0) & (C[1:] < 0)  # broken at a mode switch
        entered |= switched
        for row in np.flatnonzero(entered.any(-1)).tolist():
            if self._step_events(checked + row, np.flatnonzero(entered[row]).tolist()):
                return True
        self.checked = len(log.times)
        return False

    def _step_events(self, i: int, columns: list[int]) -> bool:
        """Locate the events of the step that ended at index ``i``, where the constraints
        ``columns`` entered a violation, and record them in time order; True when the run
        stops at the first."""
        log = self.log
        m = int(self.seg_modes[log.segments[i]])
        found: list[tuple[float, int, FloatArray, FloatArray]] = []
        for ci in columns:
            tau, T_e, S_e = _crossing(
                self.world,
                self.robot,
                log.T_desk_robot[i - 1],
                log.T_sheet_robot[i - 1],
                log.T_desk_robot[i],
                log.T_sheet_robot[i],
                log.dts[i],
                ci,
                m,
            )
            found.append((tau, ci, T_e, S_e))
        found.sort(key=lambda h: h[0])
        for tau, ci, T_e, S_e in found:
            t_e = log.times[i - 1] + tau
            self.events.append(
                constraint_event(self.world, self.robot, t_e, log.segments[i], ci, T_e, S_e, m)
            )
            if self.stop_on_violation:
                self.stopped_at = (i, tau, T_e, S_e)
                return True
        return False


@dataclass(frozen=True)
class _ResultRows:
    """The step ends that belong to the result, as arrays; when the run stopped within a step,
    its event's state is the last row.

    Attributes:
        times: (N,) [s].
        T_desk_robot, T_sheet_robot: (N, 3) [m, m, rad].
        segment: (N,) the segment of each row.
        slip_speed: (N, 5) [m/s] (see :class:`_StepLog`).
        clearances: (N, C) [m], (N, 0) unchecked.
        slip_total: [m] by slip kind over the result (the stopped step's prorated).
    """

    times: FloatArray
    T_desk_robot: FloatArray
    T_sheet_robot: FloatArray
    segment: np.ndarray
    slip_speed: FloatArray
    clearances: FloatArray
    slip_total: dict[str, float]


def _result_rows(log: _StepLog, watch: _EventWatch) -> _ResultRows:
    """The rows of ``log`` up to the event ``watch`` stopped at (all of them without one)."""
    slip_total = dict.fromkeys(SLIP_KINDS, 0.0)
    n_end = len(log.times)  # step ends that belong to the result
    extra: tuple[float, FloatArray, FloatArray, int, FloatArray] | None = None
    if watch.stopped_at is not None:
        i_stop, tau, T_e, S_e = watch.stopped_at
        n_end = max(1, i_stop)
        if i_stop > 0:
            dt = log.dts[i_stop]
            frac = tau / dt if dt > 0 else 0.0
            for kind in SLIP_KINDS:
                slip_total[kind] += frac * log.slip_distance[i_stop].get(kind, 0.0)
            t_e = log.times[i_stop - 1] + tau
            extra = (t_e, T_e, S_e, log.segments[i_stop], log.slip_speed[i_stop])
    for d in log.slip_distance[1:n_end]:
        for kind in SLIP_KINDS:
            slip_total[kind] += d.get(kind, 0.0)
    times = np.array(log.times[:n_end])
    T = np.array(log.T_desk_robot[:n_end])
    S = np.array(log.T_sheet_robot[:n_end])
    seg = np.array(log.segments[:n_end], dtype=int)
    slip = np.array(log.slip_speed[:n_end])
    enabled = watch.enabled
    C = np.concatenate(watch.clearances)[:n_end] if enabled else np.zeros((n_end, 0))
    if extra is not None:
        t_e, T_e, S_e, k_e, slip_e = extra
        times = np.append(times, t_e)
        T = np.vstack([T, T_e])
        S = np.vstack([S, S_e])
        seg = np.append(seg, k_e)
        slip = np.vstack([slip, slip_e])
        if enabled:
            C_e = clearance_matrix(watch.world, watch.robot, T_e, S_e, watch.seg_modes[k_e])
            C = np.vstack([C, C_e])
    return _ResultRows(times, T, S, seg, slip, C, slip_total)


def _ideal_ghost(traj: SimResult, end_time: float) -> Trajectory:
    """The ideal motion ``traj`` up to ``end_time`` [s]."""
    tr = traj.trajectory
    keep = tr.times <= end_time + 1e-12
    return Trajectory(
        tr.times[keep],
        tr.T_desk_robot[keep],
        tr.T_sheet_robot[keep],
        tr.T_desk_sheet[keep],
        tr.segment[keep],
        tr.clearances[keep],
    )


def _sample_rows(times: FloatArray, segs: np.ndarray, sample_step: float) -> np.ndarray:
    """Indices of the rows to keep: the first row at or after each multiple of sample_step, the
    last row of every segment and the very last row."""
    if times.size == 0:
        return np.zeros(0, dtype=int)
    slot = np.floor(times / sample_step + 1e-9).astype(np.int64)
    first_in_slot = np.concatenate([[True], slot[1:] != slot[:-1]])
    seg_end = np.concatenate([segs[1:] != segs[:-1], [True]])
    return np.flatnonzero(first_in_slot | seg_end)
