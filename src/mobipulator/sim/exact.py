"""The exact simulator for the ideal no-slip model.

Each segment is moved with the SE(2) exponential (no integration error). Constraint events are
found exactly: every clearance is 1-Lipschitz in the positions of the points it measures, so its
rate is bounded by the speed ``V`` of those points in the segment (exact for wheels and the
robot's footprint, whose points move at constant speeds under a constant body twist; a bound
for the sheet's corners). Clearances are evaluated on a grid where ``V * dt`` is a few
millimetres; a sign change is bracketed and refined to 1e-9 s, and an interval whose end values
are too small to rule out a dip below zero in between (``c0 + c1 < V dt``) is subdivided until
the dip is ruled out or found. Nothing can be missed.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.errors import InvalidTypeError, InvalidValueError, is_finite_number
from mobipulator.kinematics import SIDE_DRAG_MODE, desk_sheet, mode_twists
from mobipulator.physics import Physics
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario, check_plan_robot
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.sim.events import TIME_TOLERANCE, constraint_event, min_clearances
from mobipulator.sim.result import Event, SimResult, SimStatus, Trajectory
from mobipulator.state import State
from mobipulator.world import World

#: Grid resolution of the event search: the largest distance [m] a point moves between checks.
CHECK_DISTANCE = 0.004


@dataclass(frozen=True)
class _Segments:
    """Per-segment data of a plan, vectorised: start times and states, twists, speed bounds."""

    t0: FloatArray  # (n,) start time of each segment
    dur: FloatArray  # (n,)
    xi: FloatArray  # (n, 3) robot twist over the desk
    xr: FloatArray  # (n, 3) robot twist over the sheet
    T0: FloatArray  # (n + 1, 3) T_desk_robot at each segment start (and the end)
    S0: FloatArray  # (n + 1, 3) T_sheet_robot at each segment start (and the end)
    speed: FloatArray  # (n, len(CONSTRAINTS)) bound on each clearance's rate [m/s]
    mode: np.ndarray  # (n,) mode code of each segment (mobipulator.schedule.MODES)


def _chain(X0: FloatArray, incr: FloatArray) -> FloatArray:
    """Poses X0 * incr[0] * incr[1] * ..., all prefixes, vectorised: (n + 1, 3)."""
    th = X0[2] + np.concatenate([[0.0], np.cumsum(incr[:, 2])])
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    dx = c * incr[:, 0] - s * incr[:, 1]
    dy = s * incr[:, 0] + c * incr[:, 1]
    x = X0[0] + np.concatenate([[0.0], np.cumsum(dx)])
    y = X0[1] + np.concatenate([[0.0], np.cumsum(dy)])
    return np.stack([x, y, th], -1)


def _prepare(robot: Robot, world: World, plan: Plan, start: State) -> _Segments:
    """Each segment of ``plan`` from ``start``, vectorised: its start time [s] and states, the
    robot's twists over the desk and over the sheet (robot axes, per second) and the bounds on
    the clearances' rates (:func:`_rate_bounds`)."""
    W = plan.wheel_speed_array()
    dur = plan.durations()
    modes = plan.mode_codes()
    xi, xr = mode_twists(robot, W, modes)
    T0 = _chain(np.asarray(start.T_desk_robot, float), se2.exp(xi * dur[:, None]))
    S0 = _chain(np.asarray(start.T_sheet_robot, float), se2.exp(xr * dur[:, None]))
    speed = _rate_bounds(robot, world, xi, xr, modes, dur, S0)
    t0 = np.concatenate([[0.0], np.cumsum(dur)])[:-1]
    return _Segments(t0, dur, xi, xr, T0, S0, speed, modes)


def _point_speeds(xi: FloatArray, pts: FloatArray) -> FloatArray:
    """Speeds (n, P) [m/s] of the body points ``pts`` (P, 2) [m] under each body twist ``xi``
    (n, 3): a rigid body moving with a constant body twist moves each of its points at a
    constant speed |(vx - om y, vy + om x)|."""
    vx = xi[:, None, 0] - xi[:, None, 2] * pts[None, :, 1]
    vy = xi[:, None, 1] + xi[:, None, 2] * pts[None, :, 0]
    return np.asarray(np.hypot(vx, vy), dtype=float)


