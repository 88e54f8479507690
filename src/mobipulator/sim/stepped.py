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

import numpy as np

from mobipulator import se2
from mobipulator.constraints import CONSTRAINT_NAMES, clearance_matrix
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import desk_sheet
from mobipulator.physics import SLIP_KINDS, Physics, physics_model
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.sim.events import TIME_TOLERANCE, constraint_event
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
    robot = scenario.robot  # the scenario's robot is simulated (plans are checked to match)
    world = scenario.world
    st = start or State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    physics.reset(st)
    model = physics_model(physics)
    # Mode code per segment: a step end is checked with the contact constraints of the segment
    # the step belongs to (the start with the first segment's).
    seg_modes = plan.mode_codes() if plan.segments else np.zeros(1, dtype=int)

    # Every step end: time, segment, poses, slip speeds (4 wheels, the sheet's largest).
    times = [0.0]
    segs = [0]
    Ts = [np.asarray(st.T_desk_robot, float)]
    Ss = [np.asarray(st.T_sheet_robot, float)]
    slip_rows = [np.zeros(5)]
    step_slip: list[dict[str, float]] = [dict.fromkeys(SLIP_KINDS, 0.0)]
    dts = [0.0]
    ws = [np.zeros(4)]
    events: list[Event] = []
    C_all: list[FloatArray] = []
    stopped_at: tuple[int, float, FloatArray, FloatArray] | None = None

    if check_constraints:
        C0 = clearance_matrix(world, robot, st.T_desk_robot, st.T_sheet_robot)
        C_all.append(C0[None])
        if C0.min() < 0:
            i = int(np.argmin(C0))
            events.append(
                constraint_event(world, robot, 0.0, 0, i, st.T_desk_robot, st.T_sheet_robot)
            )
            if stop_on_violation:
                stopped_at = (0, 0.0, Ts[0], Ss[0])
    checked = 1  # step ends [0, checked) have been checked

    def check_pending() -> bool:
        """Check the step ends not yet checked; True when the run must stop."""
        nonlocal checked, stopped_at
        if not check_constraints or checked >= len(times):
            return False
        rows = seg_modes[np.array(segs[checked:])]
        T_w, S_w = np.array(Ts[checked - 1 :]), np.array(Ss[checked - 1 :])
        C = clearance_matrix(world, robot, T_w, S_w, np.concatenate([rows[:1], rows]))
        C_all.append(C[1:])
        # Each step's interval in its own segment's mode: its start in that mode too.
        C_prev = clearance_matrix(world, robot, T_w[:-1], S_w[:-1], rows)
        entered = (C_prev >= 0) & (C[1:] < 0)
        switched = (C_prev < 0) & (C[:-1] >= 0) & (C[1:] < 0)  # broken at a mode switch
        entered |= switched
        for row in np.flatnonzero(entered.any(-1)).tolist():
            i = checked + row  # the step that ended at index i
            found: list[tuple[float, int, FloatArray, FloatArray]] = []
            for ci in np.flatnonzero(entered[row]).tolist():
                m = int(seg_modes[segs[i]])
                tau, T_e, S_e = _crossing(
                    world, robot, Ts[i - 1], Ss[i - 1], Ts[i], Ss[i], dts[i], ci, m
                )
                found.append((tau, ci, T_e, S_e))
            found.sort(key=lambda h: h[0])
            for tau, ci, T_e, S_e in found:
                t_e = times[i - 1] + tau
                events.append(constraint_event(world, robot, t_e, segs[i], ci, T_e, S_e, m))
                if stop_on_violation:
                    stopped_at = (i, tau, T_e, S_e)
                    return True
        checked = len(times)
        return False

    t = 0.0
    done = stopped_at is not None
    for k, seg in enumerate(plan.segments):
        if done:
            break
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
            ws.append(w)
            if len(times) - checked >= CHUNK and check_pending():
                done = True
                break
    if not done:
        check_pending()

    slip_total = dict.fromkeys(SLIP_KINDS, 0.0)
    n_end = len(times)  # step ends that belong to the result
    extra: tuple[float, FloatArray, FloatArray, int, FloatArray] | None = None
    if stopped_at is not None:
        i_stop, tau, T_e, S_e = stopped_at
        n_end = max(1, i_stop)
        if i_stop > 0:
            frac = tau / dts[i_stop] if dts[i_stop] > 0 else 0.0
            for kind in SLIP_KINDS:
                slip_total[kind] += frac * step_slip[i_stop].get(kind, 0.0)
            extra = (times[i_stop - 1] + tau, T_e, S_e, segs[i_stop], slip_rows[i_stop])
    for d in step_slip[1:n_end]:
        for kind in SLIP_KINDS:
            slip_total[kind] += d.get(kind, 0.0)

    times_a = np.array(times[:n_end])
    T_a = np.array(Ts[:n_end])
    S_a = np.array(Ss[:n_end])
    seg_a = np.array(segs[:n_end], dtype=int)
    slip_a = np.array(slip_rows[:n_end])
    C_full = np.concatenate(C_all)[:n_end] if check_constraints else np.zeros((n_end, 0))
    if extra is not None:
        t_e, T_e, S_e, k_e, slip_e = extra
        times_a = np.append(times_a, t_e)
        T_a = np.vstack([T_a, T_e])
        S_a = np.vstack([S_a, S_e])
        seg_a = np.append(seg_a, k_e)
        slip_a = np.vstack([slip_a, slip_e])
        if check_constraints:
            C_full = np.vstack([C_full, clearance_matrix(world, robot, T_e, S_e, seg_modes[k_e])])
    end_time = float(times_a[-1])
    final = State(T_a[-1], S_a[-1])
    keep = _sample_rows(times_a, seg_a, sample_step)
    min_clearance: dict[str, tuple[float, float]] = {}
    if check_constraints and C_full.size:
        for i, name in enumerate(CONSTRAINT_NAMES):
            j = int(np.argmin(C_full[:, i]))
            min_clearance[name] = (float(C_full[j, i]), float(times_a[j]))
    traj = Trajectory(
        times_a[keep],
        T_a[keep],
        S_a[keep],
        desk_sheet(T_a[keep], S_a[keep]),
        seg_a[keep],
        C_full[keep],
        slip_speed=slip_a[keep],
    )
    ideal = None
    if model != "ideal" and ideal_motion is not None:
        ideal = _ideal_ghost(ideal_motion(scenario, plan, st, sample_step), end_time)
    return SimResult(
        SimStatus.VIOLATED if events else SimStatus.OK,
        tuple(events),
        traj,
        final,
        min_clearance,
        float(end_time),
        check_constraints,
        scenario,
        plan,
        physics=model,
        slip=slip_total,
        ideal=ideal,
    )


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
