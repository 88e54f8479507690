"""The exact simulator: events against crossing times derived here, no missed dip, run modes,
exact final states, sampling, determinism and degenerate plans."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.constraints import CONSTRAINT_INDEX, clearance_matrix
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import desk_sheet, step
from mobipulator.robot import DEFAULT_ROBOT, Robot
from mobipulator.scenario import Scenario, scenario_from_dict
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import KinematicPhysics, SimResult, State, simulate
from mobipulator.sim import exact as sim_exact

R = DEFAULT_ROBOT
HW = 0.5 * R.wheel_width
EVENT_TOL = 1e-9  # the simulator's promise
ROUND = 1e-12  # room for rounding in the closed forms below


def scenario(
    robot_start: list[float],
    sheet_start: list[float],
    *,
    desk: tuple[float, float] = (0.8, 0.6),
    sheet: tuple[float, float] = (0.297, 0.21),
    margins: dict[str, float] | None = None,
    obstacles: list[list[list[float]]] | None = None,
) -> Scenario:
    data: dict[str, Any] = {
        "name": "test",
        "robot": {"start": robot_start},
        "desk": {"size": list(desk)},
        "sheet": {"size": list(sheet), "start": sheet_start, "goal": sheet_start},
        "margins": margins or {"hands": 0.005, "feet": 0.005, "desk": 0.01, "sheet": 0.0},
    }
    if obstacles:
        data["obstacles"] = [{"polygon": p} for p in obstacles]
    return scenario_from_dict(data, source="test.toml")


def plan_of(*segs: tuple[list[float], float]) -> Plan:
    return Plan(
        R, tuple(Segment(np.array(w, dtype=float), d, f"s{i}") for i, (w, d) in enumerate(segs))
    )


def state_after(sc: Scenario, plan: Plan, t: float) -> tuple[np.ndarray, np.ndarray]:
    """State at time t by kinematics.step, segment by segment (independent of the simulator)."""
    T, S = np.asarray(sc.robot_start, float), sc.shape_start
    for s in plan.segments:
        if t <= s.duration:
            return step(plan.robot, T, S, s.wheel_speeds, t)
        T, S = step(plan.robot, T, S, s.wheel_speeds, s.duration)
        t -= s.duration
    return T, S


# ----------------------------------------------------------------- events at derived times


@pytest.mark.parametrize("heading", [0.0, 0.4, -0.9, 2.5])
def test_straight_carry_into_desk_edge(heading: float) -> None:
    """Rigid carry: every point moves on a line, so each clearance crosses at a linear time."""
    sheet_start = [0.40, 0.30, heading]
    S = np.array([-0.15, 0.0, 0.0])  # robot 15 cm behind the sheet centre, along the sheet x axis
    robot_start = se2.compose(sheet_start, S)
    sc = scenario(robot_start.tolist(), sheet_start)
    w = 4.0
    plan = plan_of(([0.0, 0.0, w, w], 20.0))
    res = simulate(sc, plan)
    v = R.c * w * np.array([math.cos(heading), math.sin(heading)])
    W, D = sc.world.desk_size
    m = sc.world.margins
    # Candidates: each sheet corner and each wheel reaching its margin line of each desk edge.
    cands: list[tuple[float, str]] = []

    def linear(p: np.ndarray, margin: float, name: str) -> None:
        for axis, hi in ((0, W), (1, D)):
            if v[axis] > 1e-15:
                cands.append(((hi - margin - p[axis]) / v[axis], name))
            elif v[axis] < -1e-15:
                cands.append(((margin - p[axis]) / v[axis], name))

    hx, hy = 0.5 * sc.world.sheet_size
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        linear(se2.apply(sheet_start, [sx * hx, sy * hy]), m.sheet, "sheet_on_desk")
    for i, p in enumerate(R.wheel_positions(), start=1):
        linear(se2.apply(robot_start, p), HW + m.desk, f"wheel_on_desk_{i}")
    t_star, name = min(cands)
    assert res.status == "violated" and len(res.events) == 1
    e = res.events[0]
    assert e.constraint == name
    assert -ROUND <= e.time - t_star <= EVENT_TOL + ROUND
    assert res.end_time == e.time and res.final is not None
    np.testing.assert_allclose(
        res.final.T_desk_robot, robot_start + np.array([*(v * e.time), 0]), atol=1e-12
    )
    np.testing.assert_allclose(e.T_desk_robot, res.final.T_desk_robot, atol=0)
    np.testing.assert_allclose(e.T_desk_sheet, res.final.T_desk_sheet, atol=0)


@pytest.mark.parametrize("tilt", [0.05, -0.03])
def test_slide_back_into_the_feet(tilt: float) -> None:
    """(w, w, 0, 0): the robot stands still, the sheet slides back until a foot meets it."""
    S0 = np.array([-0.16, 0.01, tilt])  # shape: feet behind the sheet's x- edge, robot tilted
    sheet_start = [0.40, 0.30, 0.2]
    robot_start = se2.compose(sheet_start, S0)
    sc = scenario(robot_start.tolist(), sheet_start)
    w = 3.0
    res = simulate(sc, plan_of(([0.0, 0.0, 1.0, 1.0], 0.0), ([w, w, 0.0, 0.0], 10.0)))
    # Over the sheet the robot moves straight along its own heading (tilt) at c w.
    hx = 0.5 * sc.world.sheet_size[0]
    line = -hx - HW - sc.world.margins.feet  # feet must stay behind this x in the sheet frame
    times = {}
    for i in (3, 4):
        p = se2.apply(S0, R.wheel_positions()[i - 1])
        times[i] = (line - p[0]) / (R.c * w * math.cos(tilt))
    first = min(times, key=times.__getitem__)
    e = res.events[0]
    assert e.constraint == f"foot_off_sheet_{first}" and e.wheel == first and e.segment == 1
    assert -ROUND <= e.time - times[first] <= EVENT_TOL + ROUND
    np.testing.assert_allclose(res.final.T_desk_robot, robot_start, atol=1e-15)  # robot still


def hand_clearance_reference(world: Any, robot: Robot, S: np.ndarray, i: int) -> float:
    """Clearance of hand i inside the sheet, written out with cos/sin (independent)."""
    px, py = robot.wheel_positions()[i - 1]
    x = S[0] + math.cos(S[2]) * px - math.sin(S[2]) * py
    y = S[1] + math.sin(S[2]) * px + math.cos(S[2]) * py
    hx, hy = 0.5 * world.sheet_size
    if abs(x) <= hx and abs(y) <= hy:
        d = min(hx - abs(x), hy - abs(y))
    else:
        d = -math.hypot(max(abs(x) - hx, 0), max(abs(y) - hy, 0))
    return d - 0.5 * robot.wheel_width - world.margins.hands


def bracket_root(f: Any, a: float, b: float) -> float:
    """Bisection to 1e-14 s of a sign change of f from >= 0 at a to < 0 at b."""
    assert f(a) >= 0 > f(b)
    while b - a > 1e-14:
        m = 0.5 * (a + b)
        a, b = (m, b) if f(m) >= 0 else (a, m)
    return b


def test_rotation_where_a_hand_crosses_an_edge() -> None:
    """(-w, 0, 0, 0): the robot turns over the sheet about hand 2; hand 1 swings out over x-."""
    S0 = np.array([-0.16, 0.0, 0.0])  # hands 1.15 cm inside the x- edge
    sheet_start = [0.40, 0.30, 0.0]
    sc = scenario(se2.compose(sheet_start, S0).tolist(), sheet_start)
    w = -2.0
    plan = plan_of(([w, 0.0, 0.0, 0.0], 3.0))
    res = simulate(sc, plan)

    def shape(t: float) -> np.ndarray:
        # Pivot about hand 2's sheet point: S(t) = S0 * Rot_about((a, -b), Om' t), by hand.
        om = R.c / (2 * R.b) * (0.0 - w)
        q = np.array([R.a, -R.b])
        c, s = math.cos(om * t), math.sin(om * t)
        p = q + np.array([[c, -s], [s, c]]) @ (-q)  # where R goes, in the start robot axes
        return se2.compose(S0, [p[0], p[1], om * t])

    def first_violation(t_end: float) -> tuple[float, str]:
        best = (math.inf, "")
        for i in (1, 2):
            f = lambda t, i=i: hand_clearance_reference(sc.world, R, shape(t), i)  # noqa: E731
            ts = np.linspace(0, t_end, 3001)
            vals = np.array([f(t) for t in ts])
            neg = np.flatnonzero(vals < 0)
            if neg.size:
                j = neg[0]
                best = min(best, (bracket_root(f, ts[j - 1], ts[j]), f"hand_on_sheet_{i}"))
        return best

    t_star, name = first_violation(3.0)
    e = res.events[0]
    assert name == "hand_on_sheet_1" and e.constraint == name
    assert -ROUND <= e.time - t_star <= EVENT_TOL + ROUND
    np.testing.assert_allclose(res.final.T_sheet_robot, shape(e.time), atol=1e-12)


def test_no_missed_dip_between_grid_points() -> None:
    """Hand 2 swings about hand 1 on a circle whose lowest point is 1e-7 m past its margin line,
    for a fraction of a millimetre: every grid point is clear, the dip must still be found."""
    world_margin = 0.005
    hy = 0.5 * 0.21
    hx = 0.5 * 0.297
    y_line = -hy + HW + world_margin
    delta = 1e-7
    h1 = np.array([-hx + 0.03, y_line + 2 * R.b - delta])  # hand 1's sheet point (the pivot)
    w = 2.0
    om = R.c * w / (2 * R.b)
    dur = 0.5
    # Put the dip's centre between two grid points of the simulator's event search.
    sheet_start = [0.40, 0.30, 0.0]
    eps = 0.05  # the dip comes at eps / om = 0.18 s, inside the 0.5 s segment

    def build(eps: float) -> tuple[Scenario, Plan]:
        th = -eps
        S0 = np.array([*(h1 - se2.rotation(th) @ [R.a, R.b]), th])
        sc = scenario(se2.compose(sheet_start, S0).tolist(), sheet_start)
        return sc, plan_of(([0.0, w, 0.0, 0.0], dur))

    def grid_of(sc: Scenario, plan: Plan) -> tuple[Any, np.ndarray, np.ndarray]:
        start = State(np.asarray(sc.robot_start, float), sc.shape_start)
        seg = sim_exact._prepare(plan.robot, sc.world, plan, start)
        chunks = list(sim_exact._check_grid_chunks(seg, sim_exact._grid_counts(seg)))
        assert len(chunks) == 1
        k, tau = chunks[0]
        return seg, k, tau

    for _ in range(3):  # the grid depends a little on the start, which depends on eps
        sc, plan = build(eps)
        seg, k, tau = grid_of(sc, plan)
        h = tau[1] - tau[0]
        eps = (int(eps / om / h) + 0.5) * h * om
    sc, plan = build(eps)
    seg, k, tau = grid_of(sc, plan)
    h = tau[1] - tau[0]
    T_g, S_g = sim_exact._states_at(seg, k, tau)
    grid = clearance_matrix(sc.world, plan.robot, T_g, S_g)
    assert grid.min() > 0  # the premise: nothing is seen on the grid
    res = simulate(sc, plan)
    assert res.status == "violated"
    e = res.events[0]
    assert e.constraint == "hand_on_sheet_2"
    # Closed form: hand 2 is at angle -pi/2 - eps + om t about hand 1; it crosses y_line when
    # sin(angle) = -1 + delta / 2b, i.e. angle = -pi/2 - gamma.
    gamma = 2 * math.asin(math.sqrt(delta / (4 * R.b)))
    t_star = (eps - gamma) / om
    assert -ROUND <= e.time - t_star <= EVENT_TOL + 1e-11
    # The dip is shorter than a grid step, and it recovers: with --keep-going nothing else fires.
    assert 2 * gamma / om < h
    res2 = simulate(sc, plan, stop_on_violation=False)
    assert [ev.constraint for ev in res2.events] == ["hand_on_sheet_2"]
    assert res2.end_time == pytest.approx(dur)


# ----------------------------------------------------------------- run modes


def two_event_case() -> tuple[Scenario, Plan]:
    sheet_start = [0.40, 0.30, 0.0]
    S = np.array([-0.15, 0.0, 0.0])
    sc = scenario(se2.compose(sheet_start, S).tolist(), sheet_start)
    return sc, plan_of(([0.0, 0.0, 4.0, 4.0], 5.0), ([0.0, 0.0, 4.0, 4.0], 6.0))


def test_stop_at_first_event_vs_keep_going() -> None:
    sc, plan = two_event_case()
    first = simulate(sc, plan)
    every = simulate(sc, plan, stop_on_violation=False)
    assert len(first.events) == 1 and first.events[0].constraint == "sheet_on_desk"
    names = [e.constraint for e in every.events]
    # The sheet leaves first; later both hands reach the desk's margin at the same instant.
    assert names[0] == "sheet_on_desk"
    assert sorted(names[1:]) == ["wheel_on_desk_1", "wheel_on_desk_2"]
    assert every.events[0].time == first.events[0].time
    v = R.c * 4.0
    hand_x0 = sc.robot_start[0] + R.a
    t_hands = (0.8 - HW - 0.01 - hand_x0) / v
    for e in every.events[1:]:
        assert -ROUND <= e.time - t_hands <= EVENT_TOL + ROUND
        assert e.segment == 1
    assert [e.time for e in every.events] == sorted(e.time for e in every.events)
    T_end, _S_end = state_after(sc, plan, plan.duration)
    np.testing.assert_allclose(every.final.T_desk_robot, T_end, atol=1e-12)
    assert every.end_time == pytest.approx(plan.duration)
    assert first.end_time == first.events[0].time < every.end_time
    assert every.status == first.status == "violated"


def test_ignore_constraints_runs_the_kinematics_alone() -> None:
    sc, plan = two_event_case()
    res = simulate(sc, plan, check_constraints=False)
    assert res.status == "ok" and res.events == () and res.min_clearance == {}
    assert res.trajectory.clearances.shape == (res.trajectory.times.size, 0)
    assert not res.checked
    T_end, S_end = state_after(sc, plan, plan.duration)
    np.testing.assert_allclose(res.final.T_desk_robot, T_end, atol=1e-12)
    np.testing.assert_allclose(res.final.T_sheet_robot, S_end, atol=1e-12)


def test_violating_start_stops_at_time_zero() -> None:
    sc, plan = two_event_case()
    bad = State(np.asarray(sc.robot_start, float), np.array([-0.30, 0.0, 0.0]))  # hands off
    res = simulate(sc, plan, start=bad)
    assert res.status == "violated" and res.events[0].time == 0.0
    assert res.end_time == 0.0
    np.testing.assert_array_equal(res.final.T_desk_robot, bad.T_desk_robot)
    run_on = simulate(sc, plan, start=bad, stop_on_violation=False)
    assert run_on.events[0].time == 0.0 and run_on.end_time == pytest.approx(plan.duration)


# ----------------------------------------------------------------- exactness and sampling


def random_plan(rng: np.random.Generator, n: int, robot: Robot = R) -> Plan:
    W = rng.uniform(-3, 3, (n, 4))
    W[rng.random(n) < 0.2] = 0.0
    durations = rng.uniform(0, 0.4, n)
    durations[rng.random(n) < 0.1] = 0.0
    return Plan(robot, tuple(Segment(w, float(d)) for w, d in zip(W, durations, strict=True)))


@pytest.mark.parametrize("seed", range(5))
def test_final_state_equals_step_composition(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sc, _ = two_event_case()
    plan = random_plan(rng, 60)
    res = simulate(sc, plan, check_constraints=False, sample_step=0.05)
    T, S = state_after(sc, plan, plan.duration)
    np.testing.assert_allclose(res.final.T_desk_robot, T, atol=1e-12)
    np.testing.assert_allclose(res.final.T_sheet_robot, S, atol=1e-12)
    np.testing.assert_allclose(res.final.T_desk_sheet, desk_sheet(T, S), atol=1e-12)
    # KinematicPhysics agrees segment by segment.
    phys = KinematicPhysics(R, State(np.asarray(sc.robot_start, float), sc.shape_start))
    for s in plan.segments:
        phys.step(s.wheel_speeds, s.duration)
    np.testing.assert_allclose(phys.state.T_desk_robot, T, atol=1e-12)
    assert phys.time == pytest.approx(plan.duration)


def test_sampled_trajectory_contains_segment_boundaries() -> None:
    rng = np.random.default_rng(42)
    sc, _ = two_event_case()
    plan = random_plan(rng, 25)
    res = simulate(sc, plan, check_constraints=False, sample_step=0.1)
    tr = res.trajectory
    bounds = np.concatenate([[0.0], np.cumsum(plan.durations())])
    for b in bounds:
        j = int(np.argmin(np.abs(tr.times - b)))
        assert abs(tr.times[j] - b) < 1e-12
        T, S = state_after(sc, plan, float(b))
        np.testing.assert_allclose(tr.T_desk_robot[j], T, atol=1e-12)
        np.testing.assert_allclose(tr.T_sheet_robot[j], S, atol=1e-12)
    assert np.all(np.diff(tr.times) > 0)
    assert tr.times[0] == 0.0 and tr.times[-1] == pytest.approx(plan.duration)
    assert np.max(np.diff(tr.times)) <= 0.1 + 1e-12
    # Every sample lies in the segment it says, at the right state.
    for j in range(0, tr.times.size, 7):
        T, S = state_after(sc, plan, float(tr.times[j]))
        np.testing.assert_allclose(tr.T_desk_robot[j], T, atol=1e-12)
        k = tr.segment[j]
        assert bounds[k] - 1e-12 <= tr.times[j] <= bounds[k + 1] + 1e-12
    np.testing.assert_allclose(tr.T_desk_sheet, desk_sheet(tr.T_desk_robot, tr.T_sheet_robot))


def test_determinism() -> None:
    rng = np.random.default_rng(3)
    sc, _ = two_event_case()
    plan = random_plan(rng, 80)
    a = simulate(sc, plan, stop_on_violation=False)
    b = simulate(sc, plan, stop_on_violation=False)
    for name in ("times", "T_desk_robot", "T_sheet_robot", "T_desk_sheet", "segment", "clearances"):
        assert np.array_equal(getattr(a.trajectory, name), getattr(b.trajectory, name)), name
    assert [(e.time, e.constraint, e.segment) for e in a.events] == [
        (e.time, e.constraint, e.segment) for e in b.events
    ]
    assert a.to_dict() == b.to_dict()


def test_zero_duration_segments() -> None:
    sc, _ = two_event_case()
    plan = plan_of(
        ([0.0, 0.0, 0.0, 0.0], 0.0),
        ([0.0, 0.0, 2.0, 2.0], 0.5),
        ([5.0, -5.0, 5.0, 1.0], 0.0),
        ([0.0, 0.0, 2.0, 3.0], 0.3),
        ([1.0, 1.0, 1.0, 1.0], 0.0),
    )
    res = simulate(sc, plan, sample_step=0.1)
    assert res.status == "ok"
    T, _S = state_after(sc, plan, plan.duration)
    np.testing.assert_allclose(res.final.T_desk_robot, T, atol=1e-12)
    assert np.all(np.diff(res.trajectory.times) > 0)
    # Samples are never attributed to a zero-length segment except at the very end.
    inner = res.trajectory.segment[:-1]
    assert set(inner.tolist()) <= {1, 3}


def test_empty_plan() -> None:
    sc, _ = two_event_case()
    res = simulate(sc, Plan(R, ()))
    assert res.status == "ok" and res.events == () and res.end_time == 0.0
    np.testing.assert_array_equal(res.final.T_desk_robot, sc.robot_start)
    assert res.trajectory.times.tolist() == [0.0]
    assert res.to_dict()["final"]["robot"] == pytest.approx(list(sc.robot_start))


def test_bad_arguments() -> None:
    sc, plan = two_event_case()
    with pytest.raises(InvalidValueError, match="sample_step"):
        simulate(sc, plan, sample_step=0.0)
    with pytest.raises(InvalidValueError, match="sample_step"):
        simulate(sc, plan, sample_step=math.nan)
    with pytest.raises(TypeError):
        simulate("a4-carry", plan)  # type: ignore[arg-type]


def test_min_clearance_and_result_dict() -> None:
    sc, plan = two_event_case()
    res = simulate(sc, plan, sample_step=0.01)
    assert isinstance(res, SimResult)
    d = res.to_dict()
    assert d["status"] == "violated" and len(d["events"]) == 1
    ev = d["events"][0]
    assert ev["constraint"] == "sheet_on_desk" and ev["wheel"] is None
    assert ev["time"] == res.events[0].time
    val, t = res.min_clearance["sheet_on_desk"]
    # The sheet's clearance shrinks linearly to zero at the event, the last sample.
    assert t == pytest.approx(res.end_time) and abs(val) < 1e-8
    assert d["min_clearance"]["robot_clear_of_obstacles"]["clearance"] is None  # no obstacles


# ----------------------------------------------------------------- the event search's premise


@pytest.mark.parametrize("seed", range(4))
def test_rate_bound_holds_even_off_the_sheet(seed: int) -> None:
    """Every positive clearance changes no faster than the segment's bound V (the premise of
    'no missed dip'), also when the robot is far from the sheet (after a violation)."""
    rng = np.random.default_rng(100 + seed)
    obstacle = [[0.6, 0.45], [0.7, 0.45], [0.65, 0.55]]
    sc = scenario([0.15, 0.3, 0.0], [0.3, 0.3, 0.0], obstacles=[obstacle])
    turns = [[3, 0, 0, 0], [0, -3, 0, 0], [2, 0, 0, 3], [0, 0, -3, 3], [3, 3, 0, 0]]
    plan = random_plan(rng, 8).with_segments(
        [*random_plan(rng, 8).segments, *(Segment(np.array(w, float), 0.5) for w in turns)]
    )
    # The robot far from the sheet, both on the desk: the hands are off the sheet.
    T_far = np.array([0.1, 0.1, rng.uniform(-3, 3)])
    far = State(T_far, se2.relative([0.6, 0.42, 0.3], T_far))
    for st in (far, State(np.asarray(sc.robot_start, float), sc.shape_start)):
        seg = sim_exact._prepare(plan.robot, sc.world, plan, st)
        for k in range(len(plan.segments)):
            if seg.dur[k] == 0:
                continue
            tau = np.linspace(0, seg.dur[k], 2001)
            T, S = sim_exact._states_at(seg, np.full(tau.size, k), tau)
            C = clearance_matrix(sc.world, plan.robot, T, S)
            both = (C[1:] > 0) & (C[:-1] > 0) & np.isfinite(C[1:])
            rate = np.abs(np.diff(C, axis=0)) / np.diff(tau)[:, None]
            bound = np.broadcast_to(seg.speed[k], rate.shape)
            assert np.all(rate[both] <= bound[both] * (1 + 1e-6) + 1e-12)


def test_constraint_index_is_consistent() -> None:
    assert CONSTRAINT_INDEX["hand_on_sheet_1"] == 0