def _rate_bounds(
    robot: Robot,
    world: World,
    xi: FloatArray,
    xr: FloatArray,
    modes: np.ndarray,
    dur: FloatArray,
    S0: FloatArray,
) -> FloatArray:
    """(n, len(CONSTRAINTS)) [m/s] a bound on each clearance's rate in each segment: exact for
    the wheels and the footprint (their points' speeds under the twists ``xi`` over the desk
    and ``xr`` over the sheet), a bound for the sheet's corners (``S0`` (n + 1, 3) the shape
    at each segment start, ``dur`` (n,) [s] the durations)."""
    wheels = robot.wheel_positions()
    over_sheet = _point_speeds(xr, wheels)  # (n, 4) wheels relative to the sheet
    # The contact columns of a side-drag segment are wheels 2, 4 (on) and 1, 3 (off).
    over_sheet = np.where(
        (modes == SIDE_DRAG_MODE)[:, None], over_sheet[:, [1, 3, 0, 2]], over_sheet
    )
    over_desk = _point_speeds(xi, wheels)  # (n, 4) wheels over the desk
    # The footprint is convex and point speed is convex in position: the fastest is a corner.
    footprint = _point_speeds(xi, robot.footprint()).max(-1)
    lin = np.hypot(xi[:, 0], xi[:, 1])
    lin_r = np.hypot(xr[:, 0], xr[:, 1])
    om, om_r = np.abs(xi[:, 2]), np.abs(xr[:, 2])
    # Sheet corners lie within half the diagonal of the sheet centre, which is |S[:2]| from R at
    # the segment start; R moves over the sheet at lin_r on an arc, so that distance grows by at
    # most min(lin_r dur, 2 lin_r / om_r) within the segment. Valid when the hands are off the
    # sheet too (--keep-going after a violation, or a start given by the caller).
    with np.errstate(divide="ignore", invalid="ignore"):
        arc = np.where(om_r > 0, 2.0 * lin_r / om_r, np.inf)
    drift = np.minimum(lin_r * dur, arc)
    sheet_r = np.hypot(S0[:-1, 0], S0[:-1, 1]) + drift + 0.5 * float(np.hypot(*world.sheet_size))
    sheet = lin + om * sheet_r + lin_r + om_r * sheet_r  # sheet points over the desk
    # One bound per constraint, in the order of CONSTRAINTS.
    return np.column_stack([over_sheet, over_desk, sheet, footprint, sheet])


def _states_at(seg: _Segments, k: np.ndarray, tau: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """T_desk_robot and T_sheet_robot (N, 3) [m, m, rad] at ``tau`` (N,) [s] into segments
    ``k`` (N,)."""
    T = se2.compose(seg.T0[k], se2.exp(seg.xi[k] * tau[:, None]))
    S = se2.compose(seg.S0[k], se2.exp(seg.xr[k] * tau[:, None]))
    return T, S


#: Each refinement step of the event search splits an interval into this many pieces, evaluated
#: in one batched call (fewer Python round trips than halving one midpoint at a time).
SPLIT = 16


def _clear_batch(
    world: World, robot: Robot, seg: _Segments, k: int, taus: FloatArray
) -> FloatArray:
    """The clearances (N, C) [m] at ``taus`` (N,) [s] into segment ``k``, in its mode."""
    T, S = _states_at(seg, np.full(taus.shape, k), taus)
    return clearance_matrix(world, robot, T, S, seg.mode[k])


def _first_crossing(
    world: World,
    robot: Robot,
    seg: _Segments,
    k: int,
    ta: float,
    tb: float,
    mask: np.ndarray,
    ca: FloatArray,
    cb: FloatArray,
) -> tuple[float, int] | None:
    """Earliest time in [ta, tb] of segment k where a clearance in ``mask`` goes below zero.

    ``ca``, ``cb`` are the clearances at the ends (those in ``mask`` are >= 0 at ``ta``).
    Intervals are searched earliest first; one is dropped only when no crossing can hide in it
    (``c0 + c1 >= V dt`` for every constraint, V the segment's rate bound), otherwise it is split
    into SPLIT pieces. Returns (tau, constraint index) with tau at most TIME_TOLERANCE after the
    crossing.
    """
    v = seg.speed[k]
    stack = [(ta, tb, np.where(mask, ca, np.inf), np.where(mask, cb, np.inf))]
    while stack:
        a, b, c0, c1 = stack.pop()
        crossing = bool((c1 < 0).any())
        if b - a <= TIME_TOLERANCE:
            if crossing:
                return b, int(np.argmin(c1))
            continue
        if not crossing and bool(np.all(c0 + c1 >= v * (b - a))):
            continue
        ts = np.linspace(a, b, SPLIT + 1)
        inner = np.where(mask, _clear_batch(world, robot, seg, k, ts[1:-1]), np.inf)
        C = np.concatenate([c0[None], inner, c1[None]])
        # Pieces after the first one that ends below zero cannot hold the earliest crossing.
        below = np.flatnonzero((C[1:] < 0).any(-1))
        last = int(below[0]) if below.size else SPLIT - 1
        # Pushed latest first so that the earliest piece is searched first.
        for j in range(last, -1, -1):
            stack.append((float(ts[j]), float(ts[j + 1]), C[j], C[j + 1]))
    return None


#: Grid points evaluated at once by the event search: memory stays bounded (a few tens of MB)
#: however long the plan, and a search that stops at the first event does not touch the rest.
GRID_CHUNK = 65536
#: Most grid points the event search evaluates in one simulation; beyond, the plan is refused.
MAX_GRID_POINTS = 50_000_000
#: Most samples kept in a trajectory (about 200 MB with the clearances).
MAX_SAMPLES = 2_000_000


def _grid_counts(seg: _Segments) -> np.ndarray:
    """Grid intervals per segment (0 for a segment of zero duration)."""
    with np.errstate(over="ignore", invalid="ignore"):
        raw = np.ceil(seg.speed.max(-1) * seg.dur / CHECK_DISTANCE)
    raw = np.where(np.isfinite(raw), raw, float(MAX_GRID_POINTS) + 1.0)
    counts = np.maximum(1, np.minimum(raw, float(MAX_GRID_POINTS) + 1.0)).astype(np.int64)
    counts[seg.dur <= 0] = 0
    return counts


def _check_grid_chunks(
    seg: _Segments, counts: np.ndarray
) -> Iterator[tuple[np.ndarray, FloatArray]]:
    """Segment index and local time of the grid points, segment ends included, in time order,
    at most about GRID_CHUNK at a time. Consecutive chunks share their boundary point, so every
    interval between neighbouring grid points of a segment lies in exactly one chunk."""
    ks: list[np.ndarray] = []
    taus: list[FloatArray] = []
    size = 0
    for k in np.flatnonzero(counts > 0):
        m = int(counts[k])
        start = 0
        while start < m:
            stop = min(m, start + GRID_CHUNK)
            idx = np.arange(start, stop + 1)
            ks.append(np.full(idx.size, k))
            taus.append(idx / m * seg.dur[k])
            size += idx.size
            start = stop
            if size >= GRID_CHUNK:
                yield np.concatenate(ks), np.concatenate(taus)
                ks, taus, size = [], [], 0
    if ks:
        yield np.concatenate(ks), np.concatenate(taus)


def ideal_motion(scenario: Scenario, plan: Plan, start: State, sample_step: float) -> SimResult:
    """The exact ideal motion of ``plan`` from ``start``, unchecked (the stepped simulator's
    ghost of a run with slip)."""
    return simulate(scenario, plan, sample_step=sample_step, check_constraints=False, start=start)


def simulate(
    scenario: object,
    plan: Plan,
    *,
    sample_step: float = 0.02,
    check_constraints: bool = True,
    stop_on_violation: bool = True,
    start: State | None = None,
    physics: Physics | None = None,
    step: float | None = None,
) -> SimResult:
    """Run ``plan`` from the scenario's start (or ``start``) with the exact no-slip model, or
    with ``physics`` at a fixed step.

    Without ``physics`` the motion is exact and every event is found (module docstring). With
    one (:class:`~mobipulator.sim.FrictionPhysics`, :class:`~mobipulator.sim.KinematicPhysics`,
    any :class:`~mobipulator.physics.Physics`), the plan is run step by step
    (:func:`mobipulator.sim.stepped.simulate_stepped`) with the same constraint checks, events
    located to the step and refined by bisection within it, and the same :class:`SimResult`.

    Args:
        scenario: a :class:`mobipulator.scenario.Scenario` (world, robot start, goal).
        plan: the schedule, made for the scenario's robot (same dimensions, see
            :func:`mobipulator.scenario.check_plan_robot`); the scenario's robot is simulated.
        sample_step: spacing [s] of the sampled trajectory (segment ends and events are added).
        check_constraints: False runs the kinematics alone (``--ignore-constraints``).
        stop_on_violation: stop at the first event (default) or record every entry into a
            violation and run to the end.
        start: start state instead of the scenario's.
        physics: run this Physics at a fixed step instead of the exact ideal model (it is
            reset to the start first).
        step: [s] the fixed step with ``physics``; default the scenario's ``physics.step``.

    Returns:
        A :class:`SimResult`. Deterministic: the same inputs give the same result, bit for bit
        (with ``physics``, given the same seed).
    """
    scenario = _checked_arguments(scenario, plan, sample_step, start)
    sample_step = float(sample_step)
    if physics is not None:
        h = _checked_step(scenario, step)
        return _stepped(
            scenario, plan, physics, h, sample_step, check_constraints, stop_on_violation, start
        )
    robot = scenario.robot
    world = scenario.world
    st = start or State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    n = len(plan.segments)
    seg = _prepare(robot, world, plan, st)
    events = _events(world, robot, seg, st, stop_on_violation) if check_constraints else []
    end_time, end_k, end_tau = _run_end(seg, events if stop_on_violation else [])
    traj = _sample(world, robot, seg, n, st, sample_step, end_time, check_constraints)
    if n:
        T_end, S_end = _states_at(seg, np.array([end_k]), np.array([end_tau]))
        final = State(T_end[0], S_end[0])
    else:
        final = st
    return SimResult(
        SimStatus.VIOLATED if events else SimStatus.OK,
        tuple(events),
        traj,
        final,
        min_clearances(traj.clearances, traj.times) if check_constraints else {},
        end_time,
        check_constraints,
        scenario,
        plan,
    )


def _checked_arguments(
    scenario: object, plan: object, sample_step: float, start: object
) -> Scenario:
    """``scenario`` once it, ``plan``, ``sample_step`` [s] and ``start`` are what
    :func:`simulate` takes, and the plan was made for the scenario's robot; else the error."""
    if not isinstance(scenario, Scenario):
        raise InvalidTypeError("scenario", scenario, "a mobipulator.scenario.Scenario")
    if not isinstance(plan, Plan):
        raise InvalidTypeError("plan", plan, "a mobipulator.schedule.Plan")
    if not (is_finite_number(sample_step) and sample_step > 0):
        raise InvalidValueError("sample_step", sample_step, "a finite time step > 0 [s]")
    if start is not None and not isinstance(start, State):
        raise InvalidTypeError("start", start, "a mobipulator.state.State or None")
    check_plan_robot(scenario, plan.robot)
    return scenario


def _checked_step(scenario: Scenario, step: float | None) -> float:
    """The fixed step [s] of a run with a Physics: ``step``, or the scenario's
    ``physics.step``; at most 0.1 s."""
    h = scenario.physics.step if step is None else step
    if not (is_finite_number(h) and 0 < h <= 0.1):
        raise InvalidValueError("step", step, "a finite time step > 0 and <= 0.1 [s]")
    return float(h)


def _stepped(
    scenario: Scenario,
    plan: Plan,
    physics: Physics,
    step: float,
    sample_step: float,
    check_constraints: bool,
    stop_on_violation: bool,
    start: State | None,
) -> SimResult:
    """:func:`mobipulator.sim.stepped.simulate_stepped` with the exact ideal motion as the
    ghost of a run with slip."""
    from mobipulator.sim.stepped import simulate_stepped

    return simulate_stepped(
        scenario,
        plan,
        physics,
        step=step,
        sample_step=sample_step,
        check_constraints=check_constraints,
        stop_on_violation=stop_on_violation,
        start=start,
        ideal_motion=ideal_motion,
    )


def _run_end(seg: _Segments, stop_events: list[Event]) -> tuple[float, int, float]:
    """Where the run ends: (time [s], segment, time into it [s]); at the first of
    ``stop_events`` when there is one, else at the plan's end."""
    n = len(seg.dur)
    end_time = float(seg.t0[-1] + seg.dur[-1]) if n else 0.0
    end_k, end_tau = (n - 1, float(seg.dur[-1])) if n else (0, 0.0)
    if stop_events:
        end_time = stop_events[0].time
        end_k = stop_events[0].segment
        end_tau = end_time - float(seg.t0[end_k]) if n else 0.0
    return end_time, end_k, end_tau


def _events(world: World, robot: Robot, seg: _Segments, st: State, stop_first: bool) -> list[Event]:
    """The constraint events of the motion ``seg`` from ``st``, in time order (only the first
    with ``stop_first``): broken at the start, at a segment's mode switch, or entered within a
    segment (found on the grid of :func:`_grid_counts` and refined to 1e-9 s)."""
    events: list[Event] = []
    c_start = clearance_matrix(world, robot, st.T_desk_robot, st.T_sheet_robot)
    if c_start.min() < 0:
        i = int(np.argmin(c_start))
        events.append(constraint_event(world, robot, 0.0, 0, i, st.T_desk_robot, st.T_sheet_robot))
    n = len(seg.dur)
    if n and (not events or not stop_first):
        counts = _grid_counts(seg)
        if int(counts.sum()) > MAX_GRID_POINTS:
            raise InvalidValueError(
                "plan",
                f"{float(seg.t0[-1] + seg.dur[-1]):g} s",
                f"a plan the event search can check in at most {MAX_GRID_POINTS:.0e} points "
                f"(this one needs {float(counts.sum()):.2g}: shorter or slower segments)",
            )
        events.extend(_segment_events(world, robot, seg, counts, stop_first))
        events.sort(key=lambda e: e.time)
        if stop_first:
            del events[1:]
    return events


def _segment_events(
    world: World, robot: Robot, seg: _Segments, counts: np.ndarray, stop_first: bool
) -> list[Event]:
    """The events within the segments: at mode switches (:func:`_mode_switch_events`), then
    on the grid of ``counts`` intervals per segment, chunk by chunk (:func:`_scan`); with
    ``stop_first`` the search ends at the first chunk that holds one."""
    events: list[Event] = []
    # A segment that switches mode starts with the new mode's contact constraints: one
    # already broken there is an event at its start (the scan below sees sign changes).
    switch = _mode_switch_events(world, robot, seg, counts)
    for k, ci in switch:
        mode = int(seg.mode[k])
        events.append(
            constraint_event(world, robot, float(seg.t0[k]), k, ci, seg.T0[k], seg.S0[k], mode)
        )
        if stop_first:
            break
    for k_grid, tau_grid in _check_grid_chunks(seg, counts):
        if switch and stop_first and k_grid[0] >= switch[0][0]:
            break
        T_g, S_g = _states_at(seg, k_grid, tau_grid)
        C = clearance_matrix(world, robot, T_g, S_g, seg.mode[k_grid])
        found = _scan(world, robot, seg, k_grid, tau_grid, C, stop_first)
        for k, tau, ci in found:
            T_e, S_e = _states_at(seg, np.array([k]), np.array([tau]))
            t_e = float(seg.t0[k] + tau)
            events.append(
                constraint_event(world, robot, t_e, k, ci, T_e[0], S_e[0], int(seg.mode[k]))
            )
        if found and stop_first:
            break
    return events


def _mode_switch_events(
    world: World, robot: Robot, seg: _Segments, counts: np.ndarray
) -> list[tuple[int, int]]:
    """(segment, constraint) for every segment of nonzero duration that starts in another mode
    than the plan so far (dual at the start) with a contact constraint of its mode broken."""
    out: list[tuple[int, int]] = []
    live = np.flatnonzero(counts > 0)
    prev = 0
    for k in live:
        m = int(seg.mode[k])
        if m != prev:
            c = clearance_matrix(world, robot, seg.T0[k], seg.S0[k], m)[:4]
            if c.min() < 0.0:
                out.append((int(k), int(np.argmin(c))))
        prev = m
    return out


def _scan(
    world: World,
    robot: Robot,
    seg: _Segments,
    k_grid: np.ndarray,
    tau_grid: FloatArray,
    C: FloatArray,
    stop_first: bool,
) -> list[tuple[int, float, int]]:
    """Events on the grid: sign changes and possible dips between grid points, in time order."""
    same = k_grid[1:] == k_grid[:-1]
    c0, c1 = C[:-1], C[1:]
    dt = tau_grid[1:] - tau_grid[:-1]
    slack = seg.speed[k_grid[:-1]] * dt[:, None]
    # An interval needs a look when something goes from >= 0 to < 0, or could dip in between.
    enter = (c0 >= 0) & (c1 < 0)
    dip = (c0 >= 0) & (c1 >= 0) & (c0 + c1 < slack)
    look = same & (enter | dip).any(-1)
    out: list[tuple[int, float, int]] = []
    for i in np.flatnonzero(look):
        k = int(k_grid[i])
        mask = c0[i] >= 0  # constraints already violated stay violated until they recover
        found: list[tuple[int, float, int]] = []
        # When running on, every constraint that enters a violation in this interval is reported,
        # not only the earliest: search again without the ones already found.
        while mask.any():
            hit = _first_crossing(
                world, robot, seg, k, float(tau_grid[i]), float(tau_grid[i + 1]), mask, c0[i], c1[i]
            )
            if hit is None:
                break
            found.append((k, hit[0], hit[1]))
            if stop_first:
                return found
            mask = mask.copy()
            mask[hit[1]] = False
        out.extend(sorted(found, key=lambda h: h[1]))
    return out


def _sample(
    world: World,
    robot: Robot,
    seg: _Segments,
    n: int,
    st: State,
    step: float,
    end_time: float,
    check: bool,
) -> Trajectory:
    """The trajectory of the ``n`` segments ``seg`` from ``st`` up to ``end_time`` [s]: every
    multiple of ``step`` [s], every segment start and the end (with the clearances when
    ``check``); refused when it would keep more than :data:`MAX_SAMPLES` samples."""
    if n == 0:
        T = np.asarray(st.T_desk_robot, float)[None]
        S = np.asarray(st.T_sheet_robot, float)[None]
        C = clearance_matrix(world, robot, T, S) if check else np.zeros((1, 0))
        return Trajectory(np.zeros(1), T, S, desk_sheet(T, S), np.zeros(1, int), C)
    if end_time / step + n > MAX_SAMPLES:
        raise InvalidValueError(
            "sample_step",
            step,
            f"a step >= {end_time / max(MAX_SAMPLES - n, 1):.3g} s for this {end_time:g} s plan "
            f"of {n} segments (at most {MAX_SAMPLES:.0e} samples are kept)",
        )
    times = np.arange(0.0, end_time, step)
    bounds = seg.t0[seg.t0 <= end_time]
    times = np.unique(np.concatenate([times, bounds, [end_time]]))
    k = np.clip(np.searchsorted(seg.t0, times, side="right") - 1, 0, n - 1)
    # Zero-length segments never own a sample; a boundary time belongs to the segment starting there
    # except at the very end.
    tau = np.minimum(times - seg.t0[k], seg.dur[k])
    T, S = _states_at(seg, k, tau)
    C = clearance_matrix(world, robot, T, S, seg.mode[k]) if check else np.zeros((times.size, 0))
    return Trajectory(times, T, S, desk_sheet(T, S), k, C)
